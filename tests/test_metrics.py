"""evaluation.metrics: the figures of merit and the phase quarters on hand-made logs with known
answers."""

from types import SimpleNamespace

import numpy as np
import pytest

from kangaroo_mjx.envs.walking_sim import SimConfig
from kangaroo_mjx.evaluation.metrics import phase_quarter_onsets, summarize, touchdowns


def test_phase_quarter_onsets_on_a_hand_made_log():
    """Onsets in the middle of each half of the first DS after t_after and of the next SS."""
    t = np.round(np.arange(0.0, 2.0, 0.01), 3)
    # SS until 1.00 s, DS 1.00-1.12 s, SS 1.12-1.62 s, DS 1.62-1.74 s, SS after
    in_ss = ~(((t >= 1.0) & (t < 1.12)) | ((t >= 1.62) & (t < 1.74)))
    log = SimpleNamespace(t_s=t, in_ss=in_ss)
    onsets, timing = phase_quarter_onsets(log, 0.9)
    np.testing.assert_allclose(onsets, [1.03, 1.09, 1.245, 1.495], atol=1e-9)
    assert timing["T_ds_s"] == pytest.approx(0.12) and timing["T_ss_s"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="t_after_s"):
        phase_quarter_onsets(log, 1.9)
    with pytest.raises(ValueError, match="before the single support"):
        phase_quarter_onsets(SimpleNamespace(t_s=t[:150], in_ss=in_ss[:150]), 0.9)


def _log(t, com, fell=None, xi_step=None, in_ss=None, p_stance=None):
    n = t.size
    z = np.zeros(n, bool)
    return SimpleNamespace(
        t_s=t, com_W=com, fell=z if fell is None else fell, self_collision=z,
        xi_step_W=np.zeros((n, 2)) if xi_step is None else xi_step, qp_ok=~z, wbc_ok=~z,
        in_ss=z if in_ss is None else in_ss, swing_left=z,
        p_stance_W=np.zeros((n, 2)) if p_stance is None else p_stance)


def test_summarize_speed_deviation_and_recovery():
    """A CoM moving at 0.3 m/s along x with a lateral bump of 0.1 m and a push whose step
    error settles 0.4 s after the onset."""
    t = np.round(np.arange(0.01, 6.0, 0.01), 3)
    y = 0.1 * np.exp(-((t - 3.0) / 0.2) ** 2)
    com = np.stack([0.3 * t, y, np.full_like(t, 0.83)], -1)
    xs = np.zeros((t.size, 2))
    xs[(t >= 2.0) & (t < 2.4), 1] = 0.05  # step part of the DCM error, 2.0-2.4 s
    cfg = SimConfig()
    out = summarize(_log(t, com, xi_step=xs), [(300.0, 90.0, 2.0)], cfg, v_ref_W=(0.3, 0.0))
    assert not out["fell"] and out["fall_time_s"] is None
    assert out["mean_speed_mps"] == pytest.approx(0.3, rel=1e-9)
    assert out["max_lateral_dev_m"] == pytest.approx(0.1, abs=1e-3)
    (p,) = out["pushes"]
    assert p["recovered"] and p["window_complete"]
    assert p["recovery_time_s"] == pytest.approx(0.4, abs=0.011)


def test_summarize_fall_before_the_window_ends():
    t = np.round(np.arange(0.01, 4.0, 0.01), 3)
    com = np.stack([0.3 * t, 0 * t, np.full_like(t, 0.83)], -1)
    fell = t >= 2.5
    out = summarize(_log(t, com, fell=fell), [(500.0, 0.0, 2.0)], SimConfig())
    assert out["fell"] and out["fall_time_s"] == pytest.approx(2.5)
    assert not out["pushes"][0]["recovered"] and out["pushes"][0]["recovery_time_s"] is None


def test_touchdowns_are_the_ss_to_ds_switches():
    t = np.round(np.arange(0.0, 1.0, 0.1), 3)
    in_ss = np.array([0, 1, 1, 0, 0, 1, 1, 1, 0, 0], bool)
    p = np.arange(20.0).reshape(10, 2)
    tds = touchdowns(_log(t, np.zeros((10, 3)), in_ss=in_ss, p_stance=p))
    assert [td[0] for td in tds] == [0.3, 0.8]
    np.testing.assert_array_equal(tds[0][2], p[3])
    np.testing.assert_array_equal(tds[0][3], p[2])
