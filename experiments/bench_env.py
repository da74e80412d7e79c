"""Benchmark (``make bench``): the controlled environment step against the bare ``mjx.step``.

For each batch size B, in the same process on the same device:
  - **bare**: ``jit(vmap(scan(mjx.step)))`` of the Kangaroo model, zero torques;
  - **controlled**: ``jit(vmap(WalkingSim.rollout))`` of the baseline controller: contact
    flags, planner tick, DCM tracking, swing trajectory, WBC QP, push force and ``mjx.step``.
Both run ``--ticks`` 1 ms ticks per call from B copies of the stance keyframe (the controlled
robots walk at 0.3 m/s, unpushed). ``--start pushed`` times the controlled step where training
spends it instead: each variant's B robots first walk ``PUSH_WALK_S`` (2 s) from the keyframe,
then each gets one push of U(200, 400) N (the paper's training range) for 0.1 s in a uniformly
random direction (``--seed``), 20 ms later, and the calls are timed from the state
``PUSH_AFTER_S`` (0.2 s) after that onset: robots stepping to recover or falling, whose WBC QPs
take the interior point's full ``max_iter`` on some lanes (under ``vmap`` its while loop runs as
long as the slowest lane), where an unpushed walk takes about 10 iterations. The untimed
walk-up runs the timed function itself (no second compile).

The controlled step is timed once per ``--variant NAME:SECTION.KEY=VALUE,...`` (the code's
defaults with those overrides, ``config``'s syntax; default: one variant ``default`` with
none), e.g. ``--variant "fixed:wbc.solver.loop=fixed"``; ``sim.KEY=VALUE`` sets a field of
``SimConfig`` instead (``--variant "unshared:sim.shared_forward=false"``: the controller
computes its own dynamics before ``mjx.step``).
Reported: compile time (first call), the steady time per call (median of ``--repeats`` after
two warm-ups), physics steps/s = B * ticks / time, and the ratio controlled / bare throughput.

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
    checked_variants,
    cpu_batch_error,
    first_call,
    int_list,
    parse_variant,
    run_info,
    split_sim_overrides,
    tile,
    timeit,
)
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import SimConfig
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model


def _time_calls(fn, args, repeats):
    """(first call incl. compile [s], steady median [s]) of fn(*args)."""
    return first_call(fn, *args)[0], timeit(fn, *args, repeats=repeats)


def shard_robots(tree, devices):
    """``tree``'s leaves placed on ``devices``, split along their leading (robot) axis."""
    lanes = NamedSharding(Mesh(np.asarray(devices), ("robots",)), PartitionSpec("robots"))
    return jax.device_put(tree, lanes)


PUSH_WALK_S = 2.0  # --start pushed: the walk before the pushes [s]
PUSH_AFTER_S = 0.2  # --start pushed: the timed calls start this long after the onsets [s]
PUSH_RANGE_N = (200.0, 400.0)


def pushed_start(ctl, s0, v, B: int, ticks: int, dt_s: float, seed: int, devices):
    """(state, pushes) of ``--start pushed`` (module docstring): ``ctl(s, v, pushes)`` run
    from ``s0`` unpushed for ``PUSH_WALK_S``, then with the pushes until ``PUSH_AFTER_S``
    after their onset."""
    calls_walk = int(round(PUSH_WALK_S / (ticks * dt_s)))
    calls_after = max(1, int(round(PUSH_AFTER_S / (ticks * dt_s))))
    none = shard_robots(tile(Pushes.make([]), B), devices)
    s = s0
    for _ in range(calls_walk):
        s = ctl(s, v, none)
    t_on = float(np.asarray(s.data.time).ravel()[0]) + 0.02
    rng = np.random.default_rng(seed)
    f = rng.uniform(*PUSH_RANGE_N, B)
    d = rng.uniform(0.0, 360.0, B)
    one = Pushes.make([(0.0, 0.0, 0.0)])
    pushes = Pushes(force_N=jnp.asarray(f[:, None], one.force_N.dtype),
                    dir_deg=jnp.asarray(d[:, None], one.dir_deg.dtype),
                    t_onset_s=jnp.full((B, 1), t_on, one.t_onset_s.dtype))
    pushes = shard_robots(pushes, devices)
    for _ in range(calls_after):
        s = ctl(s, v, pushes)
    return jax.block_until_ready(s), pushes


def bench(sizes, ticks, repeats, variants, start: str = "keyframe", seed: int = 0):
    """The rows of the benchmark (module docstring); ``variants`` [(name, overrides)]."""
    m = load_model()
    sims = {}
    for name, over in variants:
        over, sim_kw = split_sim_overrides(over)
        sims[name] = config_lib.resolve("default", over).sim(mode="baseline", m=m, **sim_kw)
    base = next(iter(sims.values()))
    mx = base.mx
    devices = jax.devices()
    rows = []
    for B in sizes:
        pushes = shard_robots(tile(Pushes.make([]), B), devices)
        v = shard_robots(tile(jnp.asarray([0.3, 0.0], jnp.float32), B), devices)
        d0 = None
        for (name, over), sim in zip(variants, sims.values(), strict=True):
            s0 = sim.reset(np.asarray(tile(sim.keyframe_state()[0], B)),
                           np.zeros((B, sim.m.nv)))
            s0 = shard_robots(s0, devices)
            if d0 is None:
                d0 = s0.data

                def bare(d):
                    return jax.lax.scan(lambda x, _: (mjx.step(mx, x), None), d, None,
                                        length=ticks)[0]

                c_bare, t_bare = _time_calls(jax.jit(jax.vmap(bare)), (d0,), repeats)

            def ctl(s, v, p, sim=sim):
                return sim.rollout(s, ticks, v, p)[0]

            ctl = jax.jit(jax.vmap(ctl))
            c_ctl, _ = first_call(ctl, s0, v, pushes)
            extra = {}
            if start == "pushed":
                s0, pushes = pushed_start(ctl, s0, v, B, ticks, sim.dt_s, seed, devices)
                extra = dict(fallen_at_start=int(np.sum(np.asarray(s0.fell))))
            t_ctl = timeit(ctl, s0, v, pushes, repeats=repeats)
            row = dict(B=B, devices=len(devices), ticks=ticks, start=start, **extra,
                       variant=name, overrides=over,
                       bare_compile_s=c_bare, bare_call_s=t_bare,
                       bare_steps_per_s=B * ticks / t_bare, ctl_compile_s=c_ctl,
                       ctl_call_s=t_ctl, ctl_steps_per_s=B * ticks / t_ctl,
                       ratio=t_bare / t_ctl)
            rows.append(row)
            print(f"B={B:5d}: bare {row['bare_steps_per_s']:10.0f} steps/s (compile "
                  f"{c_bare:5.1f} s) | controlled {name}: {row['ctl_steps_per_s']:10.0f} "
                  f"steps/s (compile {c_ctl:5.1f} s) | ratio {row['ratio']:.3f}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int_list("--sizes", lo=1), default=None,
                    help="comma-separated batch sizes (default: 1,64 on CPU, "
                         "1024,4096,8192 on GPU)")
    ap.add_argument("--ticks", type=int, default=100, help="ticks per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variant", type=parse_variant, action="append", default=None,
                    metavar="NAME:SECTION.KEY=VALUE,...",
                    help="a controller variant to time (repeatable; default: the defaults)")
    ap.add_argument("--start", choices=("keyframe", "pushed"), default="keyframe",
                    help="time the controlled calls from the unpushed walk's start, or from "
                         "pushed robots (module docstring)")
    ap.add_argument("--seed", type=int, default=0, help="the pushes of --start pushed")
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
    log_every = SimConfig().log_every  # the controlled rollout logs every log_every ticks
    if a.ticks % log_every:
        ap.error(f"--ticks must be a multiple of {log_every} (the rollout's log interval), "
                 f"got {a.ticks}")
    info = run_info(cpu_count=os.cpu_count(), devices=n_dev)
    print(info, flush=True)
    variants = checked_variants(ap, a.variant, sim_ok=True)
    rows = bench(sizes, a.ticks, a.repeats, variants, a.start, a.seed)
    write_json_atomic(a.out, dict(info=info, rows=rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
