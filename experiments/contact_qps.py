"""The WBC QPs of the pushed robots in the ticks before their first leg contact (or their fall):
which rows and limits bind, and whether the QP has a solution at all.

Usage::

    python -m experiments.contact_qps [--method rule] [--forces 150,250,350] [--directions 8]
        [--onsets 3.05,3.35] [--rule KEY=VALUE ...] [--controller KEY=VALUE ...]
        [--window-s 0.1] [--out results/contact_qps.json] [--save-qps QPS.npz]

The robots, pushes and methods are those of ``experiments.leg_contacts`` (the same arguments
and the same start: branched from one recorded unpushed walk). The batch runs one policy step
(20 ticks) per compiled call, and each tick also returns the WBC QP it solves (the controller's
own targets, ``WalkingController.wbc_targets``, and ``wbc_jax.build_wbc_qp``, float32) with the
leg capsules' gaps. For each robot the QPs of the last ``--window-s`` before its first leg
contact are kept (the tick whose physics step raised the contact flag is the last); for a
robot that falls without a contact, those before its fall.

Each kept QP is then solved in float64 by PIQP (an independent solver; ``qp_reference``), and
classified (``classify_qp``):

- **infeasible** (PIQP reports it primal infeasible). Without the leg-clearance rows the QP
  always has a point (no contact force, no torque, free fall), so an infeasible QP is one whose
  clearance rows ask for more than the torque limits and the contacts allow. Two elastic
  problems (``min_violation``: the least total violation of one group of rows with the others
  held, a linear program) say by how much: the clearance rows' violation [m/s^2] with the torque
  limits held, and the torque limits' [Nm, N] with the clearance rows held, joint by joint.
- **solved**: at PIQP's solution, the actuated joints at a torque limit (within 0.1 % of the
  limit's range), the clearance rows at their bound, and for each loaded sole the corners that
  carry no force (two or more: the centre of pressure on the sole's edge, the foot about to
  tip) and friction at the pyramid's limit (``|f_x| + |f_y| >= 0.99 mu f_z`` in the sole frame).

The tick's own solve (``qp_jax`` in the controller) is reported beside it: the same QP, solved
again with the WBC's solver, must give the status the tick logged (``tick_status_agrees``),
which checks that the kept QP is the one the tick solved.

With the clearance rows on, the gaps of every tick from the onset also say how the pair that
touched closed in (``approach``): where its gap last came below the rows' band, its closing
speed there, the smallest gap the barrier alone would allow from there (``barrier_min_gap``:
the rows bound the approach, they do not forbid crossing), and what the row asks of the gap's
acceleration against what the robot realised.

Output (``--out``): the run header, the settings, per robot (``force_N``, ``direction_deg``,
``onset_s``, ``event``: ``contact`` or ``fall``, ``event_dt_s`` after the onset, the window's
counts, ``mean_min_gap_mm`` (the window's mean of the smallest pair gap), ``approach``) and
``summary``: for the contact windows and the fall windows apart,
the QPs kept, the tick's failed solves, PIQP's statuses, the joints at a torque limit (solved
QPs), the rows at their bound, the tipping and sliding soles, over the infeasible QPs the
median and largest violations and the joints whose limits the elastic problem exceeds, and
for the contacts the approaches' counts and medians. ``--save-qps`` writes the
kept QPs (``wbc_jax.WBCQP`` fields and ``t_s``, the format of ``tools.wbc_replay --save``).
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import logging
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import run_info, setup_logging
from experiments.leg_contacts import add_push_args, build, check_push_args, pushed_start
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.validation import key_values

log = logging.getLogger("kangaroo_mjx.experiments.contact_qps")

N_TORQUE = 12  # the WBC QP's first general rows are the actuated joints' torque rows
LIMIT_FRAC = 1e-3  # a torque within this fraction of its limit's range counts as at the limit
ROW_TOL = 1e-6  # a clearance row within this of its bound [m/s^2] (scaled by max(1, |l|))
UNLOADED_N = 1e-3  # a corner carrying less than this [N] carries no force
FRICTION_FRAC = 0.99  # |f_x| + |f_y| >= this times mu f_z: friction at the pyramid's limit


def min_violation(qp, relax, weight=None, reg: float = 1e-9):
    """The least total violation of the general rows ``relax`` with every other row, bound and
    equality held: ``min sum_i w_i s_i`` over ``(x, s)`` with ``l_i - s_i <= A_i x <= u_i + s_i``
    for ``i`` in ``relax``, ``s >= 0`` (a linear program, with ``reg`` ||x||^2 / 2 to make
    PIQP's problem strictly convex), solved by PIQP in float64.

    Args:
      qp: a ``wbc_jax.WBCQP`` (or any object with its fields) as numpy arrays, one QP.
      relax: [k] indices of the general rows (of ``qp.A``) to relax.
      weight: [k] weights of their violations (default 1).
      reg: the regularisation of x.

    Returns:
      (PIQP status name, s [k] the violations in the rows' units, or None unless solved).
    """
    from kangaroo_mjx.qp_reference import piqp_result

    A, l, u = (np.asarray(v, float) for v in (qp.A, qp.l, qp.u))
    relax = np.asarray(relax, int)
    w_all = np.ones(relax.size) if weight is None else np.asarray(weight, float)
    # rows with both sides infinite are left out (PIQP warns of them; their violation is 0)
    live = np.isfinite(l) | np.isfinite(u)
    on = live[relax]
    rel, w = relax[on], w_all[on]
    n, k = A.shape[1], rel.size
    # the held rows as they are, then the relaxed rows' lower and upper sides apart, with s
    held = np.setdiff1d(np.flatnonzero(live), relax)
    E = np.eye(k)
    G = np.concatenate([np.concatenate([A[held], np.zeros((held.size, k))], 1),
                        np.concatenate([A[rel], E], 1),
                        np.concatenate([A[rel], -E], 1)])
    inf = np.full(k, np.inf)
    hl = np.concatenate([l[held], l[rel], -inf])
    hu = np.concatenate([u[held], inf, u[rel]])
    H = reg * np.eye(n + k)
    g = np.concatenate([np.zeros(n), w])
    lb = np.concatenate([np.asarray(qp.lb, float), np.zeros(k)])
    ub = np.concatenate([np.asarray(qp.ub, float), inf])
    A_eq = np.concatenate([np.asarray(qp.A_eq, float), np.zeros((qp.A_eq.shape[0], k))], 1)
    status, y = piqp_result(H, g, lb, ub, G, hl, hu, A_eq, np.asarray(qp.b_eq, float), eps=None)
    if y is None:
        return status, None
    s = np.zeros(relax.size)
    s[on] = np.maximum(y[n:], 0.0)
    return status, s


def sole_loads(x, G, nv: int, mu: float):
    """Per sole (left, right): whether it carries force, its corners without force, and its
    friction use ``(|f_x| + |f_y|) / (mu f_z)`` in the sole frame (0 for an unloaded sole).

    Args:
      x: [nv + 32] a WBC QP solution ``[qdd, rho]`` (``wbc_jax``: 2 soles x 4 corners x 4 edges).
      G: [nv, 32] the QP's generators (a sole out of contact has zero columns).
      nv: generalised velocities; mu: the friction coefficient of the pyramid.

    Returns:
      list of two dicts ``loaded`` (bool), ``unloaded_corners`` (int), ``friction_use``.
    """
    from kangaroo_mjx import wbc_jax

    rho = np.asarray(x[nv:], float).reshape(2, wbc_jax.N_CORNERS, wbc_jax.N_EDGES)
    e = wbc_jax.pyramid_edges(mu)
    in_contact = np.abs(np.asarray(G, float)).reshape(nv, 2, -1).max(axis=(0, 2)) > 0
    out = []
    for f in range(2):
        f_loc = rho[f].sum(0) @ e
        loaded = bool(in_contact[f] and f_loc[2] > UNLOADED_N)
        out.append(dict(loaded=loaded,
                        unloaded_corners=int((rho[f].sum(1) < UNLOADED_N).sum()) if loaded else 0,
                        friction_use=(float((abs(f_loc[0]) + abs(f_loc[1])) / (mu * f_loc[2]))
                                      if loaded else 0.0)))
    return out


def classify_qp(qp, mu: float, n_clear: int):
    """What binds in one WBC QP (module docstring), from PIQP's float64 solves.

    Args:
      qp: a ``wbc_jax.WBCQP`` as numpy arrays (one QP; its first 12 general rows the torque
        rows, then ``n_clear`` leg-clearance rows).
      mu: the pyramid's friction coefficient; n_clear: 0 or 9.

    Returns:
      dict: ``piqp`` (status name); solved: ``at_limit`` [12] bool (torque rows at a limit),
      ``clear_active`` [n_clear] bool, ``soles`` (``sole_loads``); infeasible:
      ``clear_violation`` [n_clear] [m/s^2] (torque limits held) and ``torque_excess`` [12]
      [Nm, N] (clearance rows held), each None where its elastic problem did not solve.
    """
    from kangaroo_mjx.qp_reference import piqp_result

    A, l, u = (np.asarray(v, float) for v in (qp.A, qp.l, qp.u))
    live = np.isfinite(l) | np.isfinite(u)  # rows with both sides infinite left out
    status, x = piqp_result(qp.H, qp.g, qp.lb, qp.ub, A[live], l[live], u[live], qp.A_eq,
                            qp.b_eq, eps=None)
    out = dict(piqp=status)
    nv = np.asarray(qp.G).shape[0]
    if x is not None:
        r = A @ x
        tq, lt, ut = r[:N_TORQUE], l[:N_TORQUE], u[:N_TORQUE]
        out["at_limit"] = (np.minimum(tq - lt, ut - tq) <= LIMIT_FRAC * (ut - lt)).tolist()
        rc, lc = r[N_TORQUE:N_TORQUE + n_clear], l[N_TORQUE:N_TORQUE + n_clear]
        out["clear_active"] = (np.isfinite(lc) & (rc - lc <= ROW_TOL * np.maximum(1.0, abs(lc)))
                               ).tolist()
        out["soles"] = sole_loads(x, qp.G, nv, mu)
    elif "INFEASIBLE" in status and n_clear:
        _, s_c = min_violation(qp, np.arange(N_TORQUE, N_TORQUE + n_clear))
        _, s_t = min_violation(qp, np.arange(N_TORQUE))
        out["clear_violation"] = None if s_c is None else s_c.tolist()
        out["torque_excess"] = None if s_t is None else s_t.tolist()
    return out


def barrier_min_gap(gap_m: float, rate_mps: float, clear_m: float, kp: float) -> float:
    """The smallest gap [m] that the leg-clearance barrier alone lets a pair reach, followed
    exactly from gap ``gap_m`` closing at ``-rate_mps`` (rate < 0: closing).

    While the pair closes, the row holds ``h_dd >= -kp h - kd h_d`` (``h = gap - clear_m``,
    ``kd = 2 sqrt(kp)``); at equality that is a critically damped return, ``h(t) = (h0 + (h_d0
    + w h0) t) e^{-w t}`` with ``w = sqrt(kp)``, whose smallest value (at the turn, ``h_d =
    0``) is below 0, i.e. the gap below the clearance, when ``h_d0 + w h0 < 0``. A pair
    closing faster than ``w (gap - clear)`` passes the clearance: the barrier bounds the
    approach, it does not forbid crossing.

    Args:
      gap_m: the gap where the row comes on [m]; rate_mps: its rate [m/s];
      clear_m: the clearance ``WBCConfig.leg_clear_m`` [m]; kp: the barrier's stiffness
        [1/s^2].

    Returns:
      The smallest gap [m] (``gap_m`` itself for a pair that opens).
    """
    w = math.sqrt(kp)
    h0 = gap_m - clear_m
    if rate_mps >= 0.0:
        return gap_m
    a = rate_mps + w * h0
    if a >= 0.0:  # (then h0 > 0) h decays to 0 without crossing: the infimum is the clearance
        return clear_m
    t = (a - w * h0) / (w * a)  # h_d(t) = 0
    return clear_m + (h0 + a * t) * math.exp(-w * t)


def approach(gaps_m, dt_s: float, band_m: float, clear_m: float, kp: float):
    """How the pair that touched closed in: from the gaps of every tick up to the contact.

    Args:
      gaps_m: [T, 9] the leg capsule pairs' gaps [m] at each tick, the contact's tick last.
      dt_s: the tick [s]; band_m, clear_m, kp: ``WBCConfig.leg_clear_act_m``,
        ``leg_clear_m``, ``kp_leg_clear``.

    Returns:
      dict: ``pair`` (index of the pair with the smallest gap at the last tick), ``entry_tick``
      (the index of the tick the figures below are taken at: the entry, at least the third),
      ``entry_before_s`` (time from the tick at which its gap last came below ``band_m`` to
      the contact; None if it never was above), ``closing_mps`` (its closing speed there,
      over the two ticks before), ``barrier_min_gap_mm`` (``barrier_min_gap`` from there),
      ``hdd_required_mps2`` and ``hdd_realised_mps2`` (the mean over the ticks from the entry
      to the contact of what the row asks of the gap's acceleration, ``-kp h - kd min(h_d,
      0)``, and of the gap's second difference).
    """
    g = np.asarray(gaps_m, float)
    pair = int(np.argmin(g[-1]))
    x = g[:, pair]
    above = np.flatnonzero(x >= band_m)
    k = int(above[-1]) + 1 if above.size else 0
    out = dict(pair=pair, entry_before_s=None if not above.size else
               round((x.size - 1 - k) * dt_s, 4))
    k0 = max(k, 2)
    out["entry_tick"] = k0
    rate = (x[k0] - x[k0 - 2]) / (2 * dt_s) if x.size > 2 else 0.0
    out["closing_mps"] = round(float(-rate), 3)
    out["barrier_min_gap_mm"] = round(1000.0 * barrier_min_gap(float(x[k0 if x.size > 2 else
                                                                       0]), float(rate),
                                                              clear_m, kp), 1)
    if x.size - k0 >= 3:
        h = x[k0:] - clear_m
        hd = np.gradient(x, dt_s)[k0:]
        req = -kp * h - 2.0 * math.sqrt(kp) * np.minimum(hd, 0.0)
        real = (x[k0 + 1:] - 2 * x[k0:-1] + x[k0 - 1:-2]) / dt_s**2
        out["hdd_required_mps2"] = round(float(req[:-1].mean()), 2)
        out["hdd_realised_mps2"] = round(float(real.mean()), 2)
    return out


def feet_at(rec) -> dict:
    """The feet at one tick: ``rec`` [7] = (in contact left, right; sole speeds left, right
    [m/s]; swing reference speeds left, right [m/s]; the remaining phase time T_rem [s]).

    Returns:
      dict ``support`` (``"single"``, ``"double"`` or ``"none"``), ``swing_mps`` and
      ``swing_ref_mps`` (the foot out of contact in single support, else None), ``stance_mps``
      (the fastest foot in contact, None if none), ``T_rem_s``.
    """
    c, v, v_ref, t_rem = rec[:2] > 0.5, rec[2:4], rec[4:6], float(rec[6])
    n = int(c.sum())
    sw = int(np.flatnonzero(~c)[0]) if n == 1 else None
    return dict(support={2: "double", 1: "single", 0: "none"}[n],
                swing_mps=None if sw is None else round(float(v[sw]), 3),
                swing_ref_mps=None if sw is None else round(float(v_ref[sw]), 3),
                stance_mps=round(float(v[c].max()), 3) if n else None,
                T_rem_s=round(t_rem, 3))


def policy_step_with_qps(driver, c, v_ref_W, pushes):
    """``PolicyDriver.policy_step`` that also returns each tick's WBC QP (the tick's targets
    are computed once more beside ``WalkingSim.step``: a diagnostic, the control step is
    unchanged).

    Returns:
      (carry as ``policy_step`` returns it, WBCQP [ticks, ...], TickLog [ticks], leg gaps
      [ticks, 9] [m] or None without the clearance rows, feet [ticks, 6]: the soles in
      contact (left, right; 1 or 0), their speeds [m/s] and their swing references' speeds
      [m/s]).
    """
    from kangaroo_mjx import wbc_jax

    sim, ctl = driver.sim, driver.sim.ctl
    a = driver.action(c)
    params = driver.env.step_params(a)
    rows = ctl.wbc_cfg.leg_clear_m is not None

    def tick(s, _):
        c_in, q, v = sim._controller_inputs(s)
        dyn, tgt = ctl.wbc_targets(c_in, q, v, v_ref_W, mode=sim.cfg.mode, params=params)
        with jax.default_matmul_precision(ctl.wbc_cfg.qp_matmul_precision):
            qp = wbc_jax.build_wbc_qp(ctl.wbc_cfg, dyn, tgt, ctl.tau_max)
            gaps = wbc_jax.leg_clearance_rows(ctl.wbc_cfg, dyn)[2] if rows else None
        speed = lambda v: jnp.sqrt(jnp.sum(v * v, -1))  # noqa: E731
        feet = jnp.concatenate([tgt.in_contact.astype(dyn.M.dtype), speed(dyn.v_sole_W[:, :3]),
                                speed(tgt.v_swing_ref_W)])
        s_new, lg = sim.step(s, v_ref_W, pushes, params)
        return s_new, (qp, lg, gaps, feet)

    s_new, (qps, lgs, gaps, feet) = jax.lax.scan(tick, c.sim, None, length=driver.ticks)
    return (driver.carry_after(s_new, jax.tree.map(lambda x: x[-1], lgs), a),
            qps, lgs, gaps, feet)


def main(argv=None) -> int:
    from kangaroo_mjx import qp_jax, wbc_jax
    from kangaroo_mjx.controller import ControllerConfig
    from kangaroo_mjx.cpu_batch import group_vmap
    from kangaroo_mjx.policy import PolicyDriver
    from kangaroo_mjx.region_rule import RegionRuleConfig
    from kangaroo_mjx.robot import RobotInfo

    ap = argparse.ArgumentParser(prog="python -m experiments.contact_qps",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="rule", help="rule or a policy folder (default rule)")
    add_push_args(ap)
    ap.add_argument("--seconds", type=float, default=3.0,
                    help="how long each robot runs after its onset [s], in (0, 10]")
    ap.add_argument("--window-s", type=float, default=0.1,
                    help="the QPs kept before each event [s], in [0.001, 0.5]")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/contact_qps.json"))
    ap.add_argument("--save-qps", type=pathlib.Path, default=None,
                    help="also write the kept QPs to this npz")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    check_push_args(ap, a)
    if not 0.0 < a.seconds <= 10.0:
        ap.error(f"--seconds must be in (0, 10] s, got {a.seconds:g}")
    if not 0.001 <= a.window_s <= 0.5:
        ap.error(f"--window-s must be in [0.001, 0.5] s, got {a.window_s:g}")
    if a.method == "baseline":
        ap.error("--method must be rule or a policy folder (the baseline has no policy steps; "
                 "its WBC QPs: tools.wbc_replay)")
    if a.method != "rule" and not pathlib.Path(a.method).is_dir():
        ap.error(f"--method must be rule or a policy folder, got {a.method!r}")
    try:
        rule_kw = key_values(a.rule, "--rule", RegionRuleConfig)
        ctl_kw = key_values(a.controller, "--controller", ControllerConfig)
        sim, pol = build(a.method, rule_kw, ctl_kw)
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    setup_logging(a.quiet)
    driver = PolicyDriver(sim, pol)
    wcfg = sim.ctl.wbc_cfg
    n_clear = 9 if wcfg.leg_clear_m is not None else 0
    t0 = time.perf_counter()
    rows, c, seconds, pushes, v_ref = pushed_start(sim, driver, a, a.seconds)
    B = len(rows)
    step = jax.jit(group_vmap(lambda c, v, p: policy_step_with_qps(driver, c, v, p), sim.m.nv))
    V = jnp.tile(v_ref, (B, 1))
    W = max(1, int(round(a.window_s / sim.dt_s)))
    ring = collections.defaultdict(collections.deque)  # robot -> deque of tick records
    kept = {}  # robot -> (event, t_event_s, [tick records])
    gap_hist = collections.defaultdict(list)  # robot -> [9] gaps [m] of every tick from onset
    feet_hist = collections.defaultdict(list)  # robot -> [7] feet (policy_step_with_qps), T_rem
    n_steps = int(math.ceil(seconds / (driver.ticks * sim.dt_s) - 1e-9))
    for k in range(n_steps):
        c, qps, lgs, gaps, feet = step(c, V, pushes)
        feet = np.asarray(feet)
        qps, lgs = jax.tree.map(np.asarray, qps), jax.tree.map(np.asarray, lgs)
        gaps = None if gaps is None else np.asarray(gaps)
        for i in range(B):
            if i in kept:
                continue
            for j in range(driver.ticks):
                t = float(lgs.t_s[i, j])
                if t < rows[i, 2]:
                    continue
                rec = dict(t_s=t, wbc_ok=bool(lgs.wbc_ok[i, j]),
                           qp=jax.tree.map(lambda x, i=i, j=j: x[i, j].copy(), qps),
                           gaps=None if gaps is None else gaps[i, j].copy())
                if gaps is not None:
                    gap_hist[i].append(rec["gaps"])
                    feet_hist[i].append(np.concatenate([feet[i, j], [lgs.T_rem_s[i, j]]]))
                dq = ring[i]
                dq.append(rec)
                if len(dq) > W:
                    dq.popleft()
                if lgs.self_collision[i, j] or lgs.fell[i, j]:
                    kept[i] = ("contact" if lgs.self_collision[i, j] else "fall", t, list(dq))
                    del ring[i]
                    break
        if not a.quiet:
            log.info("[contact_qps] t = %.2f s  step %d/%d  events %d/%d  wall %.1f s",
                     float(np.max(lgs.t_s)), k + 1, n_steps, len(kept), B,
                     time.perf_counter() - t0)
        if len(kept) == B:
            break
    sim_wall = time.perf_counter() - t0

    # the tick's own solve again, on the kept QP (checks that it is the QP the tick solved)
    solve = jax.jit(lambda q: wbc_jax.solve_wbc_qp(wcfg, q))
    names = [n.removesuffix("_joint") for n in RobotInfo.from_model(sim.m).joint_ids]
    geoms = ("thigh", "shank", "ankle")
    pair_names = [f"{geoms[p]}-{geoms[q]}" for p in range(3) for q in range(3)][:n_clear]
    trials, groups = [], {"contact": collections.Counter(), "fall": collections.Counter()}
    joints = {g: collections.Counter() for g in groups}
    excess = {g: collections.Counter() for g in groups}
    pairs = {g: collections.Counter() for g in groups}
    viol = {g: [] for g in groups}
    saved = []
    for i in sorted(kept):
        event, t_ev, recs = kept[i]
        cnt, g = collections.Counter(), event
        for rec in recs:
            qp = rec["qp"]
            saved.append((rec["t_s"], qp))
            res = solve(jax.tree.map(jnp.asarray, qp))
            agrees = (int(res.status) == qp_jax.SOLVED) == rec["wbc_ok"]
            cls = classify_qp(qp, wcfg.mu, n_clear)
            cnt["qps"] += 1
            cnt["tick_failed"] += not rec["wbc_ok"]
            cnt["tick_status_agrees"] += agrees
            cnt[f"piqp_{cls['piqp'].removeprefix('PIQP_').lower()}"] += 1
            if "at_limit" in cls:
                at = np.asarray(cls["at_limit"])
                cnt["solved_torque_limit"] += bool(at.any())
                joints[g].update(names[j] for j in np.flatnonzero(at))
                ca = np.asarray(cls["clear_active"], bool)
                cnt["solved_clear_active"] += bool(ca.any())
                pairs[g].update(pair_names[j] for j in np.flatnonzero(ca))
                cnt["solved_sole_tipping"] += any(s["unloaded_corners"] >= 2
                                                  for s in cls["soles"])
                cnt["solved_sole_sliding"] += any(s["friction_use"] >= FRICTION_FRAC
                                                  for s in cls["soles"])
            if cls.get("clear_violation") is not None:
                v = np.asarray(cls["clear_violation"])
                viol[g].append(float(v.sum()))
                pairs[g].update(f"{pair_names[j]} (violated)" for j in np.flatnonzero(v > 1e-6))
            if cls.get("torque_excess") is not None:
                e = np.asarray(cls["torque_excess"])
                excess[g].update(names[j] for j in np.flatnonzero(e > 1e-6))
            if rec["gaps"] is not None:
                cnt["min_gap_mm_sum"] += 1000.0 * float(np.min(rec["gaps"]))
        groups[g] += cnt
        trial = dict(force_N=float(rows[i, 0]), direction_deg=float(rows[i, 1]),
                     onset_s=float(rows[i, 2]), event=event,
                     event_dt_s=round(t_ev - float(rows[i, 2]), 3),
                     **{k: v for k, v in cnt.items() if k != "min_gap_mm_sum"})
        if "min_gap_mm_sum" in cnt:  # the window's mean of the smallest pair gap [mm]
            trial["mean_min_gap_mm"] = round(cnt["min_gap_mm_sum"] / cnt["qps"], 1)
        if event == "contact" and len(gap_hist[i]) >= 3:
            ap_i = approach(np.stack(gap_hist[i]), sim.dt_s, wcfg.leg_clear_act_m,
                            wcfg.leg_clear_m, wcfg.kp_leg_clear)
            ap_i["pair"] = pair_names[ap_i["pair"]]
            ap_i.update(feet_at(feet_hist[i][ap_i["entry_tick"]]))
            trial["approach"] = ap_i
        trials.append(trial)
    summary = {}
    for g, cnt in groups.items():
        n_g = sum(t["event"] == g for t in trials)
        vg = np.asarray(viol[g])
        summary[g] = dict(robots=n_g, **{k: int(v) for k, v in cnt.items()
                                         if k != "min_gap_mm_sum"},
                          joints_at_torque_limit=dict(joints[g].most_common()),
                          torque_limits_exceeded=dict(excess[g].most_common()),
                          clearance_rows=dict(pairs[g].most_common()),
                          clear_violation_mps2=(dict(median=round(float(np.median(vg)), 3),
                                                     max=round(float(vg.max()), 3))
                                                if vg.size else None))
    aps = [t["approach"] for t in trials if "approach" in t]
    if aps:
        def med(key):
            v = [x[key] for x in aps if x.get(key) is not None]
            return round(float(np.median(v)), 3) if v else None

        summary["contact"]["approach"] = dict(
            contacts=len(aps), pairs=dict(collections.Counter(x["pair"] for x in aps)),
            entered_band=sum(x["entry_before_s"] is not None for x in aps),
            barrier_would_cross=sum(x["barrier_min_gap_mm"] < 0 for x in aps),
            median_closing_mps=med("closing_mps"),
            median_entry_before_s=med("entry_before_s"),
            median_hdd_required_mps2=med("hdd_required_mps2"),
            median_hdd_realised_mps2=med("hdd_realised_mps2"),
            support=dict(collections.Counter(x["support"] for x in aps)),
            median_swing_mps=med("swing_mps"), median_swing_ref_mps=med("swing_ref_mps"),
            median_stance_mps=med("stance_mps"), median_T_rem_s=med("T_rem_s"))
    out = run_info(method=a.method, rule=rule_kw, controller=ctl_kw, vref_mps=a.vref,
                   window_s=a.window_s, seconds=a.seconds, n_robots=B,
                   sim_wall_s=round(sim_wall, 1), wall_s=round(time.perf_counter() - t0, 1),
                   summary=summary, trials=trials)
    write_json_atomic(a.out, out)
    if a.save_qps is not None and saved:
        fields = [f.name for f in dataclasses.fields(wbc_jax.WBCQP)]
        a.save_qps.parent.mkdir(parents=True, exist_ok=True)
        np.savez(a.save_qps, t_s=np.array([t for t, _ in saved]),
                 **{n: np.stack([np.asarray(getattr(q, n)) for _, q in saved]) for n in fields})
        print(f"wrote {a.save_qps}")
    for g, s in summary.items():
        log.info("%s windows: %s", g, s)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
