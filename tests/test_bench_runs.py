"""bench._runs.run_and_write: every run kept (amended), the results rewritten after each one."""

import json

from pfmocap.bench._runs import run_and_write


def test_results_are_rewritten_after_every_run_and_the_last_is_final(tmp_path):
    tasks = [[("value", 1)], [("value", 2)], [("value", 3)]]  # dict(task) in a spawned worker
    headers, tables = [], []

    def header(wall_s, partial):
        assert wall_s >= 0
        headers.append(partial)
        return f"# test ({partial or 'final'})\n\n"

    def summarize(results):
        table = "| value |\n|---|\n" + "".join(f"| {r['value']} |\n" for r in sorted(results, key=lambda r: r["value"]))
        tables.append(len(results))
        return table, {"n": len(results)}

    def plot(results, path):
        path.write_text(str(len(results)))

    def double(r):
        r["twice"] = 2 * r["value"]

    md = run_and_write(tmp_path, dict, tasks, 1, "test", header, summarize, plot, adjust=double)
    assert headers == ["1 of 3 runs", "2 of 3 runs", "3 of 3 runs", None]
    assert tables == [1, 2, 3, 3]
    assert md.startswith("# test (final)") and md + "\n" == (tmp_path / "results.md").read_text()
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["summary"] == {"n": 3}
    assert sorted((r["value"], r["twice"]) for r in saved["runs"]) == [(1, 2), (2, 4), (3, 6)]
    assert (tmp_path / "error_per_frame.png").read_text() == "3"
