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
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.frames import yaw_rotation_W
from kangaroo_mjx.robot import DynamicsModel, DynamicsQuantities, RobotInfo
from kangaroo_mjx.swing import swing_reference, swing_replan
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
      swing_replan: the horizontal swing reference re-planned every tick from the measured
        swing foot (``swing.swing_replan``) instead of a quintic from the lift-off point over
        the planned swing time (``swing.swing_reference``).
      swing_acc_max_mps2: the re-planned reference's acceleration cap [m/s^2].
    """

    swing_apex_m: float = struct.field(pytree_node=False, default=0.06)
    com_height_ref_m: float | None = struct.field(pytree_node=False, default=None)
    touchdown_min_frac: float = struct.field(pytree_node=False, default=0.5)
    swing_replan: bool = struct.field(pytree_node=False, default=False)
    swing_acc_max_mps2: float = struct.field(pytree_node=False, default=60.0)

    def __post_init__(self):
        check_range("swing_apex_m", self.swing_apex_m, 0.0, 0.5, unit="m")
        if self.com_height_ref_m is not None:
            check_range("com_height_ref_m", self.com_height_ref_m, 0.3, 1.5, unit="m")
        check_range("touchdown_min_frac", self.touchdown_min_frac, 0.0, 1.0)
        if not isinstance(self.swing_replan, bool):
            raise ValueError(f"swing_replan must be a bool, got {self.swing_replan!r}")
        check_range("swing_acc_max_mps2", self.swing_acc_max_mps2, 0.0, 1e4, lo_open=True,
                    unit="m/s^2")


@struct.dataclass
class ControllerState:
    """Attributes:
      planner: planner_jax.PlannerState.
      t_s: [] time since start [s].
      xi_step_W: [2] step part of the DCM error at the last tick [m] (drives the eta gating).
      n_touchdowns: [] int32 touchdowns detected from contacts.
      n_planned_switches: [] int32 SS -> DS switches at the planned time without contact.
      swing_acc_W: [2] the last tick's horizontal swing reference acceleration [m/s^2] (the
        re-planned swing starts from it; zero at lift-off).
    """

    planner: P.PlannerState
    t_s: jax.Array
    xi_step_W: jax.Array
    n_touchdowns: jax.Array
    n_planned_switches: jax.Array
    swing_acc_W: jax.Array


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


@struct.dataclass
class StepSchedule:
    """Step parameters held over a time window, the nominal ones (f_nom, r_nom, theta = 0)
    outside it: one value each, or a batch under vmap.

    Attributes:
      f_hz, r_ss, theta_rad: [] the parameters inside the window [Hz, -, rad] (eta-gated as
        ``StepParams``).
      t_start_s, t_end_s: [] the window [t_start, t_end) on the controller's clock [s].
    """

    f_hz: jax.Array
    r_ss: jax.Array
    theta_rad: jax.Array
    t_start_s: jax.Array
    t_end_s: jax.Array

    def at(self, t_s, cfg: P.PlannerConfig) -> StepParams:
        """The ``StepParams`` in effect at time ``t_s`` [s]."""
        on = (t_s >= self.t_start_s - 1e-9) & (t_s < self.t_end_s - 1e-9)
        return StepParams(f_hz=jnp.where(on, self.f_hz, cfg.f_nom_hz),
                          r_ss=jnp.where(on, self.r_ss, cfg.r_ss_nom),
                          theta_rad=jnp.where(on, self.theta_rad, 0.0))


@struct.dataclass
class TickTargets:
    """What one tick computes before the WBC solve (``WalkingController._tick_targets``).

    Attributes:
      dyn: robot.DynamicsQuantities of the measured state.
      tgt: wbc_jax.WBCTargets.
      refs: planner_jax.PlanRefs of the planner tick.
      planner: planner_jax.PlannerState after the tick, before the phase advances.
      xi_W: [3] measured DCM [m].
      f_hz, r_ss, theta_rad, eta: [] the applied step parameters [Hz, -, rad, -].
    """

    dyn: DynamicsQuantities
    tgt: wbc_jax.WBCTargets
    refs: P.PlanRefs
    planner: P.PlannerState
    xi_W: jax.Array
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
    and ``step`` are pure functions of their arguments. Every tick's float32 matrix products
    run at full precision (``jax.default_matmul_precision("highest")``: XLA:GPU's default TF32
    products broke the walking, docs/benchmarks.md).

    Args:
      m: the MuJoCo model.
      planner_cfg: planner configuration (default: ``default_planner_config`` of the model).
      wbc_cfg: WBC configuration (default: ``default_wbc_config`` of the model, with the
        planner's CoM height); its ``leg_clear_m`` decides whether the dynamics carry the leg
        capsules.
      cfg: ControllerConfig.
    """

    def __init__(self, m: mujoco.MjModel, planner_cfg: P.PlannerConfig | None = None,
                 wbc_cfg: wbc_jax.WBCConfig | None = None, cfg: ControllerConfig | None = None):
        self.cfg = cfg or ControllerConfig()
        info = RobotInfo.from_model(m)
        self.planner_cfg = planner_cfg or default_planner_config(info)
        self.wbc_cfg = wbc_cfg or default_wbc_config(info,
                                                     com_height_m=self.planner_cfg.com_height_m)
        self.dyn_model = DynamicsModel(m, leg_capsules=self.wbc_cfg.leg_clear_m is not None)
        self.info = self.dyn_model.info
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
                               n_planned_switches=z, swing_acc_W=jnp.zeros(2, qvel.dtype))

    def wbc_targets(self, state: ControllerState, qpos, qvel, v_ref_W, *,
                    mode: str = "baseline", params: StepParams | None = None):
        """The WBC's inputs at this tick, as ``step`` computes them (no state change), for
        timing or checking the WBC on its own.

        Args:
          state, qpos, qvel, v_ref_W, mode, params: as for ``step``.

        Returns:
          (robot.DynamicsQuantities, wbc_jax.WBCTargets).
        """
        with jax.default_matmul_precision("highest"):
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
            raise ValueError(f"mode={mode!r} needs params (StepParams or StepSchedule)")
        if isinstance(params, StepSchedule):  # static: the type, not a traced value
            params = params.at(state.t_s, pcfg)
        f, r, eta = P.gate_timing(pcfg, jnp.asarray(params.f_hz, dtype) - pcfg.f_nom_hz,
                                  jnp.asarray(params.r_ss, dtype) - pcfg.r_ss_nom,
                                  state.xi_step_W)
        return f, r, jnp.asarray(params.theta_rad, dtype), eta

    def _tick_targets(self, state, qpos, qvel, v_ref_W, mode, params, dyn=None
                      ) -> TickTargets:
        """Dynamics (``dyn``, or computed from qpos and qvel), step parameters, planner tick
        and WBC targets of one tick."""
        pcfg = self.planner_cfg
        dtype = qvel.dtype
        f, r, theta, eta = self._step_parameters(state, mode, params, dtype)
        dyn = self.dyn_model(qpos, qvel) if dyn is None else dyn
        b = pcfg.b_s
        xi = dyn.com_W + b * dyn.com_vel_W
        ps = state.planner
        ps_new, refs = P.plan_tick(pcfg, ps, xi[:2], v_ref_W, f_hz=f, r_ss=r, theta_rad=theta,
                                   adapt_timing=(mode != "parametrised"), advance=False)
        v_cmd = P.dcm_tracking_vrp(xi, refs.xi_ref_W, refs.v_ref_W, b, pcfg.K_xi)
        in_contact = jnp.where(ps.in_ss, jnp.stack([~ps.swing_left, ps.swing_left]),
                               jnp.array([True, True]))
        p, v, a = swing_reference(ps.p_trail_W, refs.footsteps_W[0], ps.t_phase_s,
                                  ps.t_phase_s + refs.T_rem_s, self.cfg.swing_apex_m)
        if self.cfg.swing_replan:  # static: the horizontal part from the measured swing foot
            sw = jnp.where(ps.swing_left, 0, 1)
            ph, vh, ah = swing_replan(dyn.p_sole_W[sw, :2], dyn.v_sole_W[sw, :2],
                                      state.swing_acc_W, refs.footsteps_W[0], refs.T_rem_s,
                                      pcfg.dt_s, self.cfg.swing_acc_max_mps2)
            p, v, a = (jnp.concatenate([x, y[2:]]) for x, y in ((ph, p), (vh, v), (ah, a)))
        # the swing reference applies to whichever foot is out of contact
        tgt = wbc_jax.WBCTargets(
            v_cmd_W=v_cmd, com_z_ref_m=jnp.asarray(self.com_height_ref_m, dtype),
            R_base_ref_W=yaw_rotation_W(ps.yaw_rad), in_contact=in_contact,
            p_swing_ref_W=jnp.stack([p, p]), v_swing_ref_W=jnp.stack([v, v]),
            a_swing_ref_W=jnp.stack([a, a]), q_posture=self.q_posture)
        return TickTargets(dyn=dyn, tgt=tgt, refs=refs, planner=ps_new, xi_W=xi, f_hz=f,
                           r_ss=r, theta_rad=theta, eta=eta)

    def step(self, state: ControllerState, qpos, qvel, v_ref_W, foot_contact=None, *,
             mode: str = "baseline", params: StepParams | None = None,
             dyn: DynamicsQuantities | None = None):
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
          params: StepParams, or a StepSchedule (parameters held over a time window),
            required in the parametrised modes.
          dyn: the dynamics quantities at (qpos, qvel), where the caller has them already
            (``robot.DynamicsModel.from_forward_data`` of the physics step's own forward
            stages); None = computed here by ``self.dyn_model``.

        Returns:
          (new ControllerState, tau [12] (actuator order of ``robot.RobotInfo``), StepInfo).

        Raises:
          ValueError: for an unknown mode, or parametrised mode without params.
        """
        with jax.default_matmul_precision("highest"):
            return self._step(state, qpos, qvel, v_ref_W, foot_contact, mode, params, dyn)

    def _step(self, state, qpos, qvel, v_ref_W, foot_contact, mode, params, dyn):
        pcfg = self.planner_cfg
        tk = self._tick_targets(state, qpos, qvel, v_ref_W, mode, params, dyn)
        ps, refs = state.planner, tk.refs
        out = wbc_jax.solve_wbc(self.wbc_cfg, tk.dyn, tk.tgt, self.tau_max)

        # ---- phase machine: switch at touchdown (measured) or at the planned time
        p_sole = tk.dyn.p_sole_W[:, :2]
        p_swing = jnp.where(ps.swing_left, p_sole[0], p_sole[1])
        touchdown = self._touchdown(ps, refs, foot_contact)
        ps_next, switch = P.advance_phase(pcfg, ps, tk.planner, refs, v_ref_W, tk.f_hz, tk.r_ss,
                                          p_swing, touchdown=touchdown, p_liftoff_W=p_swing)
        land = switch & ps.in_ss
        # the swing's acceleration carries over within a single support, from rest at lift-off
        swing_acc = jnp.where(ps.in_ss & ~switch, tk.tgt.a_swing_ref_W[0, :2], 0.0)
        new = ControllerState(
            planner=ps_next, t_s=state.t_s + pcfg.dt_s, xi_step_W=refs.xi_step_W,
            n_touchdowns=state.n_touchdowns + (land & touchdown).astype(jnp.int32),
            n_planned_switches=state.n_planned_switches + (land & ~touchdown).astype(jnp.int32),
            swing_acc_W=swing_acc.astype(state.swing_acc_W.dtype))
        info = StepInfo(refs=refs, wbc=out, xi_W=tk.xi_W, in_contact=tk.tgt.in_contact,
                        p_sole_W=tk.dyn.p_sole_W, f_hz=tk.f_hz, r_ss=tk.r_ss,
                        theta_rad=tk.theta_rad, eta=tk.eta, touchdown=land,
                        liftoff=switch & ~ps.in_ss)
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
