"""Figures of one simulated walk: footsteps, DCM and step timing.

``walk_figure`` draws the top view of the footsteps (landed before and after a push, the
adapted and nominal next footstep), the CoM and DCM paths and the push, the DCM planned
against measured over time, and T_rem nominal against adapted.
"""

from __future__ import annotations

import numpy as np

from kangaroo_mjx.evaluation.metrics import touchdowns


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def until_fall(log):
    """The samples of one robot's log before its fall (all of them without a fall): a fallen
    robot is frozen, and its later samples hold no motion to draw."""
    import jax

    fell = np.asarray(log.fell).astype(bool)
    if not fell.any():
        return log
    n = max(int(np.argmax(fell)), 1)
    return jax.tree.map(lambda x: np.asarray(x)[:n], log)


def walk_figure(log, push, path, *, title: str, vref_mps: float, foot_half_size_m,
                push_duration_s: float = 0.1):
    """Footsteps (top view), DCM planned against measured, and T_rem nominal against adapted.

    Args:
      log: one robot's ``TickLog`` (numpy arrays over time); drawn up to its fall.
      push: ``(force_N, dir_deg, t_onset_s)`` of the push drawn.
      path: PNG file to write.
      title: the figure's title.
      vref_mps: forward reference speed [m/s] (the DCM x panel shows ``x - v_ref t``).
      foot_half_size_m: (half length, half width) of a sole [m] (``robot.RobotInfo``).
      push_duration_s: the push's duration, shaded in the time plots [s].
    """
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    hl, hw = foot_half_size_m
    vref = vref_mps
    log = until_fall(log)
    t = np.asarray(log.t_s)
    f_n, d_deg, t_p = push
    fig = plt.figure(figsize=(11, 7.5))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.25, 1])
    ax = fig.add_subplot(gs[:, 0])
    p0 = np.asarray(log.p_stance_W)[0]
    steps = [(float(t[0]), p0)] + [(tk, p) for tk, _, p, _ in touchdowns(log)]
    for tk, p in steps:
        ax.add_patch(Rectangle((p[0] - hl, p[1] - hw), 2 * hl, 2 * hw, fill=False,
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
    # (a fixed gap in points under the axes, past the tick labels and the x label, whatever
    # the view's height)
    from matplotlib.transforms import offset_copy
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=2,
              bbox_transform=offset_copy(ax.transAxes, fig=fig, y=-36, units="points"))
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
        a.axvspan(t_p, t_p + push_duration_s, color="orange", alpha=0.35)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.96))  # room for the title
    # "tight": the legend below the top view stays on the page whatever the view's aspect
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
