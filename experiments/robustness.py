"""Robustness in parallel: N robots walking at 0.3 m/s from perturbed initial states (MJX).

Every robot starts from the stance keyframe with, drawn uniformly from a seeded generator:
actuated joint angles +-``--dq`` [rad], base horizontal velocity +-``--dv`` [m/s] and joint
velocities +-``--dqd`` [rad/s]. All robots run ``--seconds`` under the baseline controller (the
code's defaults, or with ``--set SECTION.KEY=VALUE`` overrides) in one vmapped, chunked
rollout. Reported: the fraction that survives (no fall), self-collisions,
forward speed and lateral drift statistics of the survivors, the first chunk's time (the
compile included) and the wall time. Results go
to ``--out`` (JSON, written atomically); after every chunk a partial result (``"partial":
true``, survival up to the time reached) is written there, so a run cut off by a time limit
still leaves one.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax.numpy as jnp
import numpy as np

from experiments.common import robot_log, run_info, setup_logging, tile
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.evaluation.metrics import summarize
from kangaroo_mjx.results_io import json_text, write_json_atomic


def main(argv=None):
    a = _parse(argv)
    setup_logging()
    return _run(a)


def _parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-envs", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--vref", type=float, default=0.3)
    ap.add_argument("--dq", type=float, default=0.02, help="joint angle noise [rad]")
    ap.add_argument("--dv", type=float, default=0.05, help="base velocity noise [m/s]")
    ap.add_argument("--dqd", type=float, default=0.05, help="joint velocity noise [rad/s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk-s", type=float, default=2.0)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/robustness.json"))
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one controller setting (config.apply_overrides)")
    a = ap.parse_args(argv)
    if a.n_envs < 1:
        ap.error(f"--n-envs must be >= 1, got {a.n_envs}")
    if not 0.0 < a.seconds <= 600.0:
        ap.error(f"--seconds must be in (0, 600], got {a.seconds}")
    for name in ("dq", "dv", "dqd"):
        if not 0.0 <= getattr(a, name) <= 1.0:
            ap.error(f"--{name} must be in [0, 1], got {getattr(a, name)}")
    try:
        a.setup = config_lib.resolve("default", a.set)
    except ValueError as e:
        ap.error(str(e))
    return a


def _run(a):
    sim = a.setup.sim(mode="baseline", log_every=20)
    rng = np.random.default_rng(a.seed)
    qpos, qvel = sim.perturbed_states(a.n_envs, rng, a.dq, a.dv, a.dqd)
    s = sim.reset(qpos, qvel)
    B = a.n_envs
    pushes = tile(Pushes.make([]), B)
    v = tile(jnp.asarray([a.vref, 0.0], jnp.float32), B)
    runner = ChunkRunner(sim, chunk_s=a.chunk_s, batched=True)
    t0 = time.perf_counter()
    head = run_info(n_envs=B, seconds=a.seconds,
                vref_mps=a.vref, seed=a.seed, overrides=a.set,
                noise=dict(dq_rad=a.dq, dv_mps=a.dv, dqd_radps=a.dqd))

    def save_partial(i, n, s_i):
        # survival so far, so a run stopped by a time limit still leaves a result
        f = np.asarray(s_i.fell)
        write_json_atomic(a.out, dict(
            head, partial=True, chunks_done=i, chunks=n,
            t_reached_s=float(np.max(np.asarray(s_i.ctl.t_s))), survived=int((~f).sum()),
            survival_rate=float((~f).mean()), wall_s=time.perf_counter() - t0))

    s, log, timing = runner.run(s, a.seconds, v, pushes, label=f"robustness B={B}",
                                on_chunk=save_partial)
    wall = time.perf_counter() - t0
    fell = np.asarray(s.fell)
    per = [summarize(robot_log(log, i), [], sim.cfg, v_ref_W=(a.vref, 0.0)) for i in range(B)]
    alive = [p for p in per if not p["fell"]]
    # speed is None for runs too short for its window (evaluation.metrics.summarize)
    speeds = np.array([p["mean_speed_mps"] for p in alive if p["mean_speed_mps"] is not None])
    drift = np.array([abs(p["lateral_drift_m"]) for p in alive])
    maxdev = np.array([p["max_lateral_dev_m"] for p in alive])
    out = dict(
        head, partial=False, survived=int((~fell).sum()), survival_rate=float((~fell).mean()),
        self_collisions=int(np.asarray(s.self_collision).sum()),
        fall_times_s=[p["fall_time_s"] for p in per if p["fell"]],
        speed_mps=dict(mean=float(speeds.mean()), min=float(speeds.min()),
                       max=float(speeds.max())) if speeds.size else None,
        lateral_drift_m=dict(mean_abs=float(drift.mean()), max_abs=float(drift.max()))
        if alive else None,
        max_lateral_dev_m=float(maxdev.max()) if alive else None,
        planner_qp_failure_ticks=int(sum(p["planner_qp_failures"] for p in per)),
        wbc_qp_failure_samples=int(sum(p["wbc_qp_failures"] for p in per)),
        first_chunk_s=timing["first_chunk_s"], wall_s=wall,
        env_steps_per_s=B * timing["ticks"] / wall)
    print(json_text(out, indent=1))
    write_json_atomic(a.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
