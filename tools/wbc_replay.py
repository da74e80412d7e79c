"""The WBC QP at the ticks where it did not solve in a pushed robot, solved again by PIQP.

Usage::

    python -m tools.wbc_replay [--push 300,0,3.05] [--seconds 1.0] [--max-ticks 8]
        [--controller KEY=VALUE ...] [--mode baseline] [--save QPS.npz]
    python -m tools.wbc_replay --float64 QPS.npz
    python -m tools.wbc_replay --sweep QPS.npz [--variants V ...] [--x64] [--w-rho 1e-3,1e-1]

One robot walks from rest at 0.3 m/s (``WalkingSim``, MJX, the mode ``--mode`` with nominal
step parameters; ``--controller`` sets ``ControllerConfig`` fields, e.g.
``leg_clearance_m=0.02``), is pushed once for 0.1 s (``--push FORCE_N,DIR_DEG,ONSET_S``) and
runs tick by tick until the onset plus ``--seconds``. At the first ``--max-ticks`` ticks whose
WBC QP did not report SOLVED, the same QP (``wbc_jax.build_wbc_qp`` of that tick's inputs,
float32) is solved again by PIQP's dense solver in float64 (default settings, keyword
arguments) and by ``qp_jax`` with 200 iterations. Printed per tick: the tick's status,
iterations and residuals (scaled primal, dual, gap), PIQP's status, and the largest
difference [Nm] between the tick's torques and PIQP's (the torques of both taken as the tick
takes them, ``wbc_jax.joint_torques``). A small difference says the
solve stopped near the solution (the residuals did not reach the float32 tolerances); a large
one with PIQP solving says the interior point lost its way; PIQP failing too says the QP has
no solution (or one PIQP cannot find either).

``--save`` writes those QPs (the ``WBCQP`` arrays, stacked) to an npz file; ``--float64 FILE``
then solves each with ``qp_jax`` in float64 (``jax_enable_x64``, the WBC's solver options,
the float64 tolerances) and with PIQP, and prints, one line per QP, both statuses and the
largest difference of their applied torques: whether the interior point fails in float32
only (``--sweep FILE --x64`` with the defaults, QP by QP). ``--sweep FILE`` solves
them, one QP per solve, under each WBC solver variant of ``--variants`` (each a
comma-separated list of ``WBCConfig`` fields, ``KEY=VALUE``; "" = the defaults;
``DEFAULT_VARIANTS`` if not given) in float32, or in float64 with ``--x64``, and prints per
variant how many it solves, its iterations and the torques' largest difference from PIQP's
(median and max over the QPs; both taken as applied, ``applied_torques``), and for QPs with
the leg-clearance rows how far its solutions lie outside them (``row_violation``, the largest
per QP [m/s^2]: a solve that misses its tolerances may break the rows); then, with the
defaults, the same QPs with the contact coefficients' regularisation ``WBCConfig.w_rho``
(1e-5) raised to each ``--w-rho`` value (the rho block of H set to 2 w_rho I; this changes the
QP, not only the solve, so the difference is from PIQP's solution of the saved QP).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np


def piqp_status_and_x(qp):
    """(PIQP status name, x [n] float64 or None) of a ``wbc_jax.WBCQP``: PIQP's dense solver
    at its default settings (``qp_reference.piqp_result``)."""
    from kangaroo_mjx.qp_reference import piqp_result

    return piqp_result(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u, qp.A_eq, qp.b_eq, eps=None)


def float64_check(path) -> int:
    """Solve the QPs saved by ``--save`` with qp_jax in float64 (the WBC's defaults) and with
    PIQP, one line per QP (docstring): ``sweep`` with ``x64`` and ``per_qp``."""
    return sweep(path, ("",), x64=True, per_qp=True)


def _saved(path, dtype):
    """(the saved QPs as one batched ``WBCQP`` in ``dtype``, the default WBC config)."""
    from kangaroo_mjx import wbc_jax
    from kangaroo_mjx.controller import default_wbc_config
    from kangaroo_mjx.robot import RobotInfo, load_model

    z = np.load(path)
    qps = wbc_jax.WBCQP(**{f.name: jnp.asarray(z[f.name], dtype)
                           for f in dataclasses.fields(wbc_jax.WBCQP)})
    return qps, z["t_s"], default_wbc_config(RobotInfo.from_model(load_model()))


DEFAULT_VARIANTS = (
    "qp_keep_best=false", "qp_keep_best=true", "qp_scaling=ruiz,qp_keep_best=false",
    "qp_scaling=ruiz,qp_keep_best=true", "qp_gap_rel=true,qp_keep_best=false",
    "qp_scaling=ruiz,qp_gap_rel=true,qp_keep_best=false",
    "qp_scaling=ruiz,qp_gap_rel=true,qp_keep_best=true",
    "qp_newton=dense,qp_keep_best=false", "qp_newton=dense,qp_keep_best=true",
    "qp_newton=dense,qp_scaling=ruiz,qp_gap_rel=true,qp_keep_best=true")


def variant_config(base, variant: str):
    """``base`` (a ``WBCConfig``) with the comma-separated ``KEY=VALUE`` fields of ``variant``
    set ("" = the defaults)."""
    from kangaroo_mjx import wbc_jax
    from kangaroo_mjx.validation import key_values

    items = [v for v in variant.split(",") if v]
    return base.replace(**key_values(items, "--variants", wbc_jax.WBCConfig))


def applied_torques(qp, x):
    """[12] the torques a WBC solution ``x`` applies (``wbc_jax.joint_torques``), the dynamics'
    rows read back from one saved ``WBCQP``: M from the equality and the first 12 general
    rows' acceleration columns, ``h = (-b_eq, -(l + u) / 2)`` and ``tau_max = (u - l) / 2``
    from ``l = -tau_max - h_a``, ``u = tau_max - h_a`` (``build_wbc_qp``); float64 numpy."""
    import types

    from kangaroo_mjx import wbc_jax

    nv = np.asarray(qp.G).shape[0]
    A_eq, b_eq = np.asarray(qp.A_eq, float), np.asarray(qp.b_eq, float)
    A, l, u = (np.asarray(v, float)[:12] for v in (qp.A, qp.l, qp.u))
    dyn = types.SimpleNamespace(M=np.concatenate([A_eq[:, :nv], A[:, :nv]]),
                                h=np.concatenate([-b_eq, -0.5 * (l + u)]))
    return np.asarray(wbc_jax.joint_torques(dyn, np.asarray(qp.G, float), np.asarray(x, float),
                                            0.5 * (u - l)))


def row_violation(qp, x, first: int = 12):
    """[m - first] how far a solution ``x`` lies outside the general rows after the first
    ``first`` (the WBC's leg-clearance rows after its 12 torque rows): ``max(l - A x, A x - u,
    0)`` per row [m/s^2], 0 for an infinite side; float64 numpy."""
    A = np.asarray(qp.A, float)[first:]
    l, u = (np.asarray(v, float)[first:] for v in (qp.l, qp.u))
    r = A @ np.asarray(x, float)
    with np.errstate(invalid="ignore"):
        below = np.where(np.isfinite(l) & (l > -1e19), l - r, 0.0)
        above = np.where(np.isfinite(u) & (u < 1e19), r - u, 0.0)
    return np.maximum(np.maximum(below, above), 0.0)


def sweep(path, variants=DEFAULT_VARIANTS, w_rho=(), x64: bool = False,
          per_qp: bool = False) -> int:
    """Solve the QPs saved by ``--save`` with ``qp_jax`` under each WBC solver variant, one
    QP per solve, and compare the applied torques with PIQP's (docstring); then, with the
    defaults, with each contact-coefficient regularisation ``w_rho``. ``per_qp`` also prints
    one line per QP."""
    if x64:
        jax.config.update("jax_enable_x64", True)
    from kangaroo_mjx import qp_jax, wbc_jax

    dtype = jnp.float64 if x64 else jnp.float32
    qps, t_s, base = _saved(path, dtype)
    n = t_s.size
    one = [jax.tree.map(lambda a, k=k: a[k], qps) for k in range(n)]
    ref, ref_status, ref_viol = [], [], []
    rows = qps.A.shape[-2] > 12  # the leg-clearance rows are on
    for q in one:
        st, x = piqp_status_and_x(jax.tree.map(np.asarray, q))
        ref.append(applied_torques(q, x) if x is not None else None)
        ref_status.append(st)
        if rows and x is not None:
            ref_viol.append(float(row_violation(q, x).max()))

    def report(label, cfg, qps_k):
        solve = jax.jit(lambda q: wbc_jax.solve_wbc_qp(cfg, q))
        solved, iters, dtau, viol = 0, [], [], []
        for k, (q, r_tau) in enumerate(zip(qps_k, ref, strict=True)):
            r = solve(q)
            solved += int(r.status) == 0
            iters.append(int(r.iterations))
            x = np.where(np.isfinite(np.asarray(r.x)), np.asarray(r.x), 0.0)
            if r_tau is not None:
                dtau.append(float(np.abs(applied_torques(q, x) - r_tau).max()))
            if rows:
                viol.append(float(row_violation(q, x).max()))
            if per_qp:
                print(f"QP {k} (t = {float(t_s[k]):.3f} s): qp_jax "
                      f"{qp_jax.STATUS_NAMES[int(r.status)]} in {int(r.iterations)} "
                      f"iterations; PIQP {ref_status[k]}; "
                      f"max |tau - tau_PIQP| {dtau[-1] if r_tau is not None else np.nan:.3g} Nm",
                      flush=True)
        d = np.asarray(dtau)
        print(f"{label or 'defaults'}: {solved} of {n} solved, iterations median "
              f"{int(np.median(iters))} max {max(iters)}; max |tau - tau_PIQP| over the "
              f"{d.size} PIQP solved: median {np.median(d):.3g} Nm, max {d.max():.3g} Nm",
              flush=True)
        if rows:
            v = np.asarray(viol)
            print(f"    clearance rows: largest violation per QP median {np.median(v):.3g}, "
                  f"90th percentile {np.percentile(v, 90):.3g}, max {v.max():.3g} m/s^2; "
                  f"over 1 m/s^2 in {int((v > 1.0).sum())} of {v.size}", flush=True)

    print(f"{'float64' if x64 else 'float32'}, {n} QPs of {path}; PIQP solved "
          f"{sum(r is not None for r in ref)}"
          + (f", its clearance rows' largest violation {max(ref_viol):.2g} m/s^2"
             if ref_viol else ""))
    for v in variants:
        report(v, variant_config(base, v), one)
    n_rho = qps.G.shape[-1]
    for w in w_rho:
        d = np.zeros(qps.H.shape[-1])
        d[-n_rho:] = 2.0 * (w - base.w_rho)
        bump = jnp.diag(jnp.asarray(d, dtype))
        report(f"w_rho={w:g} (a different QP; PIQP's torques of the saved one)", base,
               [q.replace(H=q.H + bump) for q in one])
    return 0


def main(argv=None) -> int:
    from experiments.common import float_list
    from kangaroo_mjx import wbc_jax
    from kangaroo_mjx.controller import ControllerConfig, WalkingController
    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
    from kangaroo_mjx.robot import load_model
    from kangaroo_mjx.validation import key_values

    ap = argparse.ArgumentParser(prog="python -m tools.wbc_replay",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--push", type=float_list("--push"), default=[300.0, 0.0, 3.05],
                    help="FORCE_N,DIR_DEG,ONSET_S")
    ap.add_argument("--seconds", type=float, default=1.0, help="run this long after the onset")
    ap.add_argument("--max-ticks", type=int, default=8, help="failed ticks to solve again")
    ap.add_argument("--mode", default="baseline", choices=("baseline", "parametrised_qp"))
    ap.add_argument("--controller", nargs="*", default=[], metavar="KEY=VALUE")
    ap.add_argument("--save", default=None, help="write the failed ticks' QPs to this npz")
    ap.add_argument("--float64", default=None, metavar="QPS.npz",
                    help="solve saved QPs in float64 instead of running the robot")
    ap.add_argument("--sweep", default=None, metavar="QPS.npz",
                    help="solve saved QPs with each combination of solver options")
    ap.add_argument("--w-rho", type=float_list("--w-rho", 0.0, 10.0), default=[],
                    help="with --sweep: rho regularisations to try")
    ap.add_argument("--variants", nargs="*", default=None, metavar="KEY=VALUE[,KEY=VALUE]",
                    help="with --sweep: WBCConfig solver variants ('' = the defaults)")
    ap.add_argument("--x64", action="store_true", help="with --sweep: solve in float64")
    a = ap.parse_args(argv)
    if a.float64 is not None:
        return float64_check(a.float64)
    if a.sweep is not None:
        try:
            return sweep(a.sweep, DEFAULT_VARIANTS if a.variants is None else a.variants,
                         a.w_rho, a.x64)
        except ValueError as e:
            ap.error(str(e))
    if len(a.push) != 3:
        ap.error(f"--push must be FORCE_N,DIR_DEG,ONSET_S, got {a.push}")
    if not 0.0 < a.seconds <= 5.0:
        ap.error(f"--seconds must be in (0, 5] s, got {a.seconds:g}")
    if not 1 <= a.max_ticks <= 100:
        ap.error(f"--max-ticks must be in [1, 100], got {a.max_ticks}")
    try:
        ctl_kw = key_values(a.controller, "--controller", ControllerConfig)
        m = load_model()
        sim = WalkingSim(m, WalkingController(m, cfg=ControllerConfig(**ctl_kw)),
                         SimConfig(mode=a.mode, max_pushes=1))
    except ValueError as e:
        ap.error(str(e))
    ctl = sim.ctl
    v_ref = jnp.asarray([0.3, 0.0], jnp.float32)
    pushes = Pushes.make([tuple(a.push)], max_pushes=1)
    params = None
    if a.mode != "baseline":
        from kangaroo_mjx.controller import StepParams
        pc = ctl.planner_cfg
        params = StepParams(f_hz=jnp.float32(pc.f_nom_hz), r_ss=jnp.float32(pc.r_ss_nom),
                            theta_rad=jnp.float32(0.0))
    step = jax.jit(lambda s: sim.step(s, v_ref, pushes, params))

    def qp_of(s):  # the tick's QP, its solve and torques as in the tick, and a longer solve
        c, q, v = sim._controller_inputs(s)
        dyn, tgt = ctl.wbc_targets(c, q, v, v_ref, mode=a.mode, params=params)
        with jax.default_matmul_precision(ctl.wbc_cfg.qp_matmul_precision):
            qp = wbc_jax.build_wbc_qp(ctl.wbc_cfg, dyn, tgt, ctl.tau_max)
            res = wbc_jax.solve_wbc_qp(ctl.wbc_cfg, qp)
            tau = wbc_jax.joint_torques(dyn, qp.G, jnp.where(jnp.isfinite(res.x), res.x, 0.0),
                                        ctl.tau_max)
            long = wbc_jax.solve_wbc_qp(ctl.wbc_cfg.replace(qp_max_iter=200), qp)
        return dyn, qp, res, tau, long

    qp_of = jax.jit(qp_of)
    s = sim.reset()
    n_ticks = int(round((a.push[2] + a.seconds) / sim.dt_s))
    done, fails, saved = 0, 0, []
    print("t [s]  status iters  primal    dual      gap       | 200 iters: status | PIQP status"
          "          | max |tau - tau_PIQP| [Nm]")
    for _ in range(n_ticks):
        s_before = s
        s, lg = step(s)
        if bool(lg.wbc_ok) or bool(s.fell):
            if bool(s.fell):
                print(f"fell at {float(lg.t_s):.3f} s")
                break
            continue
        fails += 1
        if done >= a.max_ticks:
            continue
        dyn, qp, res, tau, long = qp_of(s_before)
        qp = jax.tree.map(np.asarray, qp)
        saved.append((float(lg.t_s), qp))
        st, x = piqp_status_and_x(qp)
        dtau = (float(np.abs(np.asarray(tau - wbc_jax.joint_torques(
            dyn, qp.G, jnp.asarray(x, tau.dtype), ctl.tau_max))).max())
                if x is not None else float("nan"))
        print(f"{float(lg.t_s):.3f}  {int(res.status)}      {int(res.iterations):3d}    "
              f"{float(res.primal_residual):.2e}  {float(res.dual_residual):.2e}  "
              f"{float(res.gap):.2e}  | {int(long.status)} ({int(long.iterations)})         "
              f"| {st:20s} | {dtau:.3g}", flush=True)
        done += 1
    print(f"{fails} ticks of {n_ticks} with the WBC QP not solved")
    if a.save and saved:
        names = [f.name for f in dataclasses.fields(wbc_jax.WBCQP)]
        np.savez(a.save, t_s=np.array([t for t, _ in saved]),
                 **{n: np.stack([np.asarray(getattr(q, n)) for _, q in saved]) for n in names})
        print(f"wrote {a.save}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
