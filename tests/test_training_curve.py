"""The training figures of a run folder: the pooled cell survival and the redraw command."""

import csv

import numpy as np
import pytest

from kangaroo_mjx.envs.push_recovery import CELL_NAMES
from kangaroo_mjx.viz import training_curve as tc


def test_pooled_success_matches_a_direct_count():
    rng = np.random.default_rng(3)
    n = rng.integers(0, 30, size=40).astype(float)
    n[[0, 1, 7]] = 0.0
    won = np.floor(n * rng.uniform(0, 1, size=40))
    success = np.where(n > 0, won / np.maximum(n, 1), np.nan)
    for window in (1, 3, 5):
        got = tc.pooled_success(n, success, window)
        for i in range(40):
            lo = max(0, i - window + 1)
            tot = n[lo:i + 1].sum()
            want = won[lo:i + 1].sum() / tot if tot > 0 else np.nan
            np.testing.assert_allclose(got[i], want, rtol=1e-12, equal_nan=True)
    with pytest.raises(ValueError, match="window"):
        tc.pooled_success(n, success, 0)


def _write(path, rows):
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_redraw_command_writes_both_figures(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    _write(run / "progress.csv", [dict(iteration=i, env_steps=1000 * i, episode_return=i,
                                       episode_length=10 + i, push_level_mean_N=300 + i)
                                  for i in range(1, 6)])
    cells = []
    for i in range(1, 6):
        row = dict(iteration=i, env_steps=1000 * i)
        for name in CELL_NAMES:
            row.update({f"cell/{name}/level_N": 300 + i, f"cell/{name}/pushes": 20,
                        f"cell/{name}/success": 0.5})
        cells.append(row)
    _write(run / "curriculum.csv", cells)
    out = tmp_path / "figs"
    assert tc.main([str(run), "--out", str(out)]) == 0
    for name in ("training_curve.png", "curriculum_cells.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        tc.main([str(tmp_path)])  # no progress.csv
    assert "no progress.csv" in capsys.readouterr().err
