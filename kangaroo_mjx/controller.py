"""Walking controller: planner tick + DCM tracking + swing trajectory + WBC -> joint torques.

One pure tick at 1 kHz (``WalkingController.step``), jit/vmap-able, engine-agnostic: it takes
(qpos, qvel) and returns torques, so plain MuJoCo and MJX drive it alike.

Per tick:
  1. dynamics quantities (``robot.DynamicsModel``) and the measured DCM ``xi = x + b x_dot``;
  2. planner tick (``planner_jax.plan_tick``, baseline mode by default, or (f, r, theta));
  3. DCM tracking law -> commanded VRP;
  4. swing sole reference from the lift-off point to the planned footstep (``swing_reference``),
     re-targeted every tick as the plan changes;
  5. WBC (``wbc_jax.solve_wbc``) with the stance feet from the planner's phase.

Status of this first version (see the issue tracker): stance switches happen at the planned
time (the planner's own phase machine), not yet at measured touchdown; the lift-off point and
the stance foot are the planned ones, not yet re-measured at touchdown.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from flax import struct

from kangaroo_mjx import planner_jax as P
from kangaroo_mjx import wbc_jax as W
from kangaroo_mjx.frames import yaw_rotation_W
from kangaroo_mjx.planner_jax import check_range
from kangaroo_mjx.robot import DynamicsModel


@struct.dataclass
class ControllerConfig:
    """Static walking-controller settings (the planner and the WBC have their own configs)."""

    swing_apex_m: float = struct.field(pytree_node=False, default=0.06)
    com_height_ref_m: float = struct.field(pytree_node=False, default=0.829)

    def __post_init__(self):
        check_range("swing_apex_m", self.swing_apex_m, 0.0, 0.5, unit="m")
        check_range("com_height_ref_m", self.com_height_ref_m, 0.3, 1.5, unit="m")


@struct.dataclass
class ControllerState:
    """Attributes: planner: planner_jax.PlannerState; t_s: [] time since start [s]."""

    planner: P.PlannerState
    t_s: jax.Array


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
    h = 10 * s**3 - 15 * s**4 + 6 * s**5
    dh = (30 * s**2 - 60 * s**3 + 30 * s**4) / T_s
    ddh = (60 * s - 180 * s**2 + 120 * s**3) / T_s**2
    z = apex_m * 16 * s**2 * (1 - s) ** 2
    dz = apex_m * 16 * (2 * s * (1 - s) ** 2 - 2 * s**2 * (1 - s)) / T_s
    ddz = apex_m * 16 * (2 * (1 - s) ** 2 - 8 * s * (1 - s) + 2 * s**2) / T_s**2
    dp = p1_W - p0_W
    return (jnp.concatenate([p0_W + dp * h, z[None]]), jnp.concatenate([dp * dh, dz[None]]),
            jnp.concatenate([dp * ddh, ddz[None]]))


class WalkingController:
    """The model-based walking controller of the paper (its baseline, or RL-parametrised).

    Static model data (ids, effort limits, posture, configs) are resolved once here; ``init``
    and ``step`` are pure functions of their arguments.
    """

    def __init__(self, m: mujoco.MjModel, planner_cfg: P.PlannerConfig | None = None,
                 wbc_cfg: W.WBCConfig | None = None, cfg: ControllerConfig | None = None):
        self.dyn_model = DynamicsModel(m)
        self.info = self.dyn_model.info
        self.planner_cfg = planner_cfg or P.PlannerConfig(com_height_m=0.829)
        self.wbc_cfg = wbc_cfg or W.WBCConfig(com_height_m=self.planner_cfg.com_height_m)
        self.cfg = cfg or ControllerConfig()
        self.tau_max = jnp.asarray(m.actuator_ctrlrange[self.info.actuator_ids, 1])
        self.q_posture = jnp.asarray(m.key_qpos[self.info.stance_key_id][self.info.qpos_adr])

    def init(self, qpos, qvel, *, yaw_rad=0.0) -> ControllerState:
        """Start in double support on the measured feet; the right foot swings first."""
        dyn = self.dyn_model(qpos, qvel)
        ps = P.init_state(self.planner_cfg, dyn.p_sole_W[0, :2], dyn.p_sole_W[1, :2],
                          yaw_rad=yaw_rad, swing_left=False, dtype=qvel.dtype)
        return ControllerState(planner=ps, t_s=jnp.zeros((), qvel.dtype))

    def step(self, state: ControllerState, qpos, qvel, v_ref_W, *, f_hz=None, r_ss=None,
             theta_rad=0.0, adapt_timing: bool = True):
        """One 1 kHz tick.

        Args:
          state: controller state.
          qpos: [nq], qvel: [nv] measured state.
          v_ref_W: [2] reference walking velocity [m/s].
          f_hz, r_ss, theta_rad, adapt_timing: planner mode (see ``planner_jax.plan_tick``).

        Returns:
          (new ControllerState, tau [12] (actuator order of ``robot.RobotInfo``), info dict with
          the planner references ``refs``, the WBC output ``wbc``, the measured DCM ``xi_W``
          [3] and the contact mask ``in_contact`` [2]).
        """
        pcfg = self.planner_cfg
        dyn = self.dyn_model(qpos, qvel)
        b = pcfg.b_s
        xi = dyn.com_W + b * dyn.com_vel_W
        ps = state.planner
        ps_new, refs = P.plan_tick(pcfg, ps, xi[:2], v_ref_W, f_hz=f_hz, r_ss=r_ss,
                                   theta_rad=theta_rad, adapt_timing=adapt_timing)
        v_cmd = P.dcm_tracking_vrp(xi, refs.xi_ref_W, refs.v_ref_W, b, pcfg.K_xi)
        in_contact = jnp.where(ps.in_ss, jnp.stack([~ps.swing_left, ps.swing_left]),
                               jnp.array([True, True]))
        p, v, a = swing_reference(ps.p_trail_W, refs.footsteps_W[0], ps.t_phase_s,
                                  ps.t_phase_s + refs.T_rem_s, self.cfg.swing_apex_m)
        # the swing reference applies to whichever foot is out of contact
        tgt = W.WBCTargets(
            v_cmd_W=v_cmd, com_z_ref_m=jnp.asarray(self.cfg.com_height_ref_m, qvel.dtype),
            R_base_ref_W=yaw_rotation_W(ps.yaw_rad), in_contact=in_contact,
            p_swing_ref_W=jnp.stack([p, p]), v_swing_ref_W=jnp.stack([v, v]),
            a_swing_ref_W=jnp.stack([a, a]), q_posture=self.q_posture)
        out = W.solve_wbc(self.wbc_cfg, dyn, tgt, self.tau_max)
        new = ControllerState(planner=ps_new, t_s=state.t_s + pcfg.dt_s)
        return new, out.tau, dict(refs=refs, wbc=out, xi_W=xi, in_contact=in_contact)
