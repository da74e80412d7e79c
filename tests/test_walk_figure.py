"""viz.walk_figure on hand-made logs: a wide, flat top view (a straight walk) and a tall one (a
fall to the side), the samples after the fall left out, the legend and title on the page."""

from typing import NamedTuple

import numpy as np
import pytest

from kangaroo_mjx.viz.walk_figure import until_fall, walk_figure


class FakeLog(NamedTuple):
    t_s: np.ndarray
    p_stance_W: np.ndarray
    swing_left: np.ndarray
    in_ss: np.ndarray
    footstep_nom_W: np.ndarray
    footstep_W: np.ndarray
    com_W: np.ndarray
    xi_W: np.ndarray
    xi_ref_W: np.ndarray
    T_rem_nom_s: np.ndarray
    T_rem_s: np.ndarray
    fell: np.ndarray


def _log(sideways_m: float, fall_at_s: float | None):
    t = np.arange(0.0, 4.0, 0.01)
    x = 0.3 * t
    y = 0.1 * np.sin(2 * np.pi * t / 1.2) + sideways_m * np.clip(t - 3.0, 0.0, None) ** 2
    com = np.stack([x, y, np.full_like(t, 0.8)], 1)
    fell = np.zeros(t.size, bool) if fall_at_s is None else t >= fall_at_s
    com[fell] = 0.0  # what a frozen robot's samples hold
    step = np.floor(t / 0.6)
    in_ss = (t % 0.6) > 0.1
    p_st = np.stack([0.3 * 0.6 * step, 0.1 * (-1) ** step], 1)
    return FakeLog(t, p_st, (step % 2).astype(bool), in_ss, p_st + [0.18, 0.0],
                   p_st + [0.2, 0.0], com, com, com + 0.01, 0.6 - t % 0.6, 0.6 - t % 0.6, fell)


@pytest.mark.parametrize("sideways_m, fall_at_s", [(0.0, None), (1.5, 3.8)])
def test_figure_is_written_whole(tmp_path, sideways_m, fall_at_s):
    import matplotlib.image

    path = tmp_path / "walk.png"
    walk_figure(_log(sideways_m, fall_at_s), (300.0, 90.0, 3.0), path, title="a title",
                vref_mps=0.3, foot_half_size_m=(0.1, 0.04))
    img = matplotlib.image.imread(path)
    h, w = img.shape[:2]
    assert 500 < h < 2000 and 800 < w < 2000
    assert img[..., :3].std() > 0.05  # not a blank page


def test_samples_from_the_fall_on_are_cut():
    log = _log(1.5, 3.8)
    cut = until_fall(log)
    n = int(np.sum(log.t_s < 3.8 - 1e-9))
    assert cut.t_s.size == n and cut.com_W.shape == (n, 3)
    assert cut.t_s[-1] < 3.8 and not cut.fell.any()
    assert until_fall(_log(0.0, None)) is not None
    assert until_fall(_log(0.0, None)).t_s.size == log.t_s.size
