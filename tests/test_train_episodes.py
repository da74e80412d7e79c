"""experiments.train_episodes: the per-method figures from hand-made episode ends, and its
usage errors."""

import numpy as np
import pytest

from experiments import train_episodes


def test_summary_counts_by_hand():
    # 4 episodes of at most 10 steps of 0.02 s: one survives, two fall (one also collides)
    r = dict(end_step=np.array([10, 3, 7, 5]), fell=np.array([False, True, True, False]),
             self_collision=np.array([False, False, True, True]),
             pushes=np.array([4.0, 1.0, 2.0, 1.0]), wall_s=1.5)
    s = train_episodes.summarize(r, n_steps=10, dt_step_s=0.02)
    assert s["episodes"] == 4 and s["survived"] == 1 and s["survival_rate"] == 0.25
    assert s["falls"] == 2 and s["self_collisions"] == 2 and s["pushes"] == 8
    assert s["falls_per_push"] == pytest.approx(2 / 8)
    assert s["mean_time_s"] == pytest.approx((10 + 3 + 7 + 5) / 4 * 0.02)


@pytest.mark.parametrize("argv, needle", [
    (["--episodes", "0"], "--episodes must be in [1, 100000]"),
    (["--seconds", "0"], "--seconds must be in [0.02, 600] s"),
    (["--methods", "baseline,foo"], "--methods entries must be among"),
    (["--bank", "/nonexistent/bank.npz"], "--bank: no such file"),
    (["--push-force", "400,200"], "--push-force: push_force_max_N must lie in [400.0, 5000.0]"),
    (["--push-force", "200"], "--push-force must be MIN_N,MAX_N"),
    (["--push-force=-5,200"], "--push-force: push_force_min_N must lie in [0.0, 5000.0]"),
])
def test_usage_errors(argv, needle, capsys):
    with pytest.raises(SystemExit) as e:
        train_episodes.main(argv)
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_paired_comparison_against_scipy_and_by_hand():
    from scipy.stats import wilcoxon
    base = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    rl = np.array([1.5, 2.0, 2.5, 4.8, 5.004, 7.1])  # +0.5, 0, -0.5, +0.8, +0.004 (tie), +1.1
    c = train_episodes.paired(base, rl)
    assert (c["rl_longer"], c["rl_shorter"], c["same"]) == (3, 1, 2)
    assert c["mean_diff_s"] == pytest.approx((0.5 - 0.5 + 0.8 + 0.004 + 1.1) / 6)
    assert c["wilcoxon_p"] == pytest.approx(wilcoxon([0.5, -0.5, 0.8, 1.1]).pvalue)
    lo, hi = c["ci95_s"]
    assert min(rl - base) <= lo < c["mean_diff_s"] < hi <= max(rl - base)
    same = train_episodes.paired(base, base)
    assert same["same"] == 6 and same["wilcoxon_p"] == 1.0 and same["ci95_s"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="same length"):
        train_episodes.paired(base, rl[:3])
