"""The planner demo of ``make demo`` end to end on a short run: its figure and its JSON
summary (strict JSON, every planner setting, the three runs) are written."""

import json

from experiments import demo_planner


def test_planner_demo_writes_its_figure_and_summary(tmp_path):
    rc = demo_planner.main(["--seconds", "1.0", "--push-time", "0.4", "--out", str(tmp_path)])
    assert rc == 0
    assert (tmp_path / "planner_demo.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "planner_demo.json").read_text())
    assert summary["config"]["solver"]["max_iter"] >= 1  # the nested solver options
    assert summary["push"]["t_s"] == 0.4
    assert len(summary["runs"]) >= 2
    for run in summary["runs"].values():
        assert isinstance(run["fell"], bool)
