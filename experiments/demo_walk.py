"""Walking demo (``make demo``): the Kangaroo walks at 0.3 m/s in MJX, takes a lateral push on
the torso, and recovers under the paper's baseline (model-based step and timing adaptation,
theta = 0) on the default controller (``config.defaults``).

Writes to ``--out`` (default ``results/``):
  - ``demo_walk.png``: top view of the footsteps (landed, planned, nominal) with the CoM and
    DCM paths; DCM planned vs measured over time; T_rem nominal vs adapted;
  - ``demo_walk.gif``: a video from MuJoCo's offscreen renderer (``MUJOCO_GL=egl``); where no
    GL context can be made, only the video is skipped, with a message;
  - ``demo_walk.json``: the summary printed at the end (fell or not, recovery time, largest
    deviation from the nominal path).
Runs on the CPU by default; the first simulated second includes the one compile
(docs/benchmarks.md gives the times).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from experiments.common import setup_logging  # noqa: E402
from kangaroo_mjx import config as config_lib  # noqa: E402
from kangaroo_mjx.envs.pushes import Pushes  # noqa: E402
from kangaroo_mjx.envs.runners import ChunkRunner  # noqa: E402
from kangaroo_mjx.evaluation.metrics import summarize  # noqa: E402
from kangaroo_mjx.results_io import write_json_atomic  # noqa: E402
from kangaroo_mjx.viz.video import render_gif  # noqa: E402
from kangaroo_mjx.viz.walk_figure import walk_figure  # noqa: E402


def push_demo_args(ap, argv, default_push: str):
    """Parse a push demo's shared arguments (--vref, --seconds, --push, --no-video, --out) with
    their checks; ``a.push_tuple`` is (force_N, dir_deg, t_s)."""
    ap.add_argument("--vref", type=float, default=0.3, help="forward speed [m/s]")
    ap.add_argument("--seconds", type=float, default=6.5, help="simulated time [s]")
    ap.add_argument("--push", default=default_push, help="FORCE_N,DIR_DEG,T_S of the push")
    ap.add_argument("--no-video", action="store_true")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"))
    a = ap.parse_args(argv)
    try:
        f, d, t = (float(x) for x in a.push.split(","))
    except ValueError:
        ap.error(f"--push expects FORCE_N,DIR_DEG,T_S, got {a.push!r}")
    if not 0 < f <= 5000 or t < 0 or t >= a.seconds:
        ap.error(f"--push needs 0 < FORCE_N <= 5000 and 0 <= T_S < --seconds, got {a.push!r}")
    if not 0 < a.seconds <= 60:
        ap.error(f"--seconds must be in (0, 60], got {a.seconds}")
    if not -1 <= a.vref <= 1:
        ap.error(f"--vref must be in [-1, 1] m/s, got {a.vref}")
    a.push_tuple = (f, d, t)
    return a


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    return push_demo_args(ap, argv, "150,90,3.05")


def main(argv=None):
    a = parse_args(argv)
    setup_logging()
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # the baseline on the default controller (config.defaults: the default policy's)
    sim = config_lib.resolve().sim(mode="baseline", log_every=10)
    cfg = sim.cfg
    runner = ChunkRunner(sim, chunk_s=1.0)
    print(f"demo: walk at {a.vref:g} m/s for {a.seconds:g} s, push {a.push_tuple[0]:g} N "
          f"toward {a.push_tuple[1]:g} deg at {a.push_tuple[2]:g} s (MJX on "
          f"{jax.devices()[0].platform}; the first chunk includes the compile)", flush=True)
    s, log, timing = runner.run(sim.reset(), a.seconds, jnp.asarray([a.vref, 0.0]),
                                Pushes.make([a.push_tuple]), label="demo")
    summary = summarize(log, [a.push_tuple], cfg, v_ref_W=(a.vref, 0.0))
    summary["vref_mps"] = a.vref
    t = np.asarray(log.t_s)
    after = t >= a.push_tuple[2]
    lat = np.asarray(log.com_W)[:, 1] - float(np.asarray(log.com_W)[0, 1])
    summary["max_lateral_dev_after_push_m"] = float(np.abs(lat[after]).max())
    summary["first_chunk_s"] = timing["first_chunk_s"]
    f_n, d_deg, t_p = a.push_tuple
    rec = summary["pushes"][0]
    title = (f"baseline, v_ref = {a.vref:g} m/s, push {f_n:g} N toward {d_deg:g} deg at "
             f"{t_p:g} s: " + ("FELL" if summary["fell"] else
                               (f"recovered in {rec['recovery_time_s']:.2f} s"
                                if rec["recovered"] else "no fall, not settled")))
    walk_figure(log, a.push_tuple, a.out / "demo_walk.png", title=title, vref_mps=a.vref,
                foot_half_size_m=(sim.info.foot_half_length_m, sim.info.foot_half_width_m),
                push_duration_s=cfg.push_duration_s)
    msg = "video skipped (--no-video)" if a.no_video else render_gif(sim.m, log,
                                                                    a.out / "demo_walk.gif")
    summary["video"] = msg
    summary["wall_s"] = time.perf_counter() - t0
    write_json_atomic(a.out / "demo_walk.json", summary)
    p = summary["pushes"][0]
    print("\n=== summary ===")
    fell_txt = f"YES at {summary['fall_time_s']:.2f} s" if summary["fell"] else "no"
    print(f"fell: {fell_txt}")
    if p["recovered"]:
        print(f"push {p['force_N']:g} N toward {p['dir_deg']:g} deg at {p['t_s']:g} s: "
              f"recovered in {p['recovery_time_s']:.2f} s (step part of the DCM error below "
              f"{cfg.settle_xi_step_m * 1e3:g} mm for {cfg.settle_time_s:g} s)")
    else:
        print(f"push {p['force_N']:g} N: not recovered within {cfg.recovery_window_s:g} s "
              f"(window complete: {p['window_complete']})")
    print(f"largest deviation from the nominal path: {summary['max_lateral_dev_m']:.3f} m "
          f"(lateral, CoM; {summary['max_lateral_dev_after_push_m']:.3f} m after the push)")
    speed = summary["mean_speed_mps"]
    speed = "n/a (run too short)" if speed is None else f"{speed:.3f} m/s"
    print(f"mean forward speed: {speed}; self-collision: "
          f"{'yes' if summary['self_collision'] else 'no'}")
    print(f"figure: {a.out / 'demo_walk.png'}")
    print(msg)
    print(f"wall time {summary['wall_s']:.0f} s (first chunk, with the compile, "
          f"{timing['first_chunk_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
