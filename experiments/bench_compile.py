"""Benchmark: what each part of the controlled step adds to its compile time.

Usage::

    python -m experiments.bench_compile [--batch 64] [--ticks 10] [--setup PRESET]
        [--set SECTION.KEY=VALUE ...] [--repeats N] [--out results/bench_compile.json]

In one process, with the persistent compilation cache off, each part is jitted under ``vmap``
over ``--batch`` robots of the stance keyframe (float32) and lowered, then compiled, each timed
on its own:

- ``bare``: ``--ticks`` bare ``mjx.step`` calls in a ``scan`` (zero torques), as
  ``bench_env``'s reference;
- ``dynamics``: the controller's dynamics quantities (``robot.DynamicsModel``: kinematics,
  mass matrix, bias forces, Jacobians, and the leg capsules where the WBC has its clearance
  rows);
- ``targets``: ``WalkingController.wbc_targets``: the dynamics, the step parameters, the
  planner tick (nominal plan, ankle/step split, step-and-timing QP), the DCM tracking law and
  the swing reference;
- ``wbc_build``: ``wbc_jax.build_wbc_qp`` from those targets;
- ``wbc_solve``: ``wbc_jax.solve_wbc_qp`` of that QP (the interior point and its polishing);
- ``controller``: one ``WalkingController.step`` (all of the above and the phase machine);
- ``controlled``: ``--ticks`` ticks of ``WalkingSim.rollout`` (controller, push, ``mjx.step``,
  contact flags, events, log), the program ``bench_env`` times.

Reported per part: the time to trace and lower (``jit(...).lower``) and to compile
(``.compile()``), the size of the lowered program (StableHLO text, characters), and the compile
time as a multiple of ``bare``'s. With ``--repeats N`` (N >= 1) each compiled part is also run:
``run_ms``, the median of N calls after two warm-ups (blocking on the output), and
``tick_ms``, the time of one 1 ms tick's worth of the part (``run_ms`` over ``--ticks`` for
``bare`` and ``controlled``, which scan that many ticks; ``run_ms`` for the others, one tick
each), with ``tick_over_bare`` its multiple of the bare step's tick. These are the unpushed
walk's costs (every lane's WBC QP converges in about 10 iterations; ``bench_env --start
pushed`` times the controlled step where lanes take the solver's full iterations). The parts
overlap (``targets`` holds ``dynamics``, ``controller`` holds all but ``bare``); the compile
time of a part is not additive, but it tells which part's program is large. Writes ``--out``
(JSON, with ``experiments.common.run_info``).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from experiments.common import cpu_batch_error, run_info, tile, timeit
from kangaroo_mjx import config as config_lib
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import SimConfig
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model

PARTS = ("bare", "dynamics", "targets", "wbc_build", "wbc_solve", "controller", "controlled")


def lower_and_compile(fn, args) -> tuple[dict, object]:
    """({lower_s, compile_s, hlo_chars}, the compiled function) of ``jax.jit(fn)`` at
    ``args``."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    return dict(lower_s=t1 - t0, compile_s=t2 - t1, hlo_chars=len(lowered.as_text())), compiled


def keyframe_batch(sim, batch: int):
    """(state, v_ref_W [batch, 2], dyn, tgt, qp) of ``batch`` robots of the stance keyframe
    walking at 0.3 m/s in baseline mode: the simulation state, and the WBC's inputs (dynamics,
    targets) and QP of their first tick, computed by the controller's own functions (float32)."""
    ctl = sim.ctl
    s0 = sim.reset(np.asarray(tile(sim.keyframe_state()[0], batch)),
                   np.zeros((batch, sim.m.nv)))
    v = tile(jnp.asarray([0.3, 0.0], jnp.float32), batch)
    dyn, tgt = jax.jit(jax.vmap(lambda c, q, qd, v: ctl.wbc_targets(
        c, q, qd, v, mode="baseline")))(s0.ctl, s0.data.qpos, s0.data.qvel, v)
    qp = jax.jit(jax.vmap(lambda d, t: wbc_jax.build_wbc_qp(ctl.wbc_cfg, d, t,
                                                             ctl.tau_max)))(dyn, tgt)
    return s0, v, dyn, tgt, qp


def bench(batch: int, ticks: int, setup, repeats: int = 0) -> list[dict]:
    """The rows of the benchmark (module docstring), in ``PARTS`` order; ``repeats`` > 0 also
    times each compiled part's calls."""
    m = load_model()
    sim = setup.sim(mode="baseline", m=m)
    ctl = sim.ctl
    s0, v, dyn, tgt, qp = keyframe_batch(sim, batch)  # the WBC parts' inputs (not timed)
    pushes = tile(Pushes.make([]), batch)
    q, qd = s0.data.qpos, s0.data.qvel
    mx = sim.mx

    def bare(d):
        return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None, length=ticks)[0]

    def targets(c, q, qd, v):
        return ctl.wbc_targets(c, q, qd, v, mode="baseline")

    def build(dyn, tgt):
        return wbc_jax.build_wbc_qp(ctl.wbc_cfg, dyn, tgt, ctl.tau_max)

    def solve(qp):
        return wbc_jax.solve_wbc_qp(ctl.wbc_cfg, qp)

    def step(c, q, qd, v, foot):
        return ctl.step(c, q, qd, v, foot, mode="baseline")

    def controlled(s, v, p):
        return sim.rollout(s, ticks, v, p)[0]

    cases = dict(bare=(bare, (s0.data,)), dynamics=(ctl.dyn_model, (q, qd)),
                 targets=(targets, (s0.ctl, q, qd, v)), wbc_build=(build, (dyn, tgt)),
                 wbc_solve=(solve, (qp,)), controller=(step, (s0.ctl, q, qd, v, s0.flags.foot)),
                 controlled=(controlled, (s0, v, pushes)))
    rows = []
    for part in PARTS:
        fn, args = cases[part]
        times, compiled = lower_and_compile(jax.vmap(fn), args)
        row = dict(part=part, batch=batch, **times)
        row["compile_over_bare"] = row["compile_s"] / rows[0]["compile_s"] if rows else 1.0
        run = ""
        if repeats > 0:
            row["run_ms"] = 1e3 * timeit(compiled, *args, repeats=repeats)
            row["tick_ms"] = row["run_ms"] / (ticks if part in ("bare", "controlled") else 1)
            row["tick_over_bare"] = row["tick_ms"] / rows[0]["tick_ms"] if rows else 1.0
            run = f"  tick {row['tick_ms']:7.2f} ms ({row['tick_over_bare']:4.2f} x bare)"
        rows.append(row)
        print(f"{part:11s} lower {row['lower_s']:6.1f} s  compile {row['compile_s']:6.1f} s "
              f"({row['compile_over_bare']:4.2f} x bare)  HLO {row['hlo_chars'] / 1e6:5.2f} M "
              f"characters{run}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=64, help="robots per vmap (default 64)")
    ap.add_argument("--ticks", type=int, default=10,
                    help="ticks per call of the bare and the controlled scans (default 10)")
    ap.add_argument("--setup", default="default", choices=tuple(config_lib.PRESETS))
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--repeats", type=int, default=0,
                    help="also time each compiled part: median of N calls (default 0: no)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench_compile.json"))
    a = ap.parse_args(argv)
    if not 0 <= a.repeats <= 1000:
        ap.error(f"--repeats must be in [0, 1000], got {a.repeats}")
    if not 1 <= a.batch <= 65536:
        ap.error(f"--batch must be in [1, 65536], got {a.batch}")
    if not 1 <= a.ticks <= 10000:
        ap.error(f"--ticks must be in [1, 10000], got {a.ticks}")
    if a.ticks % SimConfig.log_every:  # the controlled scan logs every log_every ticks
        ap.error(f"--ticks must be a multiple of {SimConfig.log_every} (the simulation's "
                 f"log_every), got {a.ticks}")
    err = cpu_batch_error([a.batch], load_model().nv, jax.devices()[0].platform, "--batch")
    if err:
        ap.error(err)
    try:
        setup = config_lib.resolve(a.setup, a.set)
    except ValueError as e:
        ap.error(str(e))
    # every compile is timed as a newcomer meets it: nothing read back from an earlier run
    jax.config.update("jax_enable_compilation_cache", False)
    rows = bench(a.batch, a.ticks, setup, a.repeats)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out, dict(run_info(command="python -m experiments.bench_compile "
                                           + " ".join(sys.argv[1:] if argv is None else argv),
                                           setup=a.setup, overrides=a.set, ticks=a.ticks),
                                  rows=rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
