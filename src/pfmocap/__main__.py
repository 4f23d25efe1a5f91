"""``python -m pfmocap``: the command line (:mod:`pfmocap.cli`)."""

from pfmocap.cli import main

if __name__ == "__main__":  # pragma: no cover
    main(prog_name="pfmocap")
