"""Cross-over steps: a strong lateral push, baseline against parametrised mode with a hand-set
region angle theta toward the push (MJX, batched over forces).

Every robot walks at 0.3 m/s under the baseline controller until ``--t-push``, when it is
pushed toward ``--dir`` (default 90 deg, to the left) while the right foot swings (at the
default times). From the push on, the parametrised robots switch to parametrised mode: nominal
f and r, no QP timing adaptation, and theta = ``--theta-deg`` (toward the push: positive for a
push to the left), applied only while the step strategy is active
(``ControllerConfig.gate_theta``), so the swing foot may land across the stance foot. Both
modes walk the baseline gait until the push: the start from rest needs the baseline's timing
adaptation (docs/benchmarks.md).
Reported per force: fell, recovery time, whether a cross-over step happened (a right foot
landing left of the left foot, or the reverse, in the heading frame), and whether the legs
collided (any leg-vs-leg contact, ``envs.contacts``).
Writes ``--out``/crossover.json and crossover.png (footsteps of the largest force).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import float_list, robot_log, run_info, setup_logging, tile
from kangaroo_mjx.controller import (
    PARAMETRISED_MODES,
    ControllerConfig,
    StepParams,
    WalkingController,
)
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
from kangaroo_mjx.evaluation.metrics import summarize, touchdowns
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import load_model


def crossings(log):
    """Landings [(t_s, side, y_rel_m)] and whether any foot landed across the other one.

    ``y_rel`` is the landed foot's lateral position relative to the foot it stepped from, in
    the heading frame (yaw 0: world y); a left foot with y_rel < 0 or a right foot with
    y_rel > 0 has crossed over.
    """
    out = [(t, "left" if left else "right", float(p[1] - q[1]))
           for t, left, p, q in touchdowns(log)]
    crossed = any((side == "left" and y < 0) or (side == "right" and y > 0)
                  for _, side, y in out)
    return out, crossed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--forces", type=float_list("--forces", lo=1e-6),
                    default=[150.0, 200.0, 250.0, 300.0, 350.0], help="comma list [N]")
    ap.add_argument("--dir", type=float, default=90.0, help="push direction [deg]")
    ap.add_argument("--t-push", type=float, default=2.5, help="push onset [s]")
    ap.add_argument("--theta-deg", type=float, default=60.0)
    ap.add_argument("--seconds", type=float, default=5.5)
    ap.add_argument("--mode", choices=PARAMETRISED_MODES, default="parametrised",
                    help="the controller mode after the push (parametrised_qp keeps the QP's "
                         "timing adaptation)")
    ap.add_argument("--f-hz", type=float, default=None,
                    help="step frequency after the push [Hz] (default: nominal)")
    ap.add_argument("--r-ss", type=float, default=None,
                    help="single-support ratio after the push (default: nominal)")
    ap.add_argument("--swing-cross-lag", type=float, default=0.0,
                    help="ControllerConfig.swing_cross_lag: lateral swing motion lagging the "
                         "forward one for cross-over targets, fraction of the swing in [0, 0.6] "
                         "(0: straight swing path)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/crossover"))
    a = ap.parse_args(argv)
    setup_logging()
    forces = a.forces
    if not -90 <= a.theta_deg <= 90:
        ap.error(f"--theta-deg must be in [-90, 90], got {a.theta_deg}")
    if not 0 <= a.swing_cross_lag <= 0.6:
        ap.error(f"--swing-cross-lag must be in [0, 0.6], got {a.swing_cross_lag}")
    m = load_model()
    B = len(forces)
    pushes = jax.tree.map(lambda *x: jnp.stack(x),
                          *[Pushes.make([(f, a.dir, a.t_push)]) for f in forces])
    v = tile(jnp.asarray([0.3, 0.0], jnp.float32), B)
    results = {}
    logs = {}
    pre = None  # (state at the push, log up to it): the baseline's, shared by both modes
    for mode in ("baseline", "parametrised"):
        ctl = WalkingController(m, cfg=ControllerConfig(gate_theta=True,
                                                         swing_cross_lag=a.swing_cross_lag))
        sim = WalkingSim(m, ctl, SimConfig(mode=a.mode if mode == "parametrised" else mode,
                                           log_every=10))
        runner = ChunkRunner(sim, chunk_s=0.5, batched=True)
        params = None
        if mode == "parametrised":
            pc = ctl.planner_cfg
            f = pc.f_nom_hz if a.f_hz is None else a.f_hz
            r = pc.r_ss_nom if a.r_ss is None else a.r_ss
            params = StepParams(f_hz=jnp.full(B, f, jnp.float32),
                                r_ss=jnp.full(B, r, jnp.float32),
                                theta_rad=jnp.full(B, math.radians(a.theta_deg), jnp.float32))
        else:
            q0, v0 = sim.keyframe_state()
            s = sim.reset(np.tile(q0, (B, 1)), np.tile(v0, (B, 1)))
            # both modes walk the same baseline gait until the push (the parametrised mode
            # without timing adaptation does not start from rest: see the module docstring)
            pre = runner.run(s, a.t_push, v, pushes, None, label="pre-roll (baseline)")[:2]
        s, log1, _ = runner.run(pre[0], a.seconds - a.t_push, v, pushes, params, label=mode)
        log = jax.tree.map(lambda x, y: np.concatenate([x, y], axis=1), pre[1], log1)
        rows = []
        for i, f in enumerate(forces):
            one = robot_log(log, i)
            sm = summarize(one, [(f, a.dir, a.t_push)], sim.cfg)
            lands, crossed = crossings(one)
            rows.append(dict(force_N=f, fell=sm["fell"], fall_time_s=sm["fall_time_s"],
                             recovered=sm["pushes"][0]["recovered"],
                             recovery_time_s=sm["pushes"][0]["recovery_time_s"],
                             cross_over=crossed, self_collision=sm["self_collision"],
                             collision_time_s=sm["collision_time_s"],
                             landings=[x for x in lands if x[0] > a.t_push][:4]))
        results[mode] = rows
        logs[mode] = log
        for r in rows:
            print(f"{mode:12s} {r['force_N']:5.0f} N: fell {r['fell']!s:5s} recovered "
                  f"{r['recovered']!s:5s} cross-over {r['cross_over']!s:5s} "
                  f"legs collided {r['self_collision']}", flush=True)
    out = run_info(dir_deg=a.dir, t_push_s=a.t_push, theta_deg=a.theta_deg,
                   swing_cross_lag=a.swing_cross_lag, mode=a.mode, f_hz=a.f_hz, r_ss=a.r_ss,
                   results=results)
    write_json_atomic(a.out / "crossover.json", out)
    info = sim.info
    _figure(a.out / "crossover.png", logs, forces, results, a,
            (info.foot_half_length_m, info.foot_half_width_m))
    return 0


def _figure(path, logs, forces, results, a, foot_half_size_m):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    # the largest force the parametrised mode recovered, else the largest force
    rec = [i for i, r in enumerate(results["parametrised"]) if r["recovered"]]
    i = max(rec) if rec else len(forces) - 1
    hl, hw = foot_half_size_m
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    for ax, mode in zip(axs, ("baseline", "parametrised"), strict=True):
        log = robot_log(logs[mode], i)
        t = log.t_s
        sel = t < a.t_push + 2.5
        for tk, left, p, _ in touchdowns(log):
            if tk < a.t_push + 2.5:
                ax.add_patch(Rectangle((p[0] - hl, p[1] - hw), 2 * hl, 2 * hw,
                                       fill=False, color="C0" if left else "C3",
                                       lw=2 if tk > a.t_push else 0.8))
        ax.plot(log.com_W[sel, 0], log.com_W[sel, 1], color="C2", lw=1)
        r = results[mode][i]
        ax.set_title(f"{mode}: {forces[i]:g} N toward {a.dir:g} deg - "
                     + ("fell" if r["fell"] else "recovered" if r["recovered"] else "no fall")
                     + (", cross-over" if r["cross_over"] else "")
                     + (", LEGS COLLIDED" if r["self_collision"] else ""), fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
    axs[0].set_ylabel("y [m] (blue: left foot, red: right; bold: after the push)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
