"""The documented import direction (docs/architecture.md), checked on every module's imports."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "pfmocap"
RANK = {"io": 0, "cameras": 0, "body": 1, "render": 2, "observe": 3, "sampling": 4, "tracking": 5,
        "synth": 6, "evaluate": 6, "export": 6, "viz": 6, "bench": 6, "batch": 6, "cli": 6}
NEUTRAL = {"errors", "_config", "_threads", "_arrays", "_hierarchy", "_progress", "_gates"}


def _imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name


def _violations():
    out = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).parts
        stage = rel[0] if len(rel) > 1 else None
        if stage not in RANK:
            continue
        for lineno, mod in _imports(path):
            parts = mod.split(".")
            if parts[0] != "pfmocap" or len(parts) < 2 or parts[1] in NEUTRAL or parts[1] == stage:
                continue
            other = parts[1]
            if other not in RANK:
                out.append(f"{path.relative_to(SRC)}:{lineno} imports unknown stage {mod}")
            elif RANK[other] > RANK[stage] or (stage == "sampling"):
                out.append(f"{path.relative_to(SRC)}:{lineno} ({stage}) imports {mod}")
    return out


def test_every_stage_imports_only_from_its_left():
    assert _violations() == []


def test_the_check_sees_a_violation(tmp_path):
    """The scan itself works: a module of `tracking` importing `viz` is reported."""
    fake = tmp_path / "pfmocap" / "tracking"
    fake.mkdir(parents=True)
    (fake / "bad.py").write_text("def f():\n    from pfmocap.viz import overlay\n")
    (tmp_path / "pfmocap" / "sampling").mkdir()
    (tmp_path / "pfmocap" / "sampling" / "bad.py").write_text("import pfmocap.body.skeleton\n")
    globals()["SRC"], old = tmp_path / "pfmocap", SRC
    try:
        found = _violations()
    finally:
        globals()["SRC"] = old
    assert sorted(found) == ["sampling/bad.py:1 (sampling) imports pfmocap.body.skeleton",
                             "tracking/bad.py:2 (tracking) imports pfmocap.viz"]


@pytest.mark.parametrize("stage", sorted(RANK))
def test_stage_packages_exist(stage):
    assert (SRC / stage / "__init__.py").is_file()
