"""Walking controller: planner tick + DCM tracking + swing trajectory + WBC -> joint torques.

One pure tick at 1 kHz (``WalkingController.step``), jit/vmap-able, engine-agnostic: it takes
(qpos, qvel) and returns torques, so plain MuJoCo and MJX drive it alike.

Per tick:
  1. dynamics quantities (``robot.DynamicsModel``) and the measured DCM ``xi = x + b x_dot``;
  2. mode: **baseline** (the paper's model-based method: nominal f, r, theta = 0, QP timing
     adaptation on) or **parametrised** (f, r, theta from outside, e.g. an RL policy at 50 Hz,
     with the paper's eta gating ``f = f_nom + eta f_hat``, ``r = r_nom + eta r_hat``, eta = 1
     only while the step strategy is active, i.e. the previous tick's ``xi_step != 0``; the QP
     timing term off);
  3. planner tick (``planner_jax.plan_tick`` with ``advance=False``);
  4. DCM tracking law -> commanded VRP;
  5. swing sole reference from the measured lift-off point to the planned footstep
     (``swing_reference``), re-targeted every tick as the plan and T_rem change;
  6. WBC (``wbc_jax.solve_wbc``) with the stance feet from the planner's phase;
  7. phase machine: SS -> DS at touchdown (the engine's foot-contact flags) or at the planned
     time if the foot has not touched down; DS -> SS at the planned time. The stance foot is
     re-measured at touchdown and the lift-off point at lift-off, so the plan follows the
     physics.

Configs: ``default_planner_config(info)`` and ``default_wbc_config(info)`` build the planner's
and the WBC's configs from the robot model's figures (``robot.RobotInfo``: CoM height, gravity,
timestep, sole size) and the project's walking gait; the controller uses them unless given
others. ``_tick_targets`` hands its results on as a ``TickTargets``, ``step`` returns a
``StepInfo``: typed pytrees, like every other stage.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from flax import struct

from kangaroo_mjx import planner_jax as P
from kangaroo_mjx import qp_jax, wbc_jax
from kangaroo_mjx.frames import yaw_rotation_W
from kangaroo_mjx.robot import DynamicsModel, DynamicsQuantities, RobotInfo
from kangaroo_mjx.validation import check_choice, check_range

# baseline: the paper's model-based timing, theta = 0; parametrised: the paper's RL mode (f, r,
# theta from StepParams, eta-gated; the QP's timing term off); parametrised_qp: as parametrised,
# with the QP's model-based timing adaptation kept on around the given f and r (not the paper's)
MODES = ("baseline", "parametrised", "parametrised_qp")
PARAMETRISED_MODES = ("parametrised", "parametrised_qp")

# the project's walking gait on top of the planner's defaults: each nominal step removes 30 % of
# the stance foot's lateral offset from the walking line (PlannerConfig.lateral_line_gain)
WALKING_GAIT = dict(lateral_line_gain=0.3)


def default_planner_config(info: RobotInfo, **overrides) -> P.PlannerConfig:
    """Planner config of the walking controller: the model's CoM height, gravity, timestep and
    sole size, the project's gait (``WALKING_GAIT``), then ``overrides`` (field names of
    ``planner_jax.PlannerConfig``)."""
    kw = dict(com_height_m=info.com_height_m, gravity_mps2=info.gravity_mps2,
              dt_s=info.timestep_s, foot_half_length_m=info.foot_half_length_m,
              foot_half_width_m=info.foot_half_width_m, **WALKING_GAIT)
    kw.update(overrides)
    return P.PlannerConfig(**kw)


def default_wbc_config(info: RobotInfo, **overrides) -> wbc_jax.WBCConfig:
    """WBC config with the model's sole size, CoM height and gravity, then ``overrides``
    (field names of ``wbc_jax.WBCConfig``)."""
    kw = dict(foot_half_length_m=info.foot_half_length_m,
              foot_half_width_m=info.foot_half_width_m, com_height_m=info.com_height_m,
              gravity_mps2=info.gravity_mps2)
    kw.update(overrides)
    return wbc_jax.WBCConfig(**kw)


@struct.dataclass
class ControllerConfig:
    """Static walking-controller settings (the planner and the WBC have their own configs).

    Attributes:
      swing_apex_m: swing-foot apex height above the floor [m].
      com_height_ref_m: CoM height held by the WBC [m]; None = the planner's ``com_height_m``.
      touchdown_min_frac: in single support, a swing-foot contact counts as touchdown only once
        this fraction of the planned single support has passed (so the lift-off contact of the
        first milliseconds is not taken for a touchdown).
      gate_theta: parametrised mode only: apply the region angle theta only while the step
        strategy is active (the eta of the paper's f, r gating applied to theta too). Off by
        default, as in the paper, where the policy itself keeps theta at 0 when it is not needed.
      swing_cross_lag: largest lag fraction of the swing foot's lateral motion behind its
        forward one (``crossing_lag``, ``swing_reference_lagged``), reached for a target at
        least ``swing_cross_ramp_m`` across ``swing_cross_clear_m``; 0 = the straight path.
      swing_cross_clear_m: a point whose lateral offset from the stance foot, toward the swing
        foot's side in the heading frame, is at least this counts as clear of the stance
        leg [m].
      swing_cross_ramp_m: the lag and the raised apex grow linearly over this much offset
        below ``swing_cross_clear_m`` [m].
      swing_pass_x_m: the swing foot crosses the stance foot's line only at least this far
        ahead of or behind it [m] (``swing_reference_around``, ``pass_plan``): a swing
        from one side of the stance foot to the other (a cross-over step, or the step back
        out of one), or from or to a point in line with it, first moves fore or aft to the
        pass point, then sideways, then to the target, blended with the path it would take
        otherwise by how much it passes (``pass_plan``'s weight). The sides and the band in line
        with the stance foot are those of ``swing_cross_clear_m`` and ``swing_cross_ramp_m``
        (``side_fractions``). None (the default): no such path. The ankle caps (capsules of
        0.035 m radius along a 0.16 m axis) of two feet side by side clear each other fore
        and aft beyond 0.23 m between the soles' centres.
      swing_pass_window: the fraction of the swing that each of the three motions of the
        path around (to the pass point, sideways, to the target) takes, in [0.2, 1]; 0.5
        finishes the first as the third starts, 1 is the straight path.
      swing_cross_apex_m: apex height [m] of a swing whose target or lift-off point is not
        clear of the stance leg (a cross-over step, or the step back out of one), blended
        from ``swing_apex_m`` by ``crossing_fraction`` of the less clear of the two, to lift
        the swing foot over the stance foot's ankle cap. None: ``swing_apex_m`` for every
        swing. (Measured in ``docs/benchmarks.md``, "Where the legs touch": it moved the first
        leg contact from the ankle caps to the shanks and thighs, not fewer contacts.)
      swing_speed_max_mps: None (the default): the swing reference is a function of the time
        since lift-off (``swing_reference``: from the lift-off point to the planned footstep
        over the planned swing time), so where the plan moves the footstep or shortens the
        swing late in the swing, the reference jumps and its speed grows as the remaining time
        shrinks. A value [m/s]: the horizontal reference is re-planned every tick from its own
        position, velocity and acceleration to the footstep over the remaining time
        (``swing_replan``, a quintic with zero velocity and acceleration at touchdown, kept in
        ``ControllerState.swing_ref_W``), so it stays continuous, and a footstep farther than
        a rest-to-rest quintic could reach at this peak speed in the remaining time is taken
        only as far as it could (the rest is left to the next step's plan). Not with
        ``swing_cross_lag`` or ``swing_pass_x_m``. (Measured in ``docs/benchmarks.md``,
        "What brings the legs together": at 2 m/s fewer leg contacts, more falls.)
      swing_reach_mps: None (the default): the step QP may end a single support any time
        after ``PlannerConfig.T_ss_min_s``, wherever the swing foot is. A value [m/s]: in
        single support the remaining time is at least what a rest-to-rest quintic at this
        peak speed needs from the measured swing sole to the last planned footstep,
        ``1.875 d / v`` (``planner_jax.plan_tick``'s ``T_rem_min_s``; at most up to
        ``T_ss_max_s``), so the plan does not cut a swing shorter than the foot can travel.
        (Measured there too: at 2 and 4 m/s more falls.)
      leg_clearance_m: the smallest gap [m] between the surfaces of a left-leg and a
        right-leg collision capsule that the WBC holds (``wbc_jax.WBCConfig.leg_clear_m``, its
        leg-clearance rows; the dynamics then carry the leg capsules). None (the default): no
        such rows, unless the WBC config given has them. A cross-over step then keeps the legs
        apart in the WBC, whatever the planner and the swing reference ask.
      leg_clearance_band_m: the gap [m] below which a pair's row is on
        (``wbc_jax.WBCConfig.leg_clear_act_m``), in (``leg_clearance_m``, 0.5]; needs
        ``leg_clearance_m``. None (the default): the WBC config's (0.05 m). A wider band
        starts braking a closing leg earlier: the barrier's critically damped approach stops a
        closing speed v within ``band - leg_clearance_m`` only for v below about
        sqrt(kp) (band - leg_clearance_m), 20 1/s times that distance with the WBC's kp.
        (Measured in ``docs/benchmarks.md``, "What ends the clone's training episodes": 0.10
        and 0.15 m left the contacts as they were; "What brings the legs together": the legs
        come in at 3 m/s and more.)
      matmul_precision: precision of the tick's float32 matrix products (dynamics quantities,
        planner, DCM tracking), one of ``qp_jax.MATMUL_PRECISIONS``. ``"highest"`` (the
        default) is full float32; ``"default"`` leaves it to the platform, which on recent
        NVIDIA GPUs is TF32 (a 10-bit mantissa). The WBC's own products follow
        ``WBCConfig.qp_matmul_precision``, the planner QP's are always ``"highest"``.
    """

    swing_apex_m: float = struct.field(pytree_node=False, default=0.06)
    com_height_ref_m: float | None = struct.field(pytree_node=False, default=None)
    touchdown_min_frac: float = struct.field(pytree_node=False, default=0.5)
    gate_theta: bool = struct.field(pytree_node=False, default=False)
    swing_cross_lag: float = struct.field(pytree_node=False, default=0.0)
    swing_cross_clear_m: float = struct.field(pytree_node=False, default=0.15)
    swing_cross_ramp_m: float = struct.field(pytree_node=False, default=0.05)
    swing_cross_apex_m: float | None = struct.field(pytree_node=False, default=None)
    swing_pass_x_m: float | None = struct.field(pytree_node=False, default=None)
    swing_pass_window: float = struct.field(pytree_node=False, default=0.5)
    swing_speed_max_mps: float | None = struct.field(pytree_node=False, default=None)
    swing_reach_mps: float | None = struct.field(pytree_node=False, default=None)
    leg_clearance_m: float | None = struct.field(pytree_node=False, default=None)
    leg_clearance_band_m: float | None = struct.field(pytree_node=False, default=None)
    matmul_precision: str = struct.field(pytree_node=False, default="highest")

    def __post_init__(self):
        check_range("swing_apex_m", self.swing_apex_m, 0.0, 0.5, unit="m")
        check_range("com_height_ref_m", self.com_height_ref_m, 0.3, 1.5, unit="m")
        check_range("touchdown_min_frac", self.touchdown_min_frac, 0.0, 1.0)
        check_range("swing_cross_lag", self.swing_cross_lag, 0.0, 0.6)
        check_range("swing_cross_clear_m", self.swing_cross_clear_m, -0.5, 0.5, unit="m")
        check_range("swing_cross_ramp_m", self.swing_cross_ramp_m, 1e-3, 0.5, unit="m")
        if self.swing_cross_apex_m is not None:
            check_range("swing_cross_apex_m", self.swing_cross_apex_m, 0.0, 0.5, unit="m")
        if self.swing_pass_x_m is not None:
            check_range("swing_pass_x_m", self.swing_pass_x_m, 0.0, 0.6, lo_open=True, unit="m")
        check_range("swing_pass_window", self.swing_pass_window, 0.2, 1.0)
        if self.swing_reach_mps is not None:
            check_range("swing_reach_mps", self.swing_reach_mps, 0.0, 20.0, lo_open=True,
                        unit="m/s")
        if self.swing_speed_max_mps is not None:
            check_range("swing_speed_max_mps", self.swing_speed_max_mps, 0.0, 20.0,
                        lo_open=True, unit="m/s")
            if self.swing_cross_lag > 0.0 or self.swing_pass_x_m is not None:
                raise ValueError("swing_speed_max_mps (the re-planned swing reference) does not "
                                 "combine with swing_cross_lag or swing_pass_x_m (paths of the "
                                 "lift-off based reference)")
        if self.leg_clearance_m is not None:
            check_range("leg_clearance_m", self.leg_clearance_m, 0.0, 0.2, unit="m")
        if self.leg_clearance_band_m is not None:
            if self.leg_clearance_m is None:
                raise ValueError("leg_clearance_band_m needs leg_clearance_m (the clearance "
                                 "whose rows the band switches on)")
            check_range("leg_clearance_band_m", self.leg_clearance_band_m,
                        self.leg_clearance_m, 0.5, lo_open=True, unit="m")
        qp_jax.check_matmul_precision("matmul_precision", self.matmul_precision)


@struct.dataclass
class ControllerState:
    """Attributes:
      planner: planner_jax.PlannerState.
      t_s: [] time since start [s].
      xi_step_W: [2] step part of the DCM error at the last tick [m] (drives the eta gating).
      n_touchdowns: [] int32 touchdowns detected from contacts.
      n_planned_switches: [] int32 SS -> DS switches at the planned time without contact.
      swing_ref_W: [3, 2] the re-planned horizontal swing reference of the last tick (position
        [m], velocity [m/s], acceleration [m/s^2]; ``ControllerConfig.swing_speed_max_mps``),
        set to the lift-off point at rest at every lift-off; None without it (no leaf, so
        the state, its banks and the training checkpoints keep their structure).
    """

    planner: P.PlannerState
    t_s: jax.Array
    xi_step_W: jax.Array
    n_touchdowns: jax.Array
    n_planned_switches: jax.Array
    swing_ref_W: jax.Array | None = None


@struct.dataclass
class StepParams:
    """Parametrised-mode inputs (the RL action): one value each, or a batch under vmap.

    Attributes:
      f_hz: [] step frequency [Hz] (applied as f_nom + eta (f - f_nom)).
      r_ss: [] single-support ratio (applied as r_nom + eta (r - r_nom)).
      theta_rad: [] region rotation about the stance foot [rad], in [-pi/2, pi/2].
    """

    f_hz: jax.Array
    r_ss: jax.Array
    theta_rad: jax.Array


def _quintic(s, T_s):
    """The rest-to-rest quintic ``h(s) = 10 s^3 - 15 s^4 + 6 s^5`` and its derivatives in time
    for ``s = t / T`` (``s`` clipped to [0, 1] by the caller)."""
    h = 10 * s**3 - 15 * s**4 + 6 * s**5
    dh = (30 * s**2 - 60 * s**3 + 30 * s**4) / T_s
    ddh = (60 * s - 180 * s**2 + 120 * s**3) / T_s**2
    return h, dh, ddh


def swing_reference(p0_W, p1_W, t_s, T_s, apex_m):
    """Swing sole position, velocity and acceleration from p0 to p1 over T.

    Horizontal: quintic ``s -> 10 s^3 - 15 s^4 + 6 s^5`` of ``s = t / T`` (zero velocity and
    acceleration at both ends); vertical: ``apex * 16 s^2 (1 - s)^2`` (apex at s = 1/2, zero
    height and velocity at both ends). ``T`` is treated as fixed within the tick.

    Args:
      p0_W, p1_W: [2] lift-off and target sole positions (horizontal) [m].
      t_s: [] time since lift-off [s].
      T_s: [] swing duration [s] (> 0).
      apex_m: apex height above the floor [m].

    Returns:
      (p_W [3], v_W [3], a_W [3]).
    """
    s = jnp.clip(t_s / T_s, 0.0, 1.0)
    h, dh, ddh = _quintic(s, T_s)
    z, dz, ddz = _apex_profile(s, T_s, apex_m)
    dp = p1_W - p0_W
    return (jnp.concatenate([p0_W + dp * h, z[None]]), jnp.concatenate([dp * dh, dz[None]]),
            jnp.concatenate([dp * ddh, ddz[None]]))


QUINTIC_PEAK_SPEED = 1.875  # peak speed of a rest-to-rest quintic over distance d and time T: d/T


def swing_replan(ref_W, p1_W, tau_s, dt_s, v_max_mps):
    """One tick of the re-planned horizontal swing reference.

    The quintic from the reference's own position, velocity and acceleration ``ref_W`` to
    the target at rest (zero velocity and acceleration) over the remaining time ``tau``,
    evaluated ``dt_s`` on. Re-planned every tick, it is continuous however the target and the
    remaining time change; with both fixed it is the rest-to-rest quintic of
    ``swing_reference``. A target farther from the reference's position than a rest-to-rest
    quintic reaches in ``tau`` at the peak speed ``v_max`` (``d = v_max tau / 1.875``) is
    moved toward the position to that distance; taken again from each tick's position, this
    lets the reference travel farther than one such quintic, and from rest its speed stays
    below ``v_max`` (tests/test_controller.py).

    Args:
      ref_W: [3, 2] position [m], velocity [m/s], acceleration [m/s^2] of the last tick.
      p1_W: [2] the target (the planned footstep) [m].
      tau_s: [] remaining swing time [s]; taken as at least ``dt_s``.
      dt_s: the tick [s].
      v_max_mps: the peak speed that bounds the target's distance [m/s].

    Returns:
      [3, 2] the reference at this tick (position, velocity, acceleration).
    """
    p0, v0, a0 = ref_W[0], ref_W[1], ref_W[2]
    T = jnp.maximum(tau_s, dt_s)
    d = p1_W - p0
    dist = jnp.sqrt(d @ d + jnp.finfo(d.dtype).tiny)
    d = d * jnp.minimum(1.0, v_max_mps * T / (QUINTIC_PEAK_SPEED * dist))
    # in s = t / T, with the velocity and acceleration scaled by T and T^2
    V, Acc = v0 * T, a0 * T**2
    c3 = (20.0 * d - 12.0 * V - 3.0 * Acc) / 2.0
    c4 = (-30.0 * d + 16.0 * V + 3.0 * Acc) / 2.0
    c5 = (12.0 * d - 6.0 * V - Acc) / 2.0
    s = jnp.asarray(dt_s, d.dtype) / T
    p = p0 + V * s + 0.5 * Acc * s**2 + c3 * s**3 + c4 * s**4 + c5 * s**5
    v = (V + Acc * s + 3.0 * c3 * s**2 + 4.0 * c4 * s**3 + 5.0 * c5 * s**4) / T
    a = (Acc + 6.0 * c3 * s + 12.0 * c4 * s**2 + 20.0 * c5 * s**3) / T**2
    return jnp.stack([p, v, a])


def _apex_profile(s, T_s, apex_m):
    z = apex_m * 16 * s**2 * (1 - s) ** 2
    dz = apex_m * 16 * (2 * s * (1 - s) ** 2 - 2 * s**2 * (1 - s)) / T_s
    ddz = apex_m * 16 * (2 * (1 - s) ** 2 - 8 * s * (1 - s) + 2 * s**2) / T_s**2
    return z, dz, ddz


def crossing_fraction(p_W, p_stance_W, swing_left, yaw_rad, clear_m, ramp_m):
    """[] in [0, 1]: how far the horizontal point ``p_W`` [2] lies toward or across the stance
    foot's line.

    ``y = sigma (p - p_stance) . e_y`` is the point's lateral offset from the stance foot in
    the heading frame toward the swing foot's own side (sigma = +1 for a left swing). The
    fraction is 0 for ``y >= clear_m`` (on the swing foot's side) and rises linearly to 1 at
    ``y <= clear_m - ramp_m`` (across), so a re-planned target that moves across the stance
    foot changes the reference continuously.
    """
    y = _toward_swing_side(p_W, p_stance_W, swing_left, yaw_rad)
    return jnp.clip((clear_m - y) / ramp_m, 0.0, 1.0)


def _toward_swing_side(p_W, p_stance_W, swing_left, yaw_rad):
    """[] lateral offset [m] of ``p_W`` [2] from the stance foot, heading frame, positive
    toward the swing foot's own side."""
    c, s = jnp.cos(yaw_rad), jnp.sin(yaw_rad)
    d = p_W - p_stance_W
    sigma = jnp.where(swing_left, 1.0, -1.0).astype(d.dtype)
    return sigma * (-s * d[0] + c * d[1])


def swing_apex(cfg: ControllerConfig, p0_W, p1_W, p_stance_W, swing_left, yaw_rad):
    """The swing foot's apex height [m]: ``cfg.swing_apex_m``, raised toward
    ``cfg.swing_cross_apex_m`` (if set) by the larger ``crossing_fraction`` of the lift-off
    point ``p0_W`` [2] and the target ``p1_W`` [2] (a Python float when it is not set)."""
    if cfg.swing_cross_apex_m is None:  # static: the default graph keeps a fixed apex
        return cfg.swing_apex_m
    w = jnp.maximum(*(crossing_fraction(p, p_stance_W, swing_left, yaw_rad,
                                        cfg.swing_cross_clear_m, cfg.swing_cross_ramp_m)
                      for p in (p0_W, p1_W)))
    return cfg.swing_apex_m + (cfg.swing_cross_apex_m - cfg.swing_apex_m) * w


def crossing_lag(p1_W, p_stance_W, swing_left, yaw_rad, lag_max, clear_m, ramp_m):
    """[] lag fraction of the lateral swing motion for a target at or across the stance foot:
    ``lag_max`` times the target's ``crossing_fraction`` (0 for a step on the swing foot's
    side, ``lag_max`` for a cross-over target)."""
    return lag_max * crossing_fraction(p1_W, p_stance_W, swing_left, yaw_rad, clear_m, ramp_m)


def swing_reference_lagged(p0_W, p1_W, t_s, T_s, apex_m, yaw_rad, lag):
    """``swing_reference`` with the lateral motion (heading frame) lagging the forward one.

    In the heading frame, the forward component runs the quintic over ``s / (1 - lag)`` (done at
    ``s = 1 - lag``), the lateral one over ``(s - lag) / (1 - lag)`` (starting at ``s = lag``),
    so a swing foot stepping across the stance foot passes it ahead (or behind) before it
    moves across; the vertical profile is unchanged. ``lag = 0`` is ``swing_reference``.
    ``T`` and ``lag`` are treated as fixed within the tick.

    Args:
      p0_W, p1_W: [2] lift-off and target sole positions (horizontal) [m].
      t_s: [] time since lift-off [s].
      T_s: [] swing duration [s] (> 0).
      apex_m: apex height above the floor [m].
      yaw_rad: [] heading [rad].
      lag: [] lag fraction in [0, 1).

    Returns:
      (p_W [3], v_W [3], a_W [3]).
    """
    s = jnp.clip(t_s / T_s, 0.0, 1.0)
    span = 1.0 - lag
    hx, dhx, ddhx = _quintic(jnp.clip(s / span, 0.0, 1.0), span * T_s)
    hy, dhy, ddhy = _quintic(jnp.clip((s - lag) / span, 0.0, 1.0), span * T_s)
    z, dz, ddz = _apex_profile(s, T_s, apex_m)
    c, sn = jnp.cos(yaw_rad), jnp.sin(yaw_rad)
    ex, ey = jnp.stack([c, sn]), jnp.stack([-sn, c])
    dp = p1_W - p0_W
    dx, dy = dp @ ex, dp @ ey
    p = p0_W + dx * hx * ex + dy * hy * ey
    v = dx * dhx * ex + dy * dhy * ey
    a = dx * ddhx * ex + dy * ddhy * ey
    return (jnp.concatenate([p, z[None]]), jnp.concatenate([v, dz[None]]),
            jnp.concatenate([a, ddz[None]]))


def side_fractions(p_W, p_stance_W, swing_left, yaw_rad, clear_m, ramp_m):
    """([], []) in [0, 1]: how clearly the horizontal point ``p_W`` [2] lies on the swing
    foot's own side of the stance foot, and on the far side.

    With ``y`` the point's lateral offset from the stance foot toward the swing foot's side
    (heading frame, as in ``crossing_fraction``): ``own = clip((y - clear_m + ramp_m) /
    ramp_m, 0, 1)`` (1 - ``crossing_fraction``) and ``far`` the same of ``-y``. Both are 0 in
    the band ``|y| <= clear_m - ramp_m`` about the stance foot's line, where a foot lies in
    line with the stance foot, ahead of or behind it.
    """
    y = _toward_swing_side(p_W, p_stance_W, swing_left, yaw_rad)
    lo = clear_m - ramp_m
    return jnp.clip((y - lo) / ramp_m, 0.0, 1.0), jnp.clip((-y - lo) / ramp_m, 0.0, 1.0)


def pass_plan(p0_W, p1_W, p_stance_W, swing_left, yaw_rad, pass_x_m, clear_m, ramp_m):
    """(x_pass [], weight []): where and how much a swing from ``p0_W`` [2] to ``p1_W`` [2]
    passes the stance foot's line (heading frame; ``side_fractions`` of both points).

    ``weight = 1 - max(own0 own1, far0 far1)`` in [0, 1]: 0 when both points lie clearly on
    one side, 1 for a step from one side to the other or from or to a point in line with the
    stance foot. ``x_pass`` [m] is the pass point's forward offset from the stance foot: from
    a lift-off point clearly on one side the swing passes on the target's side fore or aft (it
    moves there along its side first); from one in line with the stance foot, on the lift-off
    point's side (it moves out sideways first). Each at least ``pass_x_m`` from the stance
    foot: ``sign(x) max(|x|, pass_x_m)`` with x the target's or the lift-off point's forward
    offset (``sign(0) = +1``), blended by how clearly the lift-off point lies on a side (the
    larger of its two fractions).
    """
    (o0, f0), (o1, f1) = (side_fractions(p, p_stance_W, swing_left, yaw_rad, clear_m, ramp_m)
                          for p in (p0_W, p1_W))
    ex = jnp.stack([jnp.cos(yaw_rad), jnp.sin(yaw_rad)])
    x0, x1 = ((p - p_stance_W) @ ex for p in (p0_W, p1_W))
    w0 = jnp.maximum(o0, f0)
    at_target, at_lift_off = (jnp.where(x >= 0.0, 1.0, -1.0) * jnp.maximum(jnp.abs(x), pass_x_m)
                              for x in (x1, x0))
    return (w0 * at_target + (1.0 - w0) * at_lift_off,
            1.0 - jnp.maximum(o0 * o1, f0 * f1))


def swing_reference_around(p0_W, p1_W, t_s, T_s, apex_m, yaw_rad, x_pass_m, p_stance_W,
                           window):
    """A swing that passes the stance foot at a chosen forward offset (heading frame).

    With ``X`` the forward and ``Y`` the lateral coordinate (heading frame, any origin) and
    ``Xp`` the pass point (``x_pass_m`` ahead of the stance foot), three rest-to-rest quintics
    of ``window`` of the swing each, starting at ``s = 0``, ``(1 - window) / 2`` and
    ``1 - window``:

        X(s) = X0 + (Xp - X0) h(s / w) + (X1 - Xp) h((s - 1 + w) / w)
        Y(s) = Y0 + (Y1 - Y0) h((s - (1 - w) / 2) / w)

    so with ``w = 0.5`` the foot is at ``Xp`` when half its sideways motion is done (and
    within 1.2 % of the way to or from it while the middle 40 % of that motion happens);
    ``w = 1`` is ``swing_reference``. The vertical profile is ``swing_reference``'s; ``T``,
    ``x_pass_m`` and ``window`` are treated as fixed within the tick.

    Args:
      p0_W, p1_W: [2] lift-off and target sole positions (horizontal) [m].
      t_s: [] time since lift-off [s].
      T_s: [] swing duration [s] (> 0).
      apex_m: apex height above the floor [m].
      yaw_rad: [] heading [rad].
      x_pass_m: [] the pass point's forward offset from the stance foot [m].
      p_stance_W: [2] stance sole position [m].
      window: fraction of the swing each motion takes, in (0, 1].

    Returns:
      (p_W [3], v_W [3], a_W [3]).
    """
    s = jnp.clip(t_s / T_s, 0.0, 1.0)
    w = window
    Tw = w * T_s
    ha, dha, ddha = _quintic(jnp.clip(s / w, 0.0, 1.0), Tw)
    hb, dhb, ddhb = _quintic(jnp.clip((s - (1.0 - w) / 2) / w, 0.0, 1.0), Tw)
    hc, dhc, ddhc = _quintic(jnp.clip((s - 1.0 + w) / w, 0.0, 1.0), Tw)
    z, dz, ddz = _apex_profile(s, T_s, apex_m)
    c, sn = jnp.cos(yaw_rad), jnp.sin(yaw_rad)
    ex, ey = jnp.stack([c, sn]), jnp.stack([-sn, c])
    x0, x1, xs = (p @ ex for p in (p0_W, p1_W, p_stance_W))
    xp = xs + x_pass_m
    dy = (p1_W - p0_W) @ ey
    ua, uc = xp - x0, x1 - xp
    p = p0_W + (ua * ha + uc * hc) * ex + dy * hb * ey
    v = (ua * dha + uc * dhc) * ex + dy * dhb * ey
    a = (ua * ddha + uc * ddhc) * ex + dy * ddhb * ey
    return (jnp.concatenate([p, z[None]]), jnp.concatenate([v, dz[None]]),
            jnp.concatenate([a, ddz[None]]))


@struct.dataclass
class TickTargets:
    """What one tick computes before the WBC solve (``WalkingController._tick_targets``).

    Attributes:
      dyn: robot.DynamicsQuantities of the measured state.
      tgt: wbc_jax.WBCTargets.
      refs: planner_jax.PlanRefs of the planner tick.
      planner: planner_jax.PlannerState after the tick, before the phase advances.
      xi_W: [3] measured DCM [m].
      swing_ref_W: [3, 2] the re-planned horizontal swing reference of this tick (the last
        tick's in double support); None where it is off.
      f_hz, r_ss, theta_rad, eta: [] the applied step parameters [Hz, -, rad, -].
    """

    dyn: DynamicsQuantities
    tgt: wbc_jax.WBCTargets
    refs: P.PlanRefs
    planner: P.PlannerState
    xi_W: jax.Array
    swing_ref_W: jax.Array | None
    f_hz: jax.Array
    r_ss: jax.Array
    theta_rad: jax.Array
    eta: jax.Array


@struct.dataclass
class StepInfo:
    """What ``WalkingController.step`` reports of one tick.

    Attributes:
      refs: planner_jax.PlanRefs.
      wbc: wbc_jax.WBCOutput.
      xi_W: [3] measured DCM [m].
      in_contact: [2] bool stance mask (left, right) the WBC used.
      p_sole_W: [2, 3] measured soles [m].
      f_hz, r_ss, theta_rad, eta: [] the applied step parameters [Hz, -, rad, -].
      touchdown: [] bool an SS -> DS switch happened this tick; liftoff: [] a DS -> SS one.
    """

    refs: P.PlanRefs
    wbc: wbc_jax.WBCOutput
    xi_W: jax.Array
    in_contact: jax.Array
    p_sole_W: jax.Array
    f_hz: jax.Array
    r_ss: jax.Array
    theta_rad: jax.Array
    eta: jax.Array
    touchdown: jax.Array
    liftoff: jax.Array


class WalkingController:
    """The model-based walking controller of the paper (its baseline, or parametrised).

    Static model data (ids, effort limits, posture, configs) are resolved once here; ``init``
    and ``step`` are pure functions of their arguments.
    """

    def __init__(self, m: mujoco.MjModel, planner_cfg: P.PlannerConfig | None = None,
                 wbc_cfg: wbc_jax.WBCConfig | None = None, cfg: ControllerConfig | None = None):
        self.cfg = cfg or ControllerConfig()
        clear = self.cfg.leg_clearance_m
        given = None if wbc_cfg is None else wbc_cfg.leg_clear_m
        if clear is not None and given not in (None, clear):
            raise ValueError(f"ControllerConfig.leg_clearance_m={clear} and the WBC config's "
                             f"leg_clear_m={given} disagree")
        self.dyn_model = DynamicsModel(m, leg_capsules=clear is not None or given is not None)
        self.info = self.dyn_model.info
        self.planner_cfg = planner_cfg or default_planner_config(self.info)
        self.wbc_cfg = wbc_cfg or default_wbc_config(
            self.info, com_height_m=self.planner_cfg.com_height_m)
        band = self.cfg.leg_clearance_band_m
        if (band is not None and given is not None and wbc_cfg.leg_clear_act_m != band):
            raise ValueError(f"ControllerConfig.leg_clearance_band_m={band} and the WBC config's "
                             f"leg_clear_act_m={wbc_cfg.leg_clear_act_m} disagree")
        if clear is not None:
            self.wbc_cfg = self.wbc_cfg.replace(leg_clear_m=clear)
        if band is not None:
            self.wbc_cfg = self.wbc_cfg.replace(leg_clear_act_m=band)
        self.com_height_ref_m = (self.planner_cfg.com_height_m if self.cfg.com_height_ref_m
                                 is None else self.cfg.com_height_ref_m)
        self.tau_max = jnp.asarray(self.info.tau_max)
        self.q_posture = jnp.asarray(self.info.q_posture)

    def init(self, qpos, qvel, *, yaw_rad=0.0) -> ControllerState:
        """Start in double support on the measured feet; the right foot swings first."""
        dyn = self.dyn_model(qpos, qvel)
        ps = P.init_state(self.planner_cfg, dyn.p_sole_W[0, :2], dyn.p_sole_W[1, :2],
                          yaw_rad=yaw_rad, swing_left=False, dtype=qvel.dtype)
        z = jnp.zeros((), jnp.int32)
        return ControllerState(planner=ps, t_s=jnp.zeros((), qvel.dtype),
                               xi_step_W=jnp.zeros(2, qvel.dtype), n_touchdowns=z,
                               n_planned_switches=z,
                               swing_ref_W=None if self.cfg.swing_speed_max_mps is None else
                               jnp.zeros((3, 2), qvel.dtype).at[0].set(dyn.p_sole_W[1, :2]))

    def wbc_targets(self, state: ControllerState, qpos, qvel, v_ref_W, *,
                    mode: str = "baseline", params: StepParams | None = None):
        """The WBC's inputs at this tick, as ``step`` computes them (no state change).

        For timing or checking the WBC on its own (``experiments/bench_ctl_parts.py``).

        Args:
          state, qpos, qvel, v_ref_W, mode, params: as for ``step``.

        Returns:
          (robot.DynamicsQuantities, wbc_jax.WBCTargets).
        """
        with jax.default_matmul_precision(self.cfg.matmul_precision):
            tk = self._tick_targets(state, qpos, qvel, v_ref_W, mode, params)
        return tk.dyn, tk.tgt

    def _step_parameters(self, state: ControllerState, mode: str, params, dtype):
        """(f_hz, r_ss, theta_rad, eta) of this tick: nominal and theta = 0 (baseline), or the
        eta-gated ``params`` (the parametrised modes)."""
        check_choice("mode", mode, MODES)
        pcfg = self.planner_cfg
        if mode == "baseline":
            return (jnp.asarray(pcfg.f_nom_hz, dtype), jnp.asarray(pcfg.r_ss_nom, dtype),
                    jnp.zeros((), dtype), jnp.zeros((), dtype))
        if params is None:
            raise ValueError(f"mode={mode!r} needs params (StepParams)")
        f, r, eta = P.gate_timing(pcfg, jnp.asarray(params.f_hz, dtype) - pcfg.f_nom_hz,
                                  jnp.asarray(params.r_ss, dtype) - pcfg.r_ss_nom,
                                  state.xi_step_W)
        theta = jnp.asarray(params.theta_rad, dtype)
        if self.cfg.gate_theta:
            theta = eta * theta
        return f, r, theta, eta

    def _tick_targets(self, state, qpos, qvel, v_ref_W, mode, params) -> TickTargets:
        """Dynamics, step parameters, planner tick and WBC targets of one tick."""
        pcfg = self.planner_cfg
        dtype = qvel.dtype
        f, r, theta, eta = self._step_parameters(state, mode, params, dtype)
        dyn = self.dyn_model(qpos, qvel)
        b = pcfg.b_s
        xi = dyn.com_W + b * dyn.com_vel_W
        ps = state.planner
        cc = self.cfg
        T_rem_min = None
        if cc.swing_reach_mps is not None:  # static: the default graph has no such bound
            p_sw = jnp.where(ps.swing_left, dyn.p_sole_W[0, :2], dyn.p_sole_W[1, :2])
            d = ps.footsteps_W[0] - p_sw
            T_rem_min = QUINTIC_PEAK_SPEED * jnp.sqrt(d @ d) / cc.swing_reach_mps
        ps_new, refs = P.plan_tick(pcfg, ps, xi[:2], v_ref_W, f_hz=f, r_ss=r, theta_rad=theta,
                                   adapt_timing=(mode != "parametrised"), advance=False,
                                   T_rem_min_s=T_rem_min)
        v_cmd = P.dcm_tracking_vrp(xi, refs.xi_ref_W, refs.v_ref_W, b, pcfg.K_xi)
        in_contact = jnp.where(ps.in_ss, jnp.stack([~ps.swing_left, ps.swing_left]),
                               jnp.array([True, True]))
        T_swing = ps.t_phase_s + refs.T_rem_s
        apex = swing_apex(cc, ps.p_trail_W, refs.footsteps_W[0], ps.p_stance_W, ps.swing_left,
                          ps.yaw_rad)
        p, v, a = swing_reference(ps.p_trail_W, refs.footsteps_W[0], ps.t_phase_s, T_swing,
                                  apex)
        if cc.swing_cross_lag > 0.0:  # static: the default graph stays the straight one
            lag = crossing_lag(refs.footsteps_W[0], ps.p_stance_W, ps.swing_left, ps.yaw_rad,
                               cc.swing_cross_lag, cc.swing_cross_clear_m,
                               cc.swing_cross_ramp_m)
            lagged = swing_reference_lagged(ps.p_trail_W, refs.footsteps_W[0], ps.t_phase_s,
                                            T_swing, apex, ps.yaw_rad, lag)
            p, v, a = (jnp.where(lag > 0.0, y, x) for x, y in zip((p, v, a), lagged,
                                                                    strict=True))
        if cc.swing_pass_x_m is not None:  # static: the default graph has no path around
            args = (ps.p_trail_W, refs.footsteps_W[0], ps.p_stance_W, ps.swing_left, ps.yaw_rad)
            x_pass, wp = pass_plan(*args, cc.swing_pass_x_m, cc.swing_cross_clear_m,
                                   cc.swing_cross_ramp_m)
            around = swing_reference_around(ps.p_trail_W, refs.footsteps_W[0], ps.t_phase_s,
                                            T_swing, apex, ps.yaw_rad, x_pass, ps.p_stance_W,
                                            cc.swing_pass_window)
            p, v, a = (x + wp * (y - x) for x, y in zip((p, v, a), around, strict=True))
        swing_ref = state.swing_ref_W
        if cc.swing_speed_max_mps is not None:  # static: the default graph has no re-planning
            new_ref = swing_replan(state.swing_ref_W, refs.footsteps_W[0], refs.T_rem_s,
                                   pcfg.dt_s, cc.swing_speed_max_mps)
            swing_ref = jnp.where(ps.in_ss, new_ref, state.swing_ref_W)
            p = jnp.concatenate([swing_ref[0], p[2:]])
            v = jnp.concatenate([swing_ref[1], v[2:]])
            a = jnp.concatenate([swing_ref[2], a[2:]])
        # the swing reference applies to whichever foot is out of contact
        tgt = wbc_jax.WBCTargets(
            v_cmd_W=v_cmd, com_z_ref_m=jnp.asarray(self.com_height_ref_m, dtype),
            R_base_ref_W=yaw_rotation_W(ps.yaw_rad), in_contact=in_contact,
            p_swing_ref_W=jnp.stack([p, p]), v_swing_ref_W=jnp.stack([v, v]),
            a_swing_ref_W=jnp.stack([a, a]), q_posture=self.q_posture)
        return TickTargets(dyn=dyn, tgt=tgt, refs=refs, planner=ps_new, xi_W=xi,
                           swing_ref_W=swing_ref, f_hz=f, r_ss=r, theta_rad=theta, eta=eta)

    def step(self, state: ControllerState, qpos, qvel, v_ref_W, foot_contact=None, *,
             mode: str = "baseline", params: StepParams | None = None):
        """One 1 kHz tick.

        Phase machine: the planner's own (``plan_tick`` with ``advance=False``), with these
        events, all masks: SS -> DS at touchdown (the swing foot in contact after
        ``touchdown_min_frac`` of the single support) or, failing that, at the planned time;
        DS -> SS at the planned time. At SS -> DS the new stance foot is the *measured* sole
        position of the landed foot; at DS -> SS the lift-off point is the measured trailing
        sole.

        Args:
          state: controller state.
          qpos: [nq], qvel: [nv] measured state.
          v_ref_W: [2] reference walking velocity [m/s].
          foot_contact: [2] bool (left, right) sole in contact with the floor, from the engine;
            None = no touchdown detection (switches at the planned time only).
          mode: static, ``"baseline"`` (model-based timing adaptation, theta = 0),
            ``"parametrised"`` (f, r, theta from ``params``, eta-gated; QP timing term off: the
            paper's RL mode) or ``"parametrised_qp"`` (the same with the QP's timing
            adaptation kept on, around the eta-gated f and r).
          params: StepParams, required in the parametrised modes.

        Returns:
          (new ControllerState, tau [12] (actuator order of ``robot.RobotInfo``), StepInfo).

        Raises:
          ValueError: for an unknown mode, or parametrised mode without params.
        """
        with jax.default_matmul_precision(self.cfg.matmul_precision):
            return self._step(state, qpos, qvel, v_ref_W, foot_contact, mode, params)

    def _step(self, state, qpos, qvel, v_ref_W, foot_contact, mode, params):
        pcfg = self.planner_cfg
        tk = self._tick_targets(state, qpos, qvel, v_ref_W, mode, params)
        ps, refs = state.planner, tk.refs
        out = wbc_jax.solve_wbc(self.wbc_cfg, tk.dyn, tk.tgt, self.tau_max)

        # ---- phase machine: switch at touchdown (measured) or at the planned time
        p_sole = tk.dyn.p_sole_W[:, :2]
        p_swing = jnp.where(ps.swing_left, p_sole[0], p_sole[1])
        touchdown = self._touchdown(ps, refs, foot_contact)
        ps_next, switch = P.advance_phase(pcfg, ps, tk.planner, refs, v_ref_W, tk.f_hz, tk.r_ss,
                                          p_swing, touchdown=touchdown, p_liftoff_W=p_swing)
        liftoff = switch & ~ps.in_ss
        land = switch & ps.in_ss
        # the re-planned swing reference starts at rest at the lift-off point (the planner's
        # measured trailing sole)
        swing_ref = tk.swing_ref_W
        if swing_ref is not None:
            rest = jnp.zeros_like(swing_ref).at[0].set(ps_next.p_trail_W)
            swing_ref = jnp.where(liftoff, rest, swing_ref)
        new = ControllerState(
            planner=ps_next, t_s=state.t_s + pcfg.dt_s, xi_step_W=refs.xi_step_W,
            n_touchdowns=state.n_touchdowns + (land & touchdown).astype(jnp.int32),
            n_planned_switches=state.n_planned_switches + (land & ~touchdown).astype(jnp.int32),
            swing_ref_W=swing_ref)
        info = StepInfo(refs=refs, wbc=out, xi_W=tk.xi_W, in_contact=tk.tgt.in_contact,
                        p_sole_W=tk.dyn.p_sole_W, f_hz=tk.f_hz, r_ss=tk.r_ss,
                        theta_rad=tk.theta_rad, eta=tk.eta, touchdown=land, liftoff=liftoff)
        return new, out.tau, info

    def _touchdown(self, ps: P.PlannerState, refs: P.PlanRefs, foot_contact):
        """[] bool: in single support, the swing foot in contact after ``touchdown_min_frac`` of
        the planned single support (False without contact flags)."""
        if foot_contact is None:
            return jnp.zeros((), bool)
        fc = jnp.asarray(foot_contact, bool)
        swing_in_contact = jnp.where(ps.swing_left, fc[0], fc[1])
        T_ss_planned = ps.t_phase_s + refs.T_rem_s
        return (ps.in_ss & swing_in_contact
                & (ps.t_phase_s >= self.cfg.touchdown_min_frac * T_ss_planned))
