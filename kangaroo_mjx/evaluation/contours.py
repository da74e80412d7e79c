"""Maximal-recoverable-disturbance contours (paper section "Experiments"): an SVM with an RBF
kernel separates recovered from failed pushes in the plane of the push vector, and its boundary
gives, per direction, the largest force the robot recovers from.

The features are the push vector ``F (cos d, sin d) / force_scale_N`` (heading frame; 0 deg
forward, 90 deg left), so the RBF width is in units of ``force_scale_N``. ``fit_svm`` chooses C
and gamma by stratified k-fold cross-validation (``GridSearchCV``, accuracy) and reports them.
``max_force`` walks each direction outward from 0 N in ``force_step_N`` steps and returns the
last force before the decision function first turns negative (failure): the contour's radius.
``contour_area`` is the area of the polygon through the contour points [N^2]. ``bootstrap``
resamples the trials with replacement and refits (with the cross-validated C and gamma) to give
a percentile band per direction and for the area; ``area_ratio`` pairs two methods' bootstrap
areas. Everything is plain numpy + scikit-learn, reproducible from a seed.
"""

from __future__ import annotations

import numpy as np

DEFAULT_C = (0.3, 1.0, 3.0, 10.0, 30.0)
DEFAULT_GAMMA = (0.3, 1.0, 3.0, 10.0)


def features(force_N, direction_deg, force_scale_N: float = 800.0):
    """[N, 2] push vectors in the heading frame, divided by ``force_scale_N``."""
    f = np.asarray(force_N, float) / force_scale_N
    d = np.deg2rad(np.asarray(direction_deg, float))
    return np.stack([f * np.cos(d), f * np.sin(d)], axis=-1)


def fit_svm(force_N, direction_deg, success, *, C=DEFAULT_C, gamma=DEFAULT_GAMMA,
            folds: int = 5, force_scale_N: float = 800.0, seed: int = 0):
    """(fitted sklearn SVC, dict of the chosen C, gamma and the cross-validated accuracy).

    Where every trial has the same outcome no boundary can be fitted; the returned model is
    then a constant classifier (``ConstantModel``) and the dict says so.

    Raises:
      ValueError: for inputs of different lengths or fewer than 2 * ``folds`` trials.
    """
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.svm import SVC

    y = np.asarray(success, bool)
    X = features(force_N, direction_deg, force_scale_N)
    if X.shape[0] != y.shape[0]:
        raise ValueError(f"force_N, direction_deg and success must have one length, got "
                         f"{X.shape[0]} and {y.shape[0]}")
    if y.size < 2 * folds:
        raise ValueError(f"at least {2 * folds} trials are needed for {folds}-fold "
                         f"cross-validation, got {y.size}")
    if y.all() or not y.any():
        return ConstantModel(bool(y[0])), dict(C=None, gamma=None, cv_accuracy=1.0,
                                               constant=bool(y[0]))
    k = int(min(folds, y.sum(), (~y).sum()))
    if k < 2:  # one trial of a class: no stratified split, take the middle of the grids
        model = SVC(kernel="rbf", C=C[len(C) // 2], gamma=gamma[len(gamma) // 2]).fit(X, y)
        return model, dict(C=model.C, gamma=model.gamma, cv_accuracy=None, constant=None)
    search = GridSearchCV(SVC(kernel="rbf"), dict(C=list(C), gamma=list(gamma)),
                          cv=StratifiedKFold(k, shuffle=True, random_state=seed))
    search.fit(X, y)
    best = search.best_estimator_
    return best, dict(C=float(best.C), gamma=float(best.gamma),
                      cv_accuracy=float(search.best_score_), constant=None)


class ConstantModel:
    """A classifier that answers one class everywhere (all trials succeeded, or none did)."""

    def __init__(self, success: bool):
        self.success = success

    def decision_function(self, X):
        return np.full(len(X), 1.0 if self.success else -1.0)


def max_force(model, directions_deg, *, f_max_N: float = 800.0, force_step_N: float = 2.0,
              force_scale_N: float = 800.0):
    """[D] largest recovered force per direction [N]: the last force of the walk outward from
    0 N before the SVM's decision function first turns negative (``f_max_N`` if it never
    does, 0 if it is negative already at the first step)."""
    forces = np.arange(force_step_N, f_max_N + 1e-9, force_step_N)
    d = np.asarray(directions_deg, float)
    F, D = np.meshgrid(forces, d)
    score = model.decision_function(features(F.ravel(), D.ravel(), force_scale_N))
    ok = score.reshape(F.shape) >= 0.0
    first_fail = np.where(ok.all(axis=1), forces.size, np.argmin(ok, axis=1))
    out = np.where(first_fail == 0, 0.0, forces[np.maximum(first_fail - 1, 0)])
    return np.where(first_fail >= forces.size, f_max_N, out)


def contour_area(directions_deg, radius_N):
    """Area [N^2] of the polygon through the points ``radius (cos d, sin d)`` (directions in
    increasing order, spanning the circle)."""
    d = np.deg2rad(np.asarray(directions_deg, float))
    r = np.asarray(radius_N, float)
    dd = np.diff(np.concatenate([d, d[:1] + 2 * np.pi]))
    return float(0.5 * np.sum(r * np.roll(r, -1) * np.sin(dd)))


def bootstrap(force_N, direction_deg, success, directions_deg, *, C, gamma,
              n_boot: int = 200, seed: int = 0, f_max_N: float = 800.0,
              force_step_N: float = 2.0, force_scale_N: float = 800.0,
              level: float = 0.95):
    """Percentile bands of the contour and its area from ``n_boot`` resamples of the trials.

    Returns:
      dict with ``lo_N`` and ``hi_N`` [D] (the band per direction), ``area_lo`` and
      ``area_hi`` [N^2], and ``areas`` [n_boot] (for ratios between methods).
    """
    from sklearn.svm import SVC

    rng = np.random.default_rng(seed)
    y = np.asarray(success, bool)
    X = features(force_N, direction_deg, force_scale_N)
    radii, areas = [], []
    for _ in range(n_boot):
        idx = rng.integers(0, y.size, y.size)
        yb = y[idx]
        if yb.all() or not yb.any() or C is None:
            model = ConstantModel(bool(yb[0]))
        else:
            model = SVC(kernel="rbf", C=C, gamma=gamma).fit(X[idx], yb)
        r = max_force(model, directions_deg, f_max_N=f_max_N, force_step_N=force_step_N,
                      force_scale_N=force_scale_N)
        radii.append(r)
        areas.append(contour_area(directions_deg, r))
    radii, areas = np.asarray(radii), np.asarray(areas)
    q = (1.0 - level) / 2 * 100
    return dict(lo_N=np.percentile(radii, q, axis=0),
                hi_N=np.percentile(radii, 100 - q, axis=0),
                area_lo=float(np.percentile(areas, q)),
                area_hi=float(np.percentile(areas, 100 - q)), areas=areas)


def area_ratio(areas_a, areas_b, level: float = 0.95):
    """(median, lo, hi, n) of ``area_a / area_b`` over the paired bootstrap resamples whose
    ``area_b`` is positive (``n`` of them); all None where none is."""
    a, b = np.asarray(areas_a, float), np.asarray(areas_b, float)
    ok = b > 0.0
    if not ok.any():
        return None, None, None, 0
    ratio = a[ok] / b[ok]
    q = (1.0 - level) / 2 * 100
    return (float(np.median(ratio)), float(np.percentile(ratio, q)),
            float(np.percentile(ratio, 100 - q)), int(ok.sum()))
