"""Benchmark: the plain-MuJoCo engine check, one robot at a time against N in lock step.

``runners.run_mujoco`` (one robot, the jitted controller called from Python every tick)
against ``runners.run_mujoco_batch`` (N robots, one vmapped controller call per tick for all,
one ``mj_step`` per robot), both walking the baseline controller unpushed from rest, in the
same process. Each runner reports the wall time of its first tick (the compiles) and of the
rest, so the table gives the compile wall and the cost per simulated robot-second after it;
the speed-up is the ratio of the latter. The batched robots must walk as the single one
does (the largest base-position difference is reported).

    python -m experiments.bench_engine_check [--sizes 16,64] [--seconds 1.0] [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import int_list, run_info
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import run_mujoco, run_mujoco_batch
from kangaroo_mjx.envs.walking_sim import WalkingSim
from kangaroo_mjx.results_io import json_text, write_json_atomic


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_engine_check",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int_list("--sizes", lo=1, hi=4096), default=[16, 64],
                    help="batch sizes N")
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated time of the long run")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="JSON file")
    a = ap.parse_args(argv)
    if not 0.1 <= a.seconds <= 20.0:
        ap.error(f"--seconds must be in [0.1, 20] s, got {a.seconds}")
    sim = WalkingSim()
    v = jnp.asarray([0.3, 0.0])
    none = Pushes.make([])
    rows = []

    def per_robot_s(tm, n):  # wall per simulated robot-second after the first tick
        return (tm["wall_s"] - tm["first_tick_s"]) / ((tm["ticks"] - 1) * sim.dt_s) / n

    tm = {}
    ref = run_mujoco(sim, a.seconds, v, none, timing=tm)
    per1 = per_robot_s(tm, 1)
    rows.append(dict(runner="run_mujoco", n=1, first_tick_s=tm["first_tick_s"],
                     wall_s=tm["wall_s"], s_per_robot_s=per1, speedup=1.0,
                     max_base_diff_m=0.0))
    print(f"run_mujoco        N=1    first tick {tm['first_tick_s']:6.1f} s  {per1:7.3f} s per "
          f"robot-second", flush=True)
    for n in a.sizes:
        pushes = jax.tree.map(lambda x, n=n: jnp.tile(x[None], (n, 1)), none)
        tm = {}
        logs = run_mujoco_batch(sim, a.seconds, v, pushes, timing=tm)
        per = per_robot_s(tm, n)
        diff = max(float(np.abs(lg.base_W - ref.base_W).max()) for lg in logs)
        rows.append(dict(runner="run_mujoco_batch", n=n, first_tick_s=tm["first_tick_s"],
                         wall_s=tm["wall_s"], s_per_robot_s=per, speedup=per1 / per,
                         max_base_diff_m=diff))
        print(f"run_mujoco_batch  N={n:<4d} first tick {tm['first_tick_s']:6.1f} s  {per:7.3f} s "
              f"per robot-second  speed-up {per1 / per:5.1f}  max base difference {diff:.1e} m",
              flush=True)
    out = dict(run_info(), seconds=a.seconds, rows=rows,
               command="python -m experiments.bench_engine_check "
               + " ".join(sys.argv[1:] if argv is None else argv))
    if a.out:
        write_json_atomic(a.out, out)
    else:
        print(json_text(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
