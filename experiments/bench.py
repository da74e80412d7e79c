"""Benchmarks (``make bench``): batched QP solves and planner ticks, CPU or GPU.

1. ``qp_jax.solve_box_qp`` under ``jit(vmap)`` at B = 1, 1024, 8192 on the default JAX device,
   on the step-and-timing QPs the planner builds (n = 7, from random DCM errors on walking
   states) and on random QPs of n = 24 (cond 1e2, a whole-body-controller size), against the
   same problems solved by PIQP in a Python loop on the CPU *in the same process*: the ratio is
   PIQP time / batched time for the whole batch.
2. One planner tick per env (``plan_tick``, baseline mode) at B = 1, 1024, 8192, with the
   per-env cost relative to B = 1 in the same process.

Every timing blocks on its outputs, warms up twice and reports the median of ``--repeats``.
Results are printed and written as JSON (``--out``), with the device name and date.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import choice_list, int_list, run_info, timeit
from kangaroo_mjx import planner_jax as P
from kangaroo_mjx import qp_jax
from kangaroo_mjx.qp_reference import piqp_solve, random_qp
from kangaroo_mjx.results_io import write_json_atomic


def walking_states(cfg, n_states, dtype):
    """Planner states sampled along ideal walking, and their DCMs (float64 numpy)."""
    tick = jax.jit(lambda s, xi: P.plan_tick(cfg, s, xi, jnp.array([0.3, 0.0], s.v1_W.dtype)))
    s = P.init_state(cfg, [0.02, 0.1469], [0.02, -0.1469], dtype=dtype)
    _, r = tick(s, jnp.zeros(2, dtype))
    xi = r.xi1_des_W
    out, xis = [], []
    for k in range(1250):
        if k % (1250 // n_states) == 0:
            out.append(s)
            xis.append(xi)
        s, r = tick(s, xi)
        xi = r.xi_ref_W[:2]
    return out[:n_states], xis[:n_states]


def batch_of(states, xis, B, rng, dtype):
    idx = rng.integers(0, len(states), B)
    st = jax.tree.map(lambda *a: jnp.stack(a), *[states[i] for i in idx])
    xi = jnp.stack([xis[i] for i in idx]) + jnp.asarray(rng.normal(0, 0.08, (B, 2)), dtype)
    theta = jnp.asarray(rng.uniform(-1.2, 1.2, B) * (rng.random(B) < 0.5), dtype)
    return st, xi, theta


def bench_qp(sizes, dtype, repeats, rng, cfg, states, xis):
    rows = []
    prob = jax.jit(jax.vmap(lambda s, x, th: P.step_problem(
        cfg, s, x, jnp.array([0.3, 0.0], x.dtype), theta_rad=th).qp))
    solve = jax.jit(jax.vmap(functools.partial(qp_jax.solve_box_qp,
                                               **dataclasses.asdict(cfg.solver))))
    for family in ("planner n=7", "random n=24"):
        for B in sizes:
            if family.startswith("planner"):
                st, xi, th = batch_of(states, xis, B, rng, dtype)
                q = prob(st, xi, th)
                H, g, lb, ub = (np.asarray(a, np.float64) for a in (q.H, q.g, q.lb, q.ub))
            else:
                ps = [random_qp(rng, 24, 1e2)[:4] for _ in range(B)]
                H, g, lb, ub = (np.stack(a) for a in zip(*ps, strict=True))
            args = [jax.device_put(jnp.asarray(a, dtype)) for a in (H, g, lb, ub)]
            t_jax = timeit(solve, *args, repeats=repeats)
            res = solve(*args)
            n_ok = int(np.sum(np.asarray(res.status) == qp_jax.SOLVED))
            t0 = time.perf_counter()
            for i in range(B):
                piqp_solve(H[i], g[i], lb[i], ub[i])
            t_piqp = time.perf_counter() - t0
            rows.append(dict(bench="qp", family=family, dtype=str(jnp.dtype(dtype)), B=B,
                             batched_s=t_jax, per_problem_us=1e6 * t_jax / B,
                             piqp_loop_cpu_s=t_piqp, ratio_piqp_over_batched=t_piqp / t_jax,
                             solved=n_ok))
            print(f"[bench] qp {family:12s} {rows[-1]['dtype']:8s} B={B:5d}: "
                  f"{t_jax * 1e3:9.3f} ms batched ({1e6 * t_jax / B:8.2f} us/problem), "
                  f"PIQP loop {t_piqp * 1e3:9.2f} ms, ratio {t_piqp / t_jax:7.1f}x, "
                  f"solved {n_ok}/{B}", flush=True)
    return rows


def bench_planner(sizes, dtype, repeats, rng, cfg, states, xis):
    rows = []
    vtick = jax.jit(jax.vmap(lambda s, x, th: P.plan_tick(
        cfg, s, x, jnp.array([0.3, 0.0], x.dtype), theta_rad=th)))
    base = None
    for B in sizes:
        st, xi, th = batch_of(states, xis, B, rng, dtype)
        t0 = time.perf_counter()
        jax.block_until_ready(vtick(st, xi, th))
        t_compile = time.perf_counter() - t0
        t = timeit(vtick, st, xi, th, repeats=repeats)
        per_env = t / B
        base = per_env if base is None else base
        rows.append(dict(bench="planner_tick", dtype=str(jnp.dtype(dtype)), B=B, tick_s=t,
                         per_env_us=1e6 * per_env, env_ticks_per_s=B / t,
                         speedup_per_env_vs_B1=base / per_env, first_call_s=t_compile))
        print(f"[bench] planner tick {rows[-1]['dtype']:8s} B={B:5d}: {t * 1e3:9.3f} ms "
              f"({1e6 * per_env:8.2f} us/env, {B / t:12.0f} env-ticks/s, "
              f"{base / per_env:7.1f}x per-env vs B=1; first call {t_compile:.1f} s)",
              flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int_list("--sizes", lo=1), default=[1, 1024, 8192],
                    help="comma-separated batch sizes")
    ap.add_argument("--dtypes", type=choice_list("--dtypes", ("float32", "float64")),
                    default=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench.json"))
    a = ap.parse_args(argv)
    sizes, dtypes = a.sizes, a.dtypes
    if "float64" in dtypes:
        jax.config.update("jax_enable_x64", True)
    info = run_info()
    print(f"[bench] {info}", flush=True)
    cfg = P.PlannerConfig()
    rng = np.random.default_rng(a.seed)
    rows = []
    for d in dtypes:
        dtype = jnp.dtype(d)
        states, xis = walking_states(cfg, 25, dtype)
        rows += bench_qp(sizes, dtype, a.repeats, rng, cfg, states, xis)
        rows += bench_planner(sizes, dtype, a.repeats, rng, cfg, states, xis)
    write_json_atomic(a.out, dict(info=info, rows=rows), indent=2)
    print(f"[bench] wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
