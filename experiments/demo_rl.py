"""Baseline against the RL policy on the same strong push (part of ``make demo``).

Both robots walk from rest at 0.3 m/s and take the same push on the torso (``--push``, by
default 350 N to the left, 90 deg in the heading frame, at 3.05 s: early in a single support
of the baseline's walk; the default policy's walk has its own timing; the policy recovers
from it, with a wide detour, and the baseline falls):
the baseline (model-based step timing, theta = 0, on the policy's controller settings) and a
policy (``--policy``, by default ``policy.DEFAULT_POLICY``) choosing f, r and theta every 20 ms
(``policy.PolicyDriver``).
Writes to ``--out`` (default ``results/``):
  - ``demo_rl_baseline.png`` and ``demo_rl_policy.png``: footsteps (top view), DCM planned
    against measured, T_rem nominal against adjusted (``viz.walk_figure``);
  - ``demo_rl.gif``: the two side by side (MuJoCo's offscreen renderer; skipped with a message
    where no GL context can be made);
  - ``demo_rl.json``: per method, what ``simulate --json`` reports (fall, recovery, deviation).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import jax.numpy as jnp  # noqa: E402

from experiments.common import run_info, setup_logging  # noqa: E402
from experiments.demo_walk import push_demo_args  # noqa: E402
from kangaroo_mjx.envs.pushes import Pushes  # noqa: E402
from kangaroo_mjx.envs.runners import ChunkRunner  # noqa: E402
from kangaroo_mjx.evaluation.metrics import summarize  # noqa: E402
from kangaroo_mjx.policy import DEFAULT_POLICY, Policy, PolicyDriver  # noqa: E402
from kangaroo_mjx.results_io import write_json_atomic  # noqa: E402
from kangaroo_mjx.viz.video import render_side_by_side  # noqa: E402
from kangaroo_mjx.viz.walk_figure import walk_figure  # noqa: E402


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", type=pathlib.Path, default=DEFAULT_POLICY)
    return push_demo_args(ap, argv, "350,90,3.05")


def _title(name, push, s):
    f_n, d_deg, t_p = push
    rec = s["pushes"][0]
    outcome = ("FELL at {:.2f} s".format(s["fall_time_s"]) if s["fell"] else
               (f"recovered in {rec['recovery_time_s']:.2f} s" if rec["recovered"]
                else "no fall, not settled"))
    return f"{name}: push {f_n:g} N toward {d_deg:g} deg at {t_p:g} s: {outcome}"


def main(argv=None):
    a = parse_args(argv)
    setup_logging()
    a.out.mkdir(parents=True, exist_ok=True)
    try:
        pol = Policy.load(a.policy)
    except (FileNotFoundError, ValueError) as e:
        print(f"demo_rl: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    v = jnp.asarray([a.vref, 0.0])
    pushes = Pushes.make([a.push_tuple], max_pushes=1)
    out = run_info(policy=str(a.policy), push=list(a.push_tuple), vref_mps=a.vref)
    logs, sims = {}, {}
    print(f"demo_rl: baseline against the policy {pol.name} on a push of {a.push_tuple[0]:g} N "
          f"toward {a.push_tuple[1]:g} deg at {a.push_tuple[2]:g} s", flush=True)
    for name in ("baseline", "policy"):
        # both on the policy's controller settings, the baseline in its own mode
        sim = (pol.setup.sim(mode="baseline", max_pushes=1) if name == "baseline"
               else pol.make_sim(max_pushes=1))
        driver = None if name == "baseline" else PolicyDriver(sim, pol)
        runner = ChunkRunner(sim, chunk_s=1.0, driver=driver)
        s0 = sim.reset() if driver is None else driver.init(sim.reset())
        _, log, _ = runner.run(s0, a.seconds, v, pushes, None, label=f"demo {name}")
        s = summarize(log, [a.push_tuple], sim.cfg, v_ref_W=(a.vref, 0.0))
        out[name] = s
        title = _title("baseline (model-based timing, theta = 0)" if name == "baseline"
                       else f"RL policy {pol.name}", a.push_tuple, s)
        walk_figure(log, a.push_tuple, a.out / f"demo_rl_{name}.png", title=title,
                    vref_mps=a.vref,
                    foot_half_size_m=(sim.info.foot_half_length_m, sim.info.foot_half_width_m),
                    push_duration_s=sim.cfg.push_duration_s)
        logs[name], sims[name] = log, sim
        print(title, flush=True)
    msg = ("video skipped (--no-video)" if a.no_video else
           render_side_by_side(sims["baseline"].m, [logs["baseline"], logs["policy"]],
                               ["baseline", f"RL: {pol.name}"], a.out / "demo_rl.gif"))
    out["video"] = msg
    out["wall_s"] = time.perf_counter() - t0
    write_json_atomic(a.out / "demo_rl.json", out)
    print(f"figures: {a.out / 'demo_rl_baseline.png'}, {a.out / 'demo_rl_policy.png'}")
    print(msg)
    print(f"wall time {out['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
