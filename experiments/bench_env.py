"""Benchmark (``make bench``): the controlled environment step against the bare ``mjx.step``.

For each batch size B, in the same process on the same device:
  - **bare**: ``jit(vmap(scan(mjx.step)))`` of the Kangaroo model, zero torques;
  - **controlled**: ``jit(vmap(WalkingSim.rollout))``: contact flags, planner tick, DCM
    tracking, swing trajectory, WBC QP, push force and ``mjx.step``.
Both run ``--ticks`` 1 ms ticks per call from B copies of the stance keyframe (the controlled
robots walk at 0.3 m/s). The controlled step is timed once per combination of a ``--qp-loops``
entry (the planner's and the WBC's QP iteration loop, ``qp_jax.solve_qp``'s ``loop``:
``while``, the default, stops when every lane has converged, ``fixed`` always runs
``qp_max_iter`` iterations) and a ``--wbc-newton`` entry (the WBC QP's Newton solve:
``structured``, the default, ``structured_map`` or ``dense``; ``wbc_jax.WBCConfig.qp_newton``).
Reported: compile time (first call), the steady time per call (median of ``--repeats`` after
one warm-up), physics steps/s = B * ticks / time, and the ratio controlled / bare throughput
(the issue's goal: >= 0.5 on the GPU).
"""

from __future__ import annotations

import argparse
import datetime
import pathlib
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from bench import timeit  # experiments/bench.py (the script's folder is on sys.path)
from mujoco import mjx

from kangaroo_mjx.controller import WalkingController
from kangaroo_mjx.cpu_batch import cpu_batch_error
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model
from kangaroo_mjx.walking_env import Pushes, WalkingSim
from kangaroo_mjx.wbc_jax import NEWTON_MODES


def sim_with_qp(base: WalkingSim, loop: str, newton: str) -> WalkingSim:
    """A copy of ``base`` whose planner and WBC QPs use the iteration loop ``loop`` and whose
    WBC QP uses the Newton solve ``newton`` (``wbc_jax.NEWTON_MODES``)."""
    c = base.ctl
    ctl = WalkingController(base.m, planner_cfg=c.planner_cfg.replace(qp_loop=loop),
                            wbc_cfg=c.wbc_cfg.replace(qp_loop=loop, qp_newton=newton),
                            cfg=c.cfg)
    return WalkingSim(base.m, ctl, base.cfg)


def _time_calls(fn, args, repeats):
    """(first call incl. compile [s], steady median [s]) of fn(*args)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0, timeit(fn, *args, repeats=repeats)


def bench(sizes, ticks, repeats, loops, newtons=None):
    base = WalkingSim()
    newtons = newtons or [base.ctl.wbc_cfg.qp_newton]
    sims = {(lp, nt): sim_with_qp(base, lp, nt) for lp in loops for nt in newtons}
    mx = base.mx
    rows = []
    for B in sizes:
        s0 = base.reset(np.tile(base.keyframe_state()[0], (B, 1)), np.zeros((B, base.m.nv)))
        d0 = s0.data

        def bare(d):
            return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None, length=ticks)[0]

        bare_fn = jax.jit(jax.vmap(bare))
        pushes = jax.tree.map(lambda a, B=B: jnp.tile(a, (B, 1)), Pushes.make([]))
        v = jnp.tile(jnp.asarray([0.3, 0.0], jnp.float32), (B, 1))
        c_bare, t_bare = _time_calls(bare_fn, (d0,), repeats)
        for (lp, nt), sim in sims.items():

            def ctl(s, v, p, sim=sim):
                return sim.rollout(s, ticks, v, p)[0].data.qpos

            ctl_fn = jax.jit(jax.vmap(ctl))
            c_ctl, t_ctl = _time_calls(ctl_fn, (s0, v, pushes), repeats)
            row = dict(B=B, ticks=ticks, qp_loop=lp, wbc_newton=nt, bare_compile_s=c_bare,
                       bare_call_s=t_bare,
                       bare_steps_per_s=B * ticks / t_bare, ctl_compile_s=c_ctl,
                       ctl_call_s=t_ctl, ctl_steps_per_s=B * ticks / t_ctl,
                       ratio=t_bare / t_ctl)
            rows.append(row)
            print(f"B={B:5d}: bare {row['bare_steps_per_s']:10.0f} steps/s (compile "
                  f"{c_bare:5.1f} s) | controlled, QP loop {lp:5s}, WBC Newton {nt:10s} "
                  f"{row['ctl_steps_per_s']:10.0f} steps/s (compile {c_ctl:5.1f} s) | "
                  f"ratio {row['ratio']:.3f}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=None,
                    help="comma-separated batch sizes (default: 1,64 on CPU, "
                         "1024,4096,8192 on GPU)")
    ap.add_argument("--ticks", type=int, default=100, help="ticks per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--qp-loops", default=None,
                    help="comma-separated QP loops among while,fixed (default: while)")
    ap.add_argument("--wbc-newton", default="structured",
                    help="comma-separated WBC Newton solves among "
                         f"{','.join(NEWTON_MODES)}")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench_env.json"))
    a = ap.parse_args(argv)
    dev = jax.devices()[0]
    if a.sizes is None:
        sizes = [1, 64] if dev.platform == "cpu" else [1024, 4096, 8192]
    else:
        try:
            sizes = [int(x) for x in a.sizes.split(",")]
        except ValueError:
            ap.error(f"--sizes must be comma-separated integers, got {a.sizes!r}")
        if any(b < 1 for b in sizes):
            ap.error(f"--sizes must be >= 1, got {a.sizes!r}")
    msg = cpu_batch_error(sizes, load_model().nv, dev.platform)
    if msg:
        ap.error(msg)
    if a.ticks < 1 or a.repeats < 1:
        ap.error("--ticks and --repeats must be >= 1")
    if a.qp_loops is None:
        loops = ["while"]
    else:
        loops = a.qp_loops.split(",")
        if not loops or any(lp not in ("while", "fixed") for lp in loops):
            ap.error(f"--qp-loops must be a comma list of while, fixed; got {a.qp_loops!r}")
    newtons = a.wbc_newton.split(",")
    if not newtons or any(nt not in NEWTON_MODES for nt in newtons):
        ap.error(f"--wbc-newton must be a comma list of {', '.join(NEWTON_MODES)}; "
                 f"got {a.wbc_newton!r}")
    info = dict(date=datetime.date.today().isoformat(), device=str(dev.device_kind),
                platform=dev.platform, jax=jax.__version__, python=platform.python_version(),
                cpu_count=__import__("os").cpu_count())
    print(info, flush=True)
    rows = bench(sizes, a.ticks, a.repeats, loops, newtons)
    write_json_atomic(a.out, dict(info=info, rows=rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
