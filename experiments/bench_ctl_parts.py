"""Where the controlled step's time goes: each part of one controller tick, timed alone.

For each batch size B, on B walking-like states (the stance keyframe with the perturbations of
``experiments/robustness.py``, after ``--settle`` controlled ticks), each part is jitted and
vmapped on its own and timed as a single call (median of ``--repeats`` after a warm-up; a call's
dispatch is included, about 0.05-0.1 ms on a GPU):

  - ``mjx_step``: the bare physics step (the reference the controlled/bare ratio is taken against);
  - ``dynamics``: ``robot.DynamicsModel`` (kinematics, Jacobians and their Jdot qd by jvp, mass
    matrix, bias forces);
  - ``planner``: ``planner_jax.plan_tick`` (DCM recursion, box QP);
  - ``wbc_build``: ``wbc_jax.build_wbc_qp`` (tasks -> dense QP);
  - ``wbc_solve[variant]``: ``wbc_jax.solve_wbc`` for the variants named in ``--wbc-variants``
    (``VARIANTS``: the Newton solve ``structured`` or ``dense``, the QP loop ``while`` or
    ``fixed``, LAPACK / cuSOLVER or an unrolled Cholesky);
  - ``ctl_tick``: the whole controller tick (``WalkingController.step``);
  - ``chol_inv[cusolver_or_lapack]``, ``chol_inv[lapack_batched]``, ``chol_inv[unrolled]``,
    ``cholesky_only``, ``inv_lu``: the dense path's Newton-matrix factorisation alone
    (``qp_linalg.chol_inv`` as used, on the CPU in inline-sized chunks; with one batched LAPACK
    call; unrolled; the bare Cholesky; an LU inverse) on B random SPD matrices of the WBC's
    size.

The mean and largest WBC interior-point iterations over the B lanes are reported with each WBC
variant (a batched while loop runs as long as its slowest lane), and the largest torque
difference to the first variant's (``dtau_max_Nm``). Results go to ``--out``,
rewritten atomically after every row, so a run cut off by a time limit keeps what it measured.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from experiments.common import (
    choice_list,
    cpu_batch_error,
    first_call,
    int_list,
    run_info,
    tile,
    timeit,
)
from kangaroo_mjx import qp_linalg, wbc_jax
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import WalkingSim
from kangaroo_mjx.planner_jax import plan_tick
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model

# WBC solver variants: name -> WBCConfig overrides. The "_batched_lapack" variants keep one
# batched LAPACK call (qp_chunk_cpu_lapack off; below the batch size where jaxlib 0.10 splits a
# factorisation, see kangaroo_mjx/cpu_batch.py); the "_unrolled_chol" ones factorise unrolled
# up to the given size
VARIANTS = {
    # the WBC's defaults: qp_start="lsq", qp_refine="none"
    "structured": dict(qp_loop="while", qp_newton="structured"),
    "structured_map": dict(qp_loop="while", qp_newton="structured_map"),
    "structured_stacked": dict(qp_loop="while", qp_newton="structured_stacked"),
    "dense": dict(qp_loop="while", qp_newton="dense"),
    # an unsolved lane returns its last iterate (the default until WBCConfig.qp_keep_best) or
    # its best (qp_jax's keep_best, now the default)
    "structured_stacked_last": dict(qp_loop="while", qp_newton="structured_stacked",
                                    qp_keep_best=False),
    "structured_stacked_keep_best": dict(qp_loop="while", qp_newton="structured_stacked",
                                         qp_keep_best=True),
    # one step of iterative refinement after both Newton solves of an iteration, or after the
    # corrector's only
    "structured_refined": dict(qp_loop="while", qp_newton="structured", qp_refine="both"),
    "structured_refine_corrector": dict(qp_loop="while", qp_newton="structured",
                                        qp_refine="corrector"),
    "structured_stacked_refined": dict(qp_loop="while", qp_newton="structured_stacked",
                                       qp_refine="both"),
    # the WBC solve before the lsq start (commit 193d803): started inside the bounds, refined
    "structured_bounds_refined": dict(qp_loop="while", qp_newton="structured", qp_start="bounds",
                                      qp_refine="both"),
    "structured_fixed": dict(qp_loop="fixed", qp_newton="structured"),
    "dense_fixed": dict(qp_loop="fixed", qp_newton="dense"),
    "dense_unrolled_chol": dict(qp_loop="while", qp_newton="dense", qp_unroll_max_n=64),
    # the structured solves' 12 x 12 Schur complement (and 6 x 6 head) factorised unrolled
    "structured_unrolled_chol": dict(qp_loop="while", qp_newton="structured",
                                     qp_unroll_max_n=16),
    "structured_map_unrolled_chol": dict(qp_loop="while", qp_newton="structured_map",
                                         qp_unroll_max_n=16),
    # a fixed trip count near the largest while-loop count seen (lanes not converged by then
    # count as unsolved in ``solved``)
    "structured_fixed24": dict(qp_loop="fixed", qp_newton="structured", qp_max_iter=24),
    "structured_batched_lapack": dict(qp_loop="while", qp_newton="structured",
                                      qp_chunk_cpu_lapack=False),
    "dense_batched_lapack": dict(qp_loop="while", qp_newton="dense", qp_chunk_cpu_lapack=False),
    "structured_eps1e-5": dict(qp_loop="while", qp_newton="structured", qp_eps_abs=1e-5,
                               qp_eps_rel=1e-5),
    "structured_eps1e-4": dict(qp_loop="while", qp_newton="structured", qp_eps_abs=1e-4,
                               qp_eps_rel=1e-4),
}


def bench(sizes, repeats, settle, variants, out_path, info):
    sim = WalkingSim()
    ctl, mx = sim.ctl, sim.mx
    rows = []

    def record(B, part, compile_s, call_s, **extra):
        row = dict(B=B, part=part, compile_s=compile_s, call_ms=1e3 * call_s, **extra)
        rows.append(row)
        ex = " ".join(f"{k}={v}" for k, v in extra.items())
        print(f"B={B:5d} {part:24s} {1e3 * call_s:9.3f} ms/call (compile {compile_s:5.1f} s) "
              f"{ex}", flush=True)
        write_json_atomic(out_path, dict(info=info, rows=rows))

    for B in sizes:
        rng = np.random.default_rng(0)
        qpos, qvel = sim.perturbed_states(B, rng, 0.02, 0.05, 0.05)
        s = sim.reset(qpos, qvel)
        pushes = tile(Pushes.make([]), B)
        v = tile(jnp.asarray([0.3, 0.0], jnp.float32), B)
        if settle:
            roll = jax.jit(jax.vmap(lambda s_, v_, p_: sim.rollout(s_, settle, v_, p_)[0]))
            c, s = first_call(roll, s, v, pushes)
            print(f"B={B:5d} settled {settle} ticks (compile+run {c:.1f} s), "
                  f"fallen {int(np.asarray(s.fell).sum())}", flush=True)
        d = s.data
        q, qd, fc = d.qpos, d.qvel, s.flags.foot

        f = jax.jit(jax.vmap(lambda x: mjx.step(mx, x)))
        c, _ = first_call(f, d)
        record(B, "mjx_step", c, timeit(f, d, repeats=repeats))

        f = jax.jit(jax.vmap(ctl.dyn_model))
        c, dyn = first_call(f, q, qd)
        record(B, "dynamics", c, timeit(f, q, qd, repeats=repeats))

        xi = dyn.com_W[:, :2] + ctl.planner_cfg.b_s * dyn.com_vel_W[:, :2]

        def plan(ps, xi_, v_, pc=ctl.planner_cfg):
            return plan_tick(pc, ps, xi_, v_, f_hz=pc.f_nom_hz, r_ss=pc.r_ss_nom, theta_rad=0.0,
                             adapt_timing=True, advance=False)
        f = jax.jit(jax.vmap(plan))
        c, _ = first_call(f, s.ctl.planner, xi, v)
        record(B, "planner", c, timeit(f, s.ctl.planner, xi, v, repeats=repeats))

        f = jax.jit(jax.vmap(ctl.wbc_targets))
        _, (dyn, tgt) = first_call(f, s.ctl, q, qd, v)
        f = jax.jit(jax.vmap(lambda dy, tg: wbc_jax.build_wbc_qp(ctl.wbc_cfg, dy, tg,
                                                                 ctl.tau_max)))
        c, qp = first_call(f, dyn, tgt)
        record(B, "wbc_build", c, timeit(f, dyn, tgt, repeats=repeats))

        tau_ref = None
        for name in variants:
            wcfg = ctl.wbc_cfg.replace(**VARIANTS[name])
            f = jax.jit(jax.vmap(lambda dy, tg, wcfg=wcfg: wbc_jax.solve_wbc(wcfg, dy, tg,
                                                                             ctl.tau_max)))
            c, o = first_call(f, dyn, tgt)
            it = np.asarray(o.iterations)
            tau = np.asarray(o.tau)
            tau_ref = tau if tau_ref is None else tau_ref
            record(B, f"wbc_solve[{name}]", c, timeit(f, dyn, tgt, repeats=repeats),
                   iters_mean=round(float(it.mean()), 2), iters_max=int(it.max()),
                   solved=int((np.asarray(o.status) == 0).sum()),
                   dtau_max_Nm=float(np.max(np.abs(tau - tau_ref))))

        f = jax.jit(jax.vmap(lambda st, a, b, c_, e: ctl.step(st, a, b, c_, e)[1]))
        c, _ = first_call(f, s.ctl, q, qd, v, fc)
        record(B, "ctl_tick", c, timeit(f, s.ctl, q, qd, v, fc, repeats=repeats))

        # the Newton matrix's factorisation alone, at the WBC's size
        n = qp.H.shape[-1]
        X = jax.random.normal(jax.random.PRNGKey(0), (B, n, n), jnp.float32)
        K = X @ jnp.swapaxes(X, 1, 2) / n + jnp.eye(n, dtype=jnp.float32)
        for name, unroll, seq in (("cusolver_or_lapack", qp_linalg.UNROLL_MAX_N, True),
                                  ("lapack_batched", qp_linalg.UNROLL_MAX_N, False),
                                  ("unrolled", 64, True)):
            f = jax.jit(jax.vmap(lambda k, u=unroll, c=seq: qp_linalg.chol_inv(
                k, 1e-19, unroll_max_n=u, chunk_cpu_lapack=c)[0]))
            c, _ = first_call(f, K)
            record(B, f"chol_inv[{name}]", c, timeit(f, K, repeats=repeats), n=n)
        f = jax.jit(jnp.linalg.cholesky)
        c, _ = first_call(f, K)
        record(B, "cholesky_only", c, timeit(f, K, repeats=repeats), n=n)
        f = jax.jit(jnp.linalg.inv)
        c, _ = first_call(f, K)
        record(B, "inv_lu", c, timeit(f, K, repeats=repeats), n=n)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int_list("--sizes", lo=1), default=None,
                    help="comma-separated batch sizes (default: 64 on CPU, 1024 on GPU)")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--settle", type=int, default=200,
                    help="controlled ticks before timing (walking states), multiple of 10")
    ap.add_argument("--wbc-variants", type=choice_list("--wbc-variants", VARIANTS),
                    default=["structured", "structured_map", "dense"],
                    help=f"comma list among {','.join(VARIANTS)}")
    ap.add_argument("--out", type=pathlib.Path,
                    default=pathlib.Path("results/bench_ctl_parts.json"))
    a = ap.parse_args(argv)
    dev = jax.devices()[0]
    sizes = a.sizes or ([64] if dev.platform == "cpu" else [1024])
    msg = cpu_batch_error(sizes, load_model().nv, dev.platform)
    if msg:
        ap.error(msg)
    if a.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {a.repeats}")
    if a.settle < 0 or a.settle % 10:
        ap.error(f"--settle must be a non-negative multiple of 10, got {a.settle}")
    info = run_info()
    print(info, flush=True)
    bench(sizes, a.repeats, a.settle, a.wbc_variants, a.out, info)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
