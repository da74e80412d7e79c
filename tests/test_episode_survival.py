"""experiments.episode_survival: the survival fractions by hand, and its usage errors."""

import json

import numpy as np
import pytest

from experiments import episode_survival


def test_fractions_by_hand():
    t = np.array([0.0, 1.0, 2.5, 3.0, 5.0])
    np.testing.assert_allclose(episode_survival.still_going([1.0, 3.0, 4.0, 20.0], t),
                               [1.0, 0.75, 0.75, 0.5, 0.25])
    res = dict(rl=dict(end_time_s=[1.0, 3.0, 4.0, 20.0], contact_time_s=[None, 2.0, None, 2.9]))
    up, clean = episode_survival.curves(res, t)["rl"]
    np.testing.assert_allclose(up, [1.0, 0.75, 0.75, 0.5, 0.25])
    # ended or touched: 1.0, 2.0, 4.0, 2.9
    np.testing.assert_allclose(clean, [1.0, 0.75, 0.5, 0.25, 0.0])
    with pytest.raises(ValueError, match="non-empty"):
        episode_survival.still_going([], t)


def test_figure_and_errors(tmp_path, capsys):
    res = dict(episodes=2, seconds=20.0, end_at="fall",
               env=dict(push_force_min_N=200.0, push_force_max_N=400.0),
               baseline=dict(end_time_s=[1.0, 2.0], contact_time_s=[None, 1.5]),
               rl=dict(end_time_s=[3.0, 20.0], contact_time_s=[2.0, None]))
    f = tmp_path / "te.json"
    f.write_text(json.dumps(res))
    assert episode_survival.main([str(f), "--out", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").stat().st_size > 0
    assert "rl: still going / and no leg contact yet at 2 s: 1.00 / 0.50" in capsys.readouterr().out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(dict(trials=[])))
    with pytest.raises(SystemExit):
        episode_survival.main([str(bad)])
    assert "not a train_episodes result" in capsys.readouterr().err
