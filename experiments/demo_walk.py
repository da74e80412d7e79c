"""Walking demo (``make demo``): the Kangaroo walks at 0.3 m/s in MJX, takes a lateral push on
the torso, and recovers under the paper's baseline controller (model-based step and timing
adaptation, theta = 0).

Writes to ``--out`` (default ``results/``):
  - ``demo_walk.png``: top view of the footsteps (landed, planned, nominal) with the CoM and
    DCM paths; DCM planned vs measured over time; T_rem nominal vs adapted;
  - ``demo_walk.gif``: a video from MuJoCo's offscreen renderer (``MUJOCO_GL=egl``); where no
    GL context can be made, only the video is skipped, with a message;
  - ``demo_walk.json``: the summary printed at the end (fell or not, recovery time, largest
    deviation from the nominal path).
Runs on the CPU by default; the first simulated second includes the one compile (52-75 s on
the 2-core CPU machine), each further second took about 4.4 s there.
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

from kangaroo_mjx.results_io import write_json_atomic  # noqa: E402
from kangaroo_mjx.walking_env import (  # noqa: E402
    ChunkRunner,
    Pushes,
    SimConfig,
    WalkingSim,
    summarize,
    touchdowns,
)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vref", type=float, default=0.3, help="forward speed [m/s]")
    ap.add_argument("--seconds", type=float, default=6.5, help="simulated time [s]")
    ap.add_argument("--push", default="150,90,3.05", help="FORCE_N,DIR_DEG,T_S of the push")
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


def figure(log, push, path, summary, vref):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    t = np.asarray(log.t_s)
    f_n, d_deg, t_p = push
    fig = plt.figure(figsize=(11, 7.5))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.25, 1])
    ax = fig.add_subplot(gs[:, 0])
    p0 = np.asarray(log.p_stance_W)[0]
    steps = [(float(t[0]), p0)] + [(tk, p) for tk, _, p, _ in touchdowns(log)]
    for tk, p in steps:
        ax.add_patch(Rectangle((p[0] - 0.105, p[1] - 0.045), 0.21, 0.09, fill=False,
                               color="C3" if tk > t_p else "k", lw=1.2))
    ax.plot([], [], "s", mfc="none", color="k", label="landed before the push")
    ax.plot([], [], "s", mfc="none", color="C3", label="landed after the push")
    after = (t > t_p) & (t < t_p + 2.0)
    ax.plot(log.footstep_nom_W[after, 0], log.footstep_nom_W[after, 1], ".", ms=2,
            color="gray", label="nominal next footstep (after push)")
    ax.plot(log.footstep_W[after, 0], log.footstep_W[after, 1], ".", ms=2, color="C0",
            label="adapted next footstep (after push)")
    ax.plot(log.com_W[:, 0], log.com_W[:, 1], color="C2", lw=1, label="CoM")
    ax.plot(log.xi_W[:, 0], log.xi_W[:, 1], color="C1", lw=1, label="DCM measured")
    ip = np.argmin(np.abs(t - t_p))
    u = np.array([np.cos(np.deg2rad(d_deg)), np.sin(np.deg2rad(d_deg))])
    ax.annotate("", xy=log.com_W[ip, :2] + 0.25 * u, xytext=log.com_W[ip, :2],
                arrowprops=dict(arrowstyle="->", color="orange", lw=2.5))
    ax.text(*(log.com_W[ip, :2] + 0.27 * u), f"{f_n:g} N", color="darkorange")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("footsteps (top view)")
    # below the axes: the equal-aspect top view leaves room there, and the trace stays visible
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=2)
    ax1 = fig.add_subplot(gs[0, 1])
    ax1.plot(t, log.xi_ref_W[:, 1], "--", color="gray", label="DCM planned (reference)")
    ax1.plot(t, log.xi_W[:, 1], color="C1", label="DCM measured")
    ax1.set_ylabel("DCM y [m]")
    ax1.legend(fontsize=7)
    ax2 = fig.add_subplot(gs[1, 1], sharex=ax1)
    ax2.plot(t, log.xi_ref_W[:, 0] - vref * t, "--", color="gray")
    ax2.plot(t, log.xi_W[:, 0] - vref * t, color="C1")
    ax2.set_ylabel("DCM x - v_ref t [m]")
    ax3 = fig.add_subplot(gs[2, 1], sharex=ax1)
    ax3.plot(t, log.T_rem_nom_s, "--", color="gray", label="T_rem nominal")
    ax3.plot(t, log.T_rem_s, color="C3", label="T_rem adapted")
    ax3.set_ylabel("T_rem [s]")
    ax3.set_xlabel("t [s]")
    ax3.legend(fontsize=7)
    for a in (ax1, ax2, ax3):
        a.axvspan(t_p, t_p + 0.1, color="orange", alpha=0.35)
    rec = summary["pushes"][0]
    fig.suptitle(f"baseline, v_ref = {summary['vref_mps']:g} m/s, push {f_n:g} N toward "
                 f"{d_deg:g} deg at {t_p:g} s: "
                 + ("FELL" if summary["fell"] else
                    (f"recovered in {rec['recovery_time_s']:.2f} s" if rec["recovered"]
                     else "no fall, not settled")))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_video(sim, log, path, fps=25):
    """GIF of the logged motion, camera following the base; returns a message."""
    import mujoco
    from PIL import Image
    try:
        renderer = mujoco.Renderer(sim.m, height=360, width=480)
    except Exception as e:  # no GL context on this machine
        return (f"video skipped: no OpenGL context could be made (MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')}): {type(e).__name__}: {e}")
    d = mujoco.MjData(sim.m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = 4.5, 135.0, -12.0
    t = np.asarray(log.t_s)
    dt_log = float(t[1] - t[0])
    stride = max(1, int(round(1.0 / (fps * dt_log))))
    frames = []
    push = np.linalg.norm(np.asarray(log.push_W), axis=-1)
    for i in range(0, len(t), stride):
        d.qpos[:] = np.asarray(log.qpos[i], float)
        mujoco.mj_forward(sim.m, d)
        cam.lookat[:] = [d.qpos[0], d.qpos[1], 0.75]
        renderer.update_scene(d, camera=cam)
        img = renderer.render()
        if push[max(0, i - stride):i + 1].max() > 0:  # orange frame while pushed
            img = img.copy()
            img[:8], img[-8:], img[:, :8], img[:, -8:] = (255, 140, 0), (255, 140, 0), \
                (255, 140, 0), (255, 140, 0)
        frames.append(Image.fromarray(img))
    renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:],
                   duration=int(1000 * stride * dt_log), loop=0)
    return f"video: {path} ({len(frames)} frames, {stride * dt_log * 1e3:.0f} ms apart)"


def main(argv=None):
    a = parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cfg = SimConfig(log_every=10)
    sim = WalkingSim(cfg=cfg)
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
    summary["compile_s"] = timing["compile_s"]
    figure(log, a.push_tuple, a.out / "demo_walk.png", summary, a.vref)
    msg = "video skipped (--no-video)" if a.no_video else render_video(sim, log,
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
    print(f"wall time {summary['wall_s']:.0f} s (compile {timing['compile_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
