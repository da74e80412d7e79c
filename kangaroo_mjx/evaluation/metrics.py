"""Figures of merit of one simulated robot, from its ``TickLog`` (numpy arrays over time).

``summarize`` gives what ``simulate --json`` reports: fall and self-collision (with their
times), the mean speed along the heading, the largest lateral deviation from the straight
nominal path and the lateral drift, the QP failure counts, and per push whether it was
recovered (no fall within ``SimConfig.recovery_window_s`` of the onset, and the step part of the
DCM error settled below ``settle_xi_step_m`` for ``settle_time_s``) and how fast.
``touchdowns`` lists the landings, ``phase_quarter_onsets`` the push onsets in the middle of the
four phase quarters of a walking cycle (first and second half of a double support and of the
single support after it).
"""

from __future__ import annotations

import numpy as np

from kangaroo_mjx.envs.walking_sim import SimConfig, TickLog
from kangaroo_mjx.frames import heading_axes


def touchdowns(log: TickLog):
    """Every SS -> DS switch of one robot's log: a list of ``(t_s, landed_left, p_landed_W
    [2], p_other_W [2])``, the landed foot (the new stance foot) and the foot it stepped from
    (the stance foot of the single support) [m]."""
    p = np.asarray(log.p_stance_W)
    swl = np.asarray(log.swing_left).astype(bool)
    ss = np.asarray(log.in_ss).astype(bool)
    t = np.asarray(log.t_s)
    return [(float(t[i]), bool(swl[i - 1]), p[i], p[i - 1]) for i in range(1, t.size)
            if ss[i - 1] and not ss[i]]


PHASE_QUARTERS = ("DS first half", "DS second half", "SS first half", "SS second half")


def phase_quarter_onsets(log: TickLog, t_after_s: float):
    """Push onsets [s] in the middle of the four phase quarters of one robot's log.

    The quarters (``PHASE_QUARTERS``) are the first and second half of the first double support
    that starts at or after ``t_after_s``, and of the single support that follows it; the onset
    is the middle of each half (at 1/4 and 3/4 of the phase).

    Args:
      log: one robot's ``TickLog`` (fields ``t_s [T]`` and ``in_ss [T]``).
      t_after_s: earliest start of the double support [s].

    Returns:
      ``(onsets_s, timing)``: four onset times [s], and a dict with ``ds_start_s``,
      ``ss_start_s``, ``T_ds_s`` and ``T_ss_s``.

    Raises:
      ValueError: if the log holds no such double support followed by a whole single support.
    """
    t = np.asarray(log.t_s)
    ss = np.asarray(log.in_ss).astype(bool)
    ds_start = [t[i] for i in range(1, t.size) if ss[i - 1] and not ss[i] and t[i] >= t_after_s]
    if not ds_start:
        raise ValueError(f"no double support starts at or after t_after_s = {t_after_s} s in a "
                         f"log of [{t[0]:.3f}, {t[-1]:.3f}] s")
    t_ds = ds_start[0]
    ss_start = [t[i] for i in range(1, t.size) if not ss[i - 1] and ss[i] and t[i] > t_ds]
    ds_next = [x for x in ds_start if x > t_ds]
    if not ss_start or not ds_next:
        raise ValueError(f"the log ends at {t[-1]:.3f} s, before the single support after the "
                         f"double support at {t_ds:.3f} s is complete")
    t_ss, t_end = ss_start[0], ds_next[0]
    T_ds, T_ss = t_ss - t_ds, t_end - t_ss
    onsets = [t_ds + 0.25 * T_ds, t_ds + 0.75 * T_ds, t_ss + 0.25 * T_ss, t_ss + 0.75 * T_ss]
    return [round(float(x), 3) for x in onsets], dict(
        ds_start_s=float(t_ds), ss_start_s=float(t_ss), T_ds_s=float(T_ds), T_ss_s=float(T_ss))


def _settle_time(t, xi_step_norm, t_from, t_to, thresh, hold_s):
    """First time in [t_from, t_to] from which ``xi_step_norm < thresh`` holds for ``hold_s``
    (or until the end of the log); None if never."""
    idx = np.where((t >= t_from) & (t <= t_to + hold_s))[0]
    if idx.size == 0:
        return None
    ok = xi_step_norm[idx] < thresh
    tt = t[idx]
    for j in range(idx.size):
        if not ok[j] or tt[j] > t_to:
            continue
        later = (tt >= tt[j]) & (tt <= tt[j] + hold_s)
        if ok[later].all():
            return float(tt[j])
    return None


def summarize(log: TickLog, pushes_list, cfg: SimConfig, *, v_ref_W=(0.3, 0.0), yaw_rad=0.0,
              speed_from_s: float = 1.0) -> dict:
    """Figures of merit of one robot's log (numpy arrays with a leading time axis).

    Args:
      log: TickLog of one robot.
      pushes_list: the ``(force_N, dir_deg, t_onset_s)`` pushes of the run.
      cfg: the run's SimConfig.
      v_ref_W: reference velocity [m/s] (for the nominal path).
      yaw_rad: heading [rad].
      speed_from_s: the mean speed is taken over [speed_from_s, end] (the start from rest is
        left out) [s].

    Returns:
      dict with ``fell``, ``fall_time_s``, ``self_collision``, ``collision_time_s``,
      ``mean_speed_mps`` (CoM, along the heading; None when fewer than two samples lie after
      ``speed_from_s`` before any fall), ``max_lateral_dev_m`` (largest CoM offset
      from the nominal straight path through the start), ``lateral_drift_m`` (that offset,
      averaged over the last second), ``pushes`` (each with ``recovered`` and
      ``recovery_time_s``), ``planner_qp_failures``, ``wbc_qp_failures``.
    """
    t = np.asarray(log.t_s)
    com = np.asarray(log.com_W)
    fell = bool(np.asarray(log.fell)[-1])
    fall_idx = np.argmax(np.asarray(log.fell)) if fell else None
    fall_t = float(t[fall_idx]) if fell else None
    coll = np.asarray(log.self_collision)
    fwd, left = (np.asarray(a) for a in heading_axes(yaw_rad))
    alive = np.ones_like(t, bool) if not fell else t < fall_t
    t_a, com_a = t[alive], com[alive]
    rel = com_a[:, :2] - com[0, :2]
    lat = rel @ left
    sel = t_a >= speed_from_s
    if sel.sum() >= 2:
        tt, xx = t_a[sel], rel[sel] @ fwd
        speed = float((xx[-1] - xx[0]) / (tt[-1] - tt[0]))
    else:
        speed = None  # too short a run: no speed, and no NaN that strict JSON would reject
    last = t_a >= (t_a[-1] - 1.0) if t_a.size else alive
    xs = np.linalg.norm(np.asarray(log.xi_step_W), axis=-1)
    out_p = []
    for (f_n, d_deg, t0) in pushes_list:
        t_end = t0 + cfg.recovery_window_s
        ran = t[-1] >= t_end - 2e-3 or fell
        fell_in = fell and fall_t <= t_end
        ts = _settle_time(t, xs, t0 + cfg.push_duration_s, t_end, cfg.settle_xi_step_m,
                          cfg.settle_time_s) if not fell_in else None
        rec = bool(ran and not fell_in and ts is not None)
        out_p.append(dict(force_N=float(f_n), dir_deg=float(d_deg), t_s=float(t0),
                          recovered=rec, recovery_time_s=(ts - t0) if rec else None,
                          window_complete=bool(ran)))
    return dict(
        fell=fell, fall_time_s=fall_t, self_collision=bool(coll[-1]),
        collision_time_s=float(t[np.argmax(coll)]) if coll[-1] else None,
        mean_speed_mps=speed, max_lateral_dev_m=float(np.abs(lat).max()) if lat.size else 0.0,
        lateral_drift_m=float(lat[last].mean()) if lat.size else 0.0,
        pushes=out_p, planner_qp_failures=int((~np.asarray(log.qp_ok)).sum()),
        wbc_qp_failures=int((~np.asarray(log.wbc_ok)).sum()),
        sim_time_s=float(t[-1]))
