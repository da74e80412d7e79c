"""The contour analysis against synthetic trials whose true boundary is known: an ellipse of
recoverable forces (400 N forward/back, 250 N sideways)."""

import numpy as np
import pytest

from kangaroo_mjx.evaluation import contours as C


def _true_radius(d_deg, a=400.0, b=250.0):
    d = np.deg2rad(d_deg)
    return a * b / np.sqrt((b * np.cos(d)) ** 2 + (a * np.sin(d)) ** 2)


def _trials(n, seed=0):
    rng = np.random.default_rng(seed)
    f = rng.uniform(0, 800, n)
    d = rng.uniform(0, 360, n)
    return f, d, f < _true_radius(d)


def test_polygon_area_of_a_circle_and_an_ellipse():
    d = np.arange(0, 360, 1.0)
    assert C.contour_area(d, np.full(d.size, 300.0)) == pytest.approx(np.pi * 300**2, rel=1e-3)
    assert C.contour_area(d, _true_radius(d)) == pytest.approx(np.pi * 400 * 250, rel=1e-3)


def test_svm_boundary_recovers_the_ellipse():
    f, d, ok = _trials(1500)
    model, info = C.fit_svm(f, d, ok, folds=3)
    dirs = np.arange(0, 360, 5.0)
    r = C.max_force(model, dirs)
    err = np.abs(r - _true_radius(dirs))
    assert info["cv_accuracy"] > 0.95 and info["C"] in C.DEFAULT_C
    assert np.median(err) < 20.0 and err.max() < 60.0, err
    area = C.contour_area(dirs, r)
    assert area == pytest.approx(np.pi * 400 * 250, rel=0.06)


def test_bootstrap_band_covers_the_truth_and_ratio_of_equal_methods_is_one():
    f, d, ok = _trials(600, seed=1)
    model, info = C.fit_svm(f, d, ok, folds=3)
    dirs = np.arange(0, 360, 15.0)
    band = C.bootstrap(f, d, ok, dirs, C=info["C"], gamma=info["gamma"], n_boot=30, seed=0)
    truth = _true_radius(dirs)
    inside = (band["lo_N"] - 25 <= truth) & (truth <= band["hi_N"] + 25)
    assert inside.mean() >= 0.9, (band["lo_N"], truth, band["hi_N"])
    assert band["area_lo"] < np.pi * 400 * 250 * 1.05 and band["area_hi"] > np.pi * 400 * 250 * 0.95
    med, lo, hi, n = C.area_ratio(band["areas"], band["areas"])
    assert med == pytest.approx(1.0) and lo == pytest.approx(1.0) and n == 30
    assert C.area_ratio([1.0, 2.0], [0.0, 0.0]) == (None, None, None, 0)
    assert C.area_ratio([1.0, 3.0], [0.0, 1.0])[3] == 1  # a zero baseline area is left out


def test_all_successes_or_failures_give_a_constant_contour():
    f, d, _ = _trials(40)
    model, info = C.fit_svm(f, d, np.ones(40, bool), folds=3)
    assert info["constant"] is True
    np.testing.assert_array_equal(C.max_force(model, [0, 90], f_max_N=800), [800, 800])
    model, _ = C.fit_svm(f, d, np.zeros(40, bool), folds=3)
    np.testing.assert_array_equal(C.max_force(model, [0, 90]), [0, 0])
    with pytest.raises(ValueError, match="at least 6 trials"):
        C.fit_svm(f[:4], d[:4], np.ones(4, bool), folds=3)
