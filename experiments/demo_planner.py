"""Planner demo (``make demo``): walk at 0.3 m/s, push, and recover by stepping.

The robot is reduced here to its DCM: ``xi_dot = (xi - v) / b + b F_push / m``, driven by the
planner's VRP reference through the DCM tracking law, with the VRP offset limited to the foot
rectangle (what the ankle can do). This is the planner-only closed loop; the whole robot in
MJX is ``experiments/demo_walk.py``. The mass is the robot model's (``robot.RobotInfo``).

Three runs share one jitted ``lax.scan``: no push (the nominal footsteps), a lateral push with
the baseline (``theta = 0``, model-based timing), and the same push with the step region
rotated toward the push by a hand-set rule (``theta = +-theta_cross`` while stepping is needed
and the swing foot is on the far side of the push; otherwise 0), which yields a cross-over step.

Writes ``results/planner_demo.png`` and ``results/planner_demo.json`` and prints a summary.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from kangaroo_mjx import planner_jax as P
from kangaroo_mjx.frames import push_direction_W
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.robot import RobotInfo, load_model

MASS_KG = RobotInfo.from_model(load_model()).total_mass_kg
FALL_DCM_DIST_M = 0.6  # DCM this far from the stance foot: not capturable by a step


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vref", type=float, default=0.3, help="forward speed [m/s]")
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated time [s]")
    ap.add_argument("--push-force", type=float, default=150.0, help="push force [N]")
    ap.add_argument("--push-dir", type=float, default=90.0,
                    help="push direction in the heading frame [deg] (0 forward, 90 left)")
    ap.add_argument("--push-time", type=float, default=None,
                    help="push onset [s]; default: early in a right-foot swing after 2 s")
    ap.add_argument("--push-duration", type=float, default=0.1, help="push duration [s]")
    ap.add_argument("--theta-cross", type=float, default=60.0,
                    help="region rotation of the cross-over run [deg], in (0, 90]")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results"))
    a = ap.parse_args(argv)
    if a.seconds <= 0 or a.seconds > 60:
        ap.error(f"--seconds must lie in (0, 60], got {a.seconds}")
    if a.push_force < 0:
        ap.error(f"--push-force must be >= 0 N, got {a.push_force}")
    if not 0 < a.theta_cross <= 90:
        ap.error(f"--theta-cross must lie in (0, 90] deg, got {a.theta_cross}")
    if a.push_duration <= 0:
        ap.error(f"--push-duration must be > 0 s, got {a.push_duration}")
    return a


@functools.partial(jax.jit, static_argnames=("cfg", "n_steps", "rotate"))
def closed_loop(cfg, n_steps, rotate, v_ref_W, push_W, t_on, t_off, theta_cross):
    """Planner + DCM tracking + DCM dynamics at 1 / dt_s, as one scan."""
    b, dt = cfg.b_s, cfg.dt_s
    s0 = P.init_state(cfg, [0.02, 0.1469], [0.02, -0.1469], dtype=jnp.float64)
    _, r0 = P.plan_tick(cfg, s0, jnp.zeros(2), v_ref_W, advance=False)
    half = jnp.array([cfg.foot_half_length_m, cfg.foot_half_width_m])

    def step(carry, k):
        s, xi, theta, fallen = carry
        t = k * dt
        s_new, refs = P.plan_tick(cfg, s, xi, v_ref_W, theta_rad=theta)
        v_cmd = P.dcm_tracking_vrp(xi, refs.xi_ref_W[:2], refs.v_ref_W[:2], b, cfg.K_xi)
        v_cmd = refs.v_ref_W[:2] + jnp.clip(v_cmd - refs.v_ref_W[:2], -half, half)
        f_push = jnp.where((t >= t_on) & (t < t_off), push_W, 0.0)
        xi_new = xi + dt * ((xi - v_cmd) / b + b * f_push / MASS_KG)
        # fall: the DCM left the reach of the stance foot (0.6 m); the run then freezes
        fallen_new = fallen | (jnp.linalg.norm(xi_new - s_new.p_stance_W) > FALL_DCM_DIST_M)
        xi_new = jnp.where(fallen, xi, xi_new)
        s_new = jax.tree.map(lambda a, b_: jnp.where(fallen, a, b_), s, s_new)
        # hand-set region rule: in single support, rotate toward the push when stepping is
        # needed and the swing foot is on the far side (right foot swinging, push to the left,
        # and vice versa); the angle is held until the phase changes
        need = jnp.linalg.norm(refs.xi_step_W) > 0.0
        lat = refs.xi_step_W[1]
        sign = jnp.where(~s.swing_left & (lat > 0), 1.0,
                         jnp.where(s.swing_left & (lat < 0), -1.0, 0.0))
        same_phase = (s_new.in_ss == s.in_ss)
        held = jnp.where(same_phase, theta, 0.0)
        theta_new = jnp.where(rotate & need & s.in_ss & (sign != 0) & same_phase,
                              sign * theta_cross, held)
        log = dict(t=t, xi=xi, xi_ref=refs.xi_ref_W[:2], p_stance=s.p_stance_W,
                   in_ss=s.in_ss, T_rem=refs.T_rem_s, T_rem_nom=refs.T_rem_nom_s,
                   theta=theta, xi_step=refs.xi_step_W, target=refs.footsteps_W[0],
                   status=refs.qp_status, swing_left=s.swing_left, fallen=fallen)
        return (s_new, xi_new, theta_new, fallen_new), log

    init = (s0, r0.xi1_des_W, jnp.zeros((), jnp.float64), jnp.asarray(False))
    _, logs = jax.lax.scan(step, init, jnp.arange(n_steps))
    return logs


def footsteps_of(log):
    """Landed footsteps: stance positions at each change of stance."""
    p = np.asarray(log["p_stance"])
    idx = np.r_[0, np.nonzero(np.any(np.abs(np.diff(p, axis=0)) > 1e-9, axis=1))[0] + 1]
    return p[idx], np.asarray(log["t"])[idx]


def cross_over_steps(log):
    """[n_steps - 1] bool: footstep i landed on the far side of the stance foot i - 1.

    The first stance foot is the left one (``init_state`` with ``swing_left=False``), so odd
    footsteps are right feet and even ones left feet (heading yaw 0: left is +y).
    """
    steps, _ = footsteps_of(log)
    i = np.arange(1, len(steps))
    dy = steps[1:, 1] - steps[:-1, 1]
    return np.where(i % 2 == 1, dy > 0.0, dy < 0.0)


def summarise(log, nominal_log, t_on):
    """Fall flag, recovery time (last tick needing the step strategy, after the push),
    largest lateral DCM deviation from the no-push run, shortest adjusted T_rem."""
    t = np.asarray(log["t"])
    fell = bool(np.any(log["fallen"]))
    after = t >= t_on
    stepping = np.linalg.norm(np.asarray(log["xi_step"]), axis=1) > 0.0
    idx = np.nonzero(after & stepping)[0]
    rec = None
    if not fell and len(idx) and idx[-1] + 1 < len(t):
        rec = float(t[idx[-1] + 1] - t_on)
    dev = np.abs(np.asarray(log["xi"])[:, 1] - np.asarray(nominal_log["xi"])[:, 1])
    return dict(fell=fell, fall_time_s=float(t[np.argmax(log["fallen"])]) if fell else None,
                recovery_time_s=rec, max_lateral_dcm_dev_m=float(np.max(dev[after])),
                min_T_rem_adjusted_s=float(np.min(np.asarray(log["T_rem"])[after])),
                qp_failures=int(np.sum(np.asarray(log["status"]) != 0)))


def plot(runs, nominal, args, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    hl, hw = args.foot_half_size_m
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5))
    nom_steps, _ = footsteps_of(nominal)
    for ax, (name, log) in zip(axes[0], runs.items(), strict=True):
        for (x, y) in nom_steps:
            ax.add_patch(Rectangle((x - hl, y - hw), 2 * hl, 2 * hw, fill=False, ls="--",
                                   ec="0.55", lw=1))
        steps, t_steps = footsteps_of(log)
        for i, (x, y) in enumerate(steps):
            ax.add_patch(Rectangle((x - hl, y - hw), 2 * hl, 2 * hw, alpha=0.55,
                                   fc="tab:red" if t_steps[i] >= args.push_at else "tab:blue"))
            ax.annotate(str(i + 1), (x, y), ha="center", va="center", fontsize=7)
        xi = np.asarray(log["xi"])
        ax.plot(*np.asarray(nominal["xi"]).T, color="0.6", lw=1, label="DCM, no push")
        ax.plot(*np.asarray(log["xi_ref"]).T, color="tab:green", lw=1.2, label="DCM planned")
        ax.plot(*xi.T, color="k", lw=1, ls=":", label="DCM measured")
        k = np.searchsorted(np.asarray(log["t"]), args.push_at)
        d = np.asarray(push_direction_W(args.push_dir))[:2]
        ax.annotate("", xy=xi[k], xytext=xi[k] - 0.25 * d,
                    arrowprops=dict(arrowstyle="->", color="tab:purple", lw=2))
        fell = bool(np.any(log["fallen"]))
        ax.set_title(f"{name}{' - falls' if fell else ''}\nfootsteps: dashed nominal, red after "
                     "the push", fontsize=10)
        ax.set_xlabel("x_W [m]")
        ax.set_ylabel("y_W [m]")
        ax.set_aspect("equal")
        ax.autoscale()
        ax.legend(loc="lower right", fontsize=8)
    ax = axes[1, 0]
    t = np.asarray(nominal["t"])
    ax.plot(t, np.asarray(nominal["xi"])[:, 1], color="0.6", label="no push")
    for (name, log), c in zip(runs.items(), ("tab:orange", "tab:red"), strict=True):
        ax.plot(t, np.asarray(log["xi"])[:, 1], color=c, label=f"{name}: measured")
        ax.plot(t, np.asarray(log["xi_ref"])[:, 1], color=c, ls="--", lw=0.8,
                label=f"{name}: planned")
    ax.axvspan(args.push_at, args.push_at + args.push_duration, color="tab:purple", alpha=0.2)
    ax.set_xlabel("t [s]  (a run that falls is frozen at its fall)")
    ax.set_ylabel("lateral DCM y_W [m]")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    for (name, log), c in zip(runs.items(), ("tab:orange", "tab:red"), strict=True):
        ax.plot(t, np.asarray(log["T_rem_nom"]), color=c, ls="--", lw=0.8,
                label=f"{name}: T_rem nominal")
        ax.plot(t, np.asarray(log["T_rem"]), color=c, label=f"{name}: T_rem adjusted")
    ax.axvspan(args.push_at, args.push_at + args.push_duration, color="tab:purple", alpha=0.2)
    ax.set_xlim(args.push_at - 1.0, min(t[-1], args.push_at + 2.0))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("remaining phase time [s]")
    ax.legend(fontsize=8)
    fig.suptitle(f"Planner demo: {args.vref} m/s, push {args.push_force:.0f} N toward "
                 f"{args.push_dir:.0f} deg for {args.push_duration} s (DCM closed loop, CPU)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    args = parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # the demo's precision policy: float64 on CPU
    cfg = P.PlannerConfig()
    n = int(round(args.seconds / cfg.dt_s))
    v_ref = jnp.array([args.vref, 0.0])
    zero = jnp.zeros(2)
    t0 = time.time()
    print(f"[demo] planning {args.seconds} s of walking at {args.vref} m/s (1 kHz, "
          f"{jax.default_backend()})", flush=True)
    nominal = closed_loop(cfg, n, False, v_ref, zero, -1.0, -1.0, 0.0)
    nominal = jax.tree.map(np.asarray, nominal)
    if args.push_time is None:
        # early in the first right-foot swing after t = 2 s
        t = nominal["t"]
        ok = (t >= 2.0) & nominal["in_ss"] & ~nominal["swing_left"]
        k = int(np.argmax(ok))
        args.push_at = float(t[k] + 0.05)
    else:
        args.push_at = args.push_time
    push_W = jnp.asarray(push_direction_W(args.push_dir))[:2] * args.push_force
    t_on, t_off = args.push_at, args.push_at + args.push_duration
    theta = math.radians(args.theta_cross)
    runs = {
        "baseline (theta = 0)": closed_loop(cfg, n, False, v_ref, push_W, t_on, t_off, 0.0),
        f"rotated region (theta = {args.theta_cross:.0f} deg)":
            closed_loop(cfg, n, True, v_ref, push_W, t_on, t_off, theta),
    }
    runs = {k: jax.tree.map(np.asarray, v) for k, v in runs.items()}
    print(f"[demo] 3 closed-loop runs of {n} ticks in {time.time() - t0:.1f} s "
          f"(including compilation)", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    summary = {"config": dataclasses.asdict(cfg),  # with the nested solver options
               "push": dict(force_N=args.push_force, dir_deg=args.push_dir, t_s=args.push_at,
                            duration_s=args.push_duration), "runs": {}}
    for name, log in runs.items():
        s = summarise(log, nominal, args.push_at)
        s["cross_over_step"] = bool(np.any(cross_over_steps(log)))
        summary["runs"][name] = s
        rec = "n/a" if s["recovery_time_s"] is None else f"{s['recovery_time_s']:.2f} s"
        fell = f"yes, at {s['fall_time_s']:.2f} s" if s["fell"] else "no"
        print(f"[demo] {name}: fell={fell}  recovery={rec}  "
              f"max lateral DCM deviation={s['max_lateral_dcm_dev_m']:.3f} m  "
              f"min adjusted T_rem={s['min_T_rem_adjusted_s']:.3f} s  "
              f"cross-over={s['cross_over_step']}  QP failures={s['qp_failures']}")
    png = args.out / "planner_demo.png"
    args.foot_half_size_m = (cfg.foot_half_length_m, cfg.foot_half_width_m)
    plot(runs, nominal, args, png)
    write_json_atomic(args.out / "planner_demo.json", summary, indent=2)
    print(f"[demo] wrote {png} and {args.out / 'planner_demo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
