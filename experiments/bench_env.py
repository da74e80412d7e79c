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
``structured_stacked``, the default, ``structured``, ``structured_map`` or ``dense``;
``wbc_jax.WBCConfig.qp_newton``) and a ``--wbc-start`` entry (the WBC interior point's
starting point, ``lsq``, the default, or ``bounds``; ``wbc_jax.WBCConfig.qp_start``) and a
``--leg-clearance`` entry (``off``, the default, or the clearance [m] of the WBC's
leg-clearance rows, ``wbc_jax.WBCConfig.leg_clear_m``: its cost with the rows in the QP; the
robots walk unpushed, so the rows stay off and the extra iterations of an active row are not
in it).
Reported: compile time (first call), the steady time per call (median of ``--repeats`` after
one warm-up), physics steps/s = B * ticks / time, and the ratio controlled / bare throughput
(the goal in docs/benchmarks.md: >= 0.5).

Where JAX sees several devices (several GPUs; on the CPU, host devices forced with
``XLA_FLAGS=--xla_force_host_platform_device_count=N``), both batches are sharded over all of
them along the robot axis, as the trainer and the evaluator shard theirs; B must then be a
multiple of the device count.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from mujoco import mjx

from experiments.common import (
    choice_list,
    cpu_batch_error,
    first_call,
    float_list,
    int_list,
    run_info,
    tile,
    timeit,
)
from kangaroo_mjx.controller import WalkingController
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import WalkingSim
from kangaroo_mjx.qp_jax import LOOPS, STARTS
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model
from kangaroo_mjx.wbc_jax import DEFAULT_NEWTON, NEWTON_MODES


def sim_with_qp(base: WalkingSim, loop: str, newton: str, start: str | None = None,
                leg_clear_m: float | None = None) -> WalkingSim:
    """A copy of ``base`` whose planner and WBC QPs use the iteration loop ``loop`` and whose
    WBC QP uses the Newton solve ``newton`` (``wbc_jax.NEWTON_MODES``), the starting point
    ``start`` (``qp_jax.STARTS``; None keeps the config's) and the leg-clearance rows of
    ``leg_clear_m`` [m] (None: none)."""
    c = base.ctl
    wbc_cfg = c.wbc_cfg.replace(qp_loop=loop, qp_newton=newton,
                                qp_start=start or c.wbc_cfg.qp_start, leg_clear_m=leg_clear_m)
    ctl = WalkingController(base.m, planner_cfg=c.planner_cfg.replace(qp_loop=loop),
                            wbc_cfg=wbc_cfg, cfg=c.cfg)
    return WalkingSim(base.m, ctl, base.cfg)


def _time_calls(fn, args, repeats):
    """(first call incl. compile [s], steady median [s]) of fn(*args)."""
    return first_call(fn, *args)[0], timeit(fn, *args, repeats=repeats)


def shard_robots(tree, devices):
    """``tree``'s leaves placed on ``devices``, split along their leading (robot) axis."""
    lanes = NamedSharding(Mesh(np.asarray(devices), ("robots",)), PartitionSpec("robots"))
    return jax.device_put(tree, lanes)


def bench(sizes, ticks, repeats, loops, newtons=None, starts=None, clearances=(None,)):
    base = WalkingSim()
    newtons = newtons or [base.ctl.wbc_cfg.qp_newton]
    starts = starts or [base.ctl.wbc_cfg.qp_start]
    sims = {(lp, nt, st, cl): sim_with_qp(base, lp, nt, st, cl) for lp in loops
            for nt in newtons for st in starts for cl in clearances}
    mx = base.mx
    devices = jax.devices()
    rows = []
    for B in sizes:
        s0 = base.reset(np.asarray(tile(base.keyframe_state()[0], B)), np.zeros((B, base.m.nv)))
        s0 = shard_robots(s0, devices)
        d0 = s0.data

        def bare(d):
            return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None, length=ticks)[0]

        bare_fn = jax.jit(jax.vmap(bare))
        pushes = shard_robots(tile(Pushes.make([]), B), devices)
        v = shard_robots(tile(jnp.asarray([0.3, 0.0], jnp.float32), B), devices)
        c_bare, t_bare = _time_calls(bare_fn, (d0,), repeats)
        for (lp, nt, st, cl), sim in sims.items():

            def ctl(s, v, p, sim=sim):
                return sim.rollout(s, ticks, v, p)[0].data.qpos

            ctl_fn = jax.jit(jax.vmap(ctl))
            c_ctl, t_ctl = _time_calls(ctl_fn, (s0, v, pushes), repeats)
            row = dict(B=B, devices=len(devices), ticks=ticks, qp_loop=lp, wbc_newton=nt,
                       wbc_start=st, leg_clear_m=cl,
                       bare_compile_s=c_bare,
                       bare_call_s=t_bare,
                       bare_steps_per_s=B * ticks / t_bare, ctl_compile_s=c_ctl,
                       ctl_call_s=t_ctl, ctl_steps_per_s=B * ticks / t_ctl,
                       ratio=t_bare / t_ctl)
            rows.append(row)
            print(f"B={B:5d}: bare {row['bare_steps_per_s']:10.0f} steps/s (compile "
                  f"{c_bare:5.1f} s) | controlled, QP loop {lp:5s}, WBC Newton {nt:10s} "
                  f"start {st:6s} leg clearance {'off' if cl is None else f'{cl} m'} "
                  f"{row['ctl_steps_per_s']:10.0f} steps/s (compile {c_ctl:5.1f} s) | "
                  f"ratio {row['ratio']:.3f}", flush=True)
    return rows


def _clearance_list(text: str) -> list:
    """``--leg-clearance``: comma-separated ``off`` (None) or clearances in [0, 0.2] m."""
    one = float_list("--leg-clearance", 0.0, 0.2)
    return [None if x.strip() == "off" else one(x)[0] for x in text.split(",")]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int_list("--sizes", lo=1), default=None,
                    help="comma-separated batch sizes (default: 1,64 on CPU, "
                         "1024,4096,8192 on GPU)")
    ap.add_argument("--ticks", type=int, default=100, help="ticks per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--qp-loops", type=choice_list("--qp-loops", LOOPS), default=["while"],
                    help="comma-separated QP loops among while,fixed (default: while)")
    ap.add_argument("--wbc-newton", type=choice_list("--wbc-newton", NEWTON_MODES),
                    default=[DEFAULT_NEWTON],
                    help=f"comma-separated WBC Newton solves among {','.join(NEWTON_MODES)}")
    ap.add_argument("--wbc-start", type=choice_list("--wbc-start", STARTS), default=None,
                    help=f"comma-separated WBC starting points among {','.join(STARTS)} "
                         "(default: the WBC config's)")
    ap.add_argument("--leg-clearance", type=_clearance_list, default=[None],
                    help="comma-separated WBC leg clearances [m] in [0, 0.2], or off "
                         "(default: off)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench_env.json"))
    a = ap.parse_args(argv)
    dev = jax.devices()[0]
    sizes = a.sizes or ([1, 64] if dev.platform == "cpu" else [1024, 4096, 8192])
    msg = cpu_batch_error(sizes, load_model().nv, dev.platform)
    if msg:
        ap.error(msg)
    n_dev = len(jax.devices())
    if any(B % n_dev for B in sizes):
        ap.error(f"--sizes must be multiples of the {n_dev} devices the batch is sharded over, "
                 f"got {','.join(map(str, sizes))}")
    if a.ticks < 1 or a.repeats < 1:
        ap.error("--ticks and --repeats must be >= 1")
    info = run_info(cpu_count=os.cpu_count(), devices=n_dev)
    print(info, flush=True)
    rows = bench(sizes, a.ticks, a.repeats, a.qp_loops, a.wbc_newton, a.wbc_start,
                 a.leg_clearance)
    write_json_atomic(a.out, dict(info=info, rows=rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
