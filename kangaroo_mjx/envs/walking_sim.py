"""The Kangaroo walking under the model-based controller, simulated in MJX (batched).

``WalkingSim`` couples ``controller.WalkingController`` to MJX physics at 1 kHz: a tick is
(contact flags from the last physics step) -> controller tick -> torques and the push force on
the base body (``xfrc_applied``, its line of action through ``SimConfig.push_point``) ->
``mjx.step`` -> events -> a log
sample. The controller and ``mjx.step`` compute the same kinematics, mass matrix and bias
forces of the same state; with ``SimConfig.shared_forward`` MJX's position and velocity stages
run once and the controller reads its quantities from them before the rest of the step
(``WalkingSim._shared_forward_tick``; off by default: on the 2-core CPU it was no faster,
docs/benchmarks.md). ``WalkingSim.step`` is those stages, each a small method. Everything is a pure
function of a small ``SimState`` pytree, so ``jax.vmap`` runs thousands of robots at once and
``rollout`` scans a chunk of ticks in one compiled call (``runners.ChunkRunner`` runs long
simulations chunk by chunk).

Events, all masks:
  - **touchdown**: a sole box touching the floor (``contacts.ContactSensor``); the controller
    switches SS -> DS on it (see ``controller.WalkingController.step``);
  - **fall**: CoM below ``SimConfig.fall_com_height_m``, any floor contact of a geom other than
    the two soles (torso, shanks), or a non-finite state. A fallen robot's physics state is
    frozen at the fall (so a batch never carries NaNs);
  - **self-collision**: any contact between a left-leg geom and a right-leg geom (thigh, shank,
    ankle cap), latched with the time of the first one.

Pushes: ``pushes.Pushes``, up to ``SimConfig.max_pushes`` per robot. Logs (``TickLog``) are
taken every ``SimConfig.log_every`` ticks; ``evaluation.metrics.summarize`` turns one robot's
log into the figures of merit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from kangaroo_mjx.controller import MODES, ControllerState, StepInfo, StepParams, WalkingController
from kangaroo_mjx.cpu_batch import group_vmap
from kangaroo_mjx.envs.contacts import ContactFlags, ContactSensor
from kangaroo_mjx.envs.pushes import PUSH_POINTS, Pushes, push_force_W, push_wrench_W

# mjx through robot, which keeps MJX's import notes off stdout
from kangaroo_mjx.robot import load_model, mjx
from kangaroo_mjx.validation import check_choice, check_int, check_range


def _where(mask, a, b):
    """``jnp.where(mask, a, b)`` leaf by leaf over two pytrees of one structure."""
    return jax.tree.map(lambda x, y: jnp.where(mask, x, y), a, b)


@struct.dataclass
class SimConfig:
    """Static simulation settings.

    Attributes:
      mode: ``"baseline"`` or ``"parametrised"`` (see ``controller.WalkingController.step``).
      fall_com_height_m: a CoM below this height is a fall [m] (the stance CoM is at about 0.83 m).
      push_duration_s: duration of every push [s] (the paper's 0.1 s).
      push_point: where the push's line of action passes (``pushes.push_wrench_W``):
        ``"torso_com"`` (the base body's CoM, 1.16 m high), ``"pelvis"`` (the base frame
        origin, 0.96 m) or ``"com"`` (the whole-body CoM, 0.83 m).
      max_pushes: push slots per robot.
      log_every: ticks between two log samples.
      settle_xi_step_m: a push counts as recovered once the step part of the DCM error stays
        below this [m] for ``settle_time_s`` (the ankle strategy suffices again).
      settle_time_s: see above [s].
      recovery_window_s: a push is recovered if the robot has not fallen and has settled
        within this time after its onset [s] (the paper's evaluation: 3 s).
      shared_forward: the controller reads its dynamics quantities (kinematics, Jacobians,
        mass matrix, bias forces) from the physics step's own position and velocity stages
        instead of computing them again (``WalkingSim._shared_forward_tick``; a fallen robot's
        contact flags then stay those of its fall); False = ``mjx.step`` after a controller
        that computes its own (the same values, computed twice).
    """

    mode: str = struct.field(pytree_node=False, default="baseline")
    fall_com_height_m: float = struct.field(pytree_node=False, default=0.55)
    push_duration_s: float = struct.field(pytree_node=False, default=0.1)
    push_point: str = struct.field(pytree_node=False, default="torso_com")
    max_pushes: int = struct.field(pytree_node=False, default=4)
    log_every: int = struct.field(pytree_node=False, default=10)
    settle_xi_step_m: float = struct.field(pytree_node=False, default=0.005)
    settle_time_s: float = struct.field(pytree_node=False, default=0.5)
    recovery_window_s: float = struct.field(pytree_node=False, default=3.0)
    shared_forward: bool = struct.field(pytree_node=False, default=False)

    def __post_init__(self):
        check_choice("mode", self.mode, MODES)
        check_choice("push_point", self.push_point, PUSH_POINTS)
        check_range("fall_com_height_m", self.fall_com_height_m, 0.0, 2.0, lo_open=True,
                    unit="m")
        check_range("push_duration_s", self.push_duration_s, 0.0, 10.0, lo_open=True, unit="s")
        check_int("max_pushes", self.max_pushes, 1, 64)
        check_int("log_every", self.log_every, 1, 1000)
        check_range("settle_xi_step_m", self.settle_xi_step_m, 0.0, 1.0, lo_open=True, unit="m")
        check_range("settle_time_s", self.settle_time_s, 0.0, 10.0, unit="s")
        check_range("recovery_window_s", self.recovery_window_s, 0.0, 60.0, lo_open=True,
                    unit="s")
        if not isinstance(self.shared_forward, bool):
            raise ValueError(f"shared_forward must be a bool, got {self.shared_forward!r}")


@struct.dataclass
class SimState:
    """State of one simulated robot (leading batch axis under vmap).

    Attributes:
      data: mjx.Data physics state.
      ctl: controller.ControllerState.
      flags: ContactFlags from the last physics step.
      fell: [] bool; fall_time_s: [] time of the fall [s] (inf if none).
      self_collision: [] bool latched; collision_time_s: [] first leg-vs-leg contact [s] (inf).
      nonfinite: [] bool the physics state went non-finite (counted as a fall).
    """

    data: mjx.Data
    ctl: ControllerState
    flags: ContactFlags
    fell: jax.Array
    fall_time_s: jax.Array
    self_collision: jax.Array
    collision_time_s: jax.Array
    nonfinite: jax.Array


@struct.dataclass
class TickLog:
    """One log sample (leading axes [time] or [batch, time] when stacked).

    Attributes:
      t_s: [] time [s]; qpos: [nq] generalised position (for replay and rendering);
      base_W: [3] base position [m]; com_W: [3] CoM [m].
      xi_W: [2] measured DCM; xi_ref_W: [2] DCM reference; xi1_des_W: [2] nominal DCM start;
      xi_step_W: [2] step part of the DCM error [m].
      xi_end_W: [2] terminal DCM of the adapted plan, xi_n; xi_end_des_W: [2] the nominal
        one, xi_n,d [m].
      T_rem_s: [] adapted remaining phase time; T_rem_nom_s: [] nominal one [s].
      footstep_W: [2] next planned footstep; footstep_nom_W: [2] its nominal value [m].
      p_stance_W: [2] stance (SS) / leading (DS) foot [m]; in_ss: [] bool; swing_left: [] bool.
      foot_contact: [2] bool; fell: [] bool; self_collision: [] bool.
      qp_ok: [] bool planner QP solved; wbc_ok: [] bool WBC QP solved; wbc_iters: [] int32.
      f_hz, r_ss, theta_rad, eta: [] the applied step parameters.
      push_W: [3] push force on the torso [N].
    """

    t_s: jax.Array
    qpos: jax.Array
    base_W: jax.Array
    com_W: jax.Array
    xi_W: jax.Array
    xi_ref_W: jax.Array
    xi1_des_W: jax.Array
    xi_step_W: jax.Array
    xi_end_W: jax.Array
    xi_end_des_W: jax.Array
    T_rem_s: jax.Array
    T_rem_nom_s: jax.Array
    footstep_W: jax.Array
    footstep_nom_W: jax.Array
    p_stance_W: jax.Array
    in_ss: jax.Array
    swing_left: jax.Array
    foot_contact: jax.Array
    fell: jax.Array
    self_collision: jax.Array
    qp_ok: jax.Array
    wbc_ok: jax.Array
    wbc_iters: jax.Array
    f_hz: jax.Array
    r_ss: jax.Array
    theta_rad: jax.Array
    eta: jax.Array
    push_W: jax.Array


def tick_log(t_s, qpos, com_W, info: StepInfo, planner_before, foot_contact, fell,
             self_collision, push_W) -> TickLog:
    """One tick's ``TickLog`` sample from the state after the tick (``qpos``, ``com_W`` [3],
    the contact and event flags), the controller's ``StepInfo`` of the tick and its planner
    state before the tick (stance foot, phase, swing side). Shared by the MJX simulation and
    the plain-MuJoCo loop (``runners.run_mujoco``)."""
    refs = info.refs
    return TickLog(
        t_s=t_s, qpos=qpos, base_W=qpos[:3], com_W=com_W,
        xi_W=info.xi_W[:2], xi_ref_W=refs.xi_ref_W[:2], xi1_des_W=refs.xi1_des_W,
        xi_step_W=refs.xi_step_W, xi_end_W=refs.xi_end_W, xi_end_des_W=refs.xi_end_des_W,
        T_rem_s=refs.T_rem_s, T_rem_nom_s=refs.T_rem_nom_s,
        footstep_W=refs.footsteps_W[0], footstep_nom_W=refs.footsteps_nom_W[0],
        p_stance_W=planner_before.p_stance_W, in_ss=planner_before.in_ss,
        swing_left=planner_before.swing_left, foot_contact=foot_contact, fell=fell,
        self_collision=self_collision, qp_ok=refs.qp_status == 0,
        wbc_ok=info.wbc.status == 0, wbc_iters=info.wbc.iterations, f_hz=info.f_hz,
        r_ss=info.r_ss, theta_rad=info.theta_rad, eta=info.eta, push_W=push_W)


class WalkingSim:
    """MJX simulation of the controlled Kangaroo (one robot; ``jax.vmap`` for a batch).

    Args:
      m: MuJoCo model (default: ``robot.load_model()``).
      controller: the walking controller (default: ``WalkingController(m)``).
      cfg: SimConfig.
    """

    def __init__(self, m: mujoco.MjModel | None = None, controller: WalkingController | None
                 = None, cfg: SimConfig | None = None):
        self.m = m if m is not None else load_model()
        self.ctl = controller or WalkingController(self.m)
        self.cfg = cfg or SimConfig()
        self.info = self.ctl.info
        if self.cfg.shared_forward:
            cm = self.ctl.dyn_model.mx
            if (self.m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER or self.m.nsensor
                    or (cm.nq, cm.nv, cm.nbody) != (self.m.nq, self.m.nv, self.m.nbody)):
                raise ValueError("SimConfig.shared_forward needs the Euler integrator, no "
                                 "sensors and the controller built on the simulated model; "
                                 "set shared_forward=False for this model")
        self.mx = mjx.put_model(self.m)
        self.sensor = ContactSensor(self.mx, self.info)
        self.base_body = self.info.base_body_id
        self.act_ids = jnp.asarray(self.info.actuator_ids)
        self.dt_s = self.info.timestep_s
        self._reset = jax.jit(self._reset_impl)
        q_key, v_key = self.keyframe_state()
        self._ctl_key = jax.tree.map(np.asarray, jax.jit(self.ctl.init)(jnp.asarray(q_key),
                                                                        jnp.asarray(v_key)))
        if abs(self.dt_s - self.ctl.planner_cfg.dt_s) > 1e-12:
            raise ValueError(f"model timestep {self.dt_s} s differs from the planner's dt_s "
                             f"{self.ctl.planner_cfg.dt_s} s")

    def with_mode(self, mode: str) -> WalkingSim:
        """The same model, controller and settings in another controller mode
        (``SimConfig.mode``): e.g. the baseline walk a parametrised simulation starts from."""
        return WalkingSim(self.m, self.ctl, self.cfg.replace(mode=mode))

    # ---------------------------------------------------------------------------- state
    def keyframe_state(self):
        """(qpos [nq], qvel [nv]) of the nominal stance keyframe, as numpy float64."""
        k = self.info.stance_key_id
        return self.m.key_qpos[k].copy(), np.zeros(self.m.nv)

    def perturbed_states(self, n: int, rng, dq_rad: float, dv_mps: float, dqd_radps: float):
        """(qpos [n, nq], qvel [n, nv]) around the stance keyframe, drawn uniformly from the
        numpy Generator ``rng``: actuated joint angles +-dq_rad [rad], base horizontal velocity
        +-dv_mps [m/s], joint velocities +-dqd_radps [rad/s]."""
        q0, _ = self.keyframe_state()
        qpos = np.tile(q0, (n, 1))
        qvel = np.zeros((n, self.m.nv))
        n_act = len(self.info.qpos_adr)
        qpos[:, self.info.qpos_adr] += rng.uniform(-dq_rad, dq_rad, (n, n_act))
        qvel[:, :2] = rng.uniform(-dv_mps, dv_mps, (n, 2))
        qvel[:, self.info.dof_adr] = rng.uniform(-dqd_radps, dqd_radps, (n, n_act))
        return qpos, qvel

    def reset(self, qpos=None, qvel=None, *, yaw_rad=0.0) -> SimState:
        """State at (qpos, qvel) (default: the stance keyframe at rest), built by a jitted
        function (so its arrays are like a rollout's and no chunk recompiles); vmap-able
        through ``reset_fn``.

        Raises:
          ValueError: if qpos / qvel has the wrong shape or is not finite.
        """
        q0, v0 = self.keyframe_state()
        dtype = jnp.result_type(float)
        qpos = np.asarray(q0 if qpos is None else qpos, float)
        qvel = np.asarray(v0 if qvel is None else qvel, float)
        for name, x, n in (("qpos", qpos, self.m.nq), ("qvel", qvel, self.m.nv)):
            if x.shape[-1:] != (n,):
                raise ValueError(f"{name} must have shape (..., {n}), got {x.shape}")
            if not np.all(np.isfinite(x)):
                raise ValueError(f"{name} must be finite")
        if qpos.ndim == 1:
            return self._reset(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype),
                               jnp.asarray(yaw_rad, dtype))
        yaw = jnp.asarray(yaw_rad, dtype)
        fn = jax.jit(group_vmap(lambda q, v: self._reset_impl(q, v, yaw), self.m.nv))
        return fn(jnp.asarray(qpos, dtype), jnp.asarray(qvel, dtype))

    def _reset_impl(self, qpos, qvel, yaw_rad) -> SimState:
        dtype = jnp.result_type(float)
        d = mjx.make_data(self.mx).replace(qpos=qpos, qvel=qvel)
        d = mjx.forward(self.mx, d)
        # match the dtypes mjx.step produces (they differ from make_data's under x64), so the
        # state can be a scan carry
        out = jax.eval_shape(lambda x: mjx.step(self.mx, x), d)
        d = jax.tree.map(lambda a, o: a.astype(o.dtype), d, out)
        inf = jnp.asarray(jnp.inf, dtype)
        f = jnp.zeros((), bool)
        return SimState(data=d, ctl=self.ctl.init(qpos, qvel, yaw_rad=yaw_rad),
                        flags=self.sensor(d), fell=f, fall_time_s=inf, self_collision=f,
                        collision_time_s=inf, nonfinite=f)

    # ---------------------------------------------------------------------------- tick
    def apply_push(self, d: mjx.Data, pushes: Pushes, t_s, yaw_rad):
        """(data with the push force on the base body at time t_s, that force [3] [N]).

        The force acts from each onset for ``push_duration_s``, its line of action through
        ``SimConfig.push_point`` (``pushes.push_wrench_W``, from the kinematics of ``d``); any
        other applied wrench is cleared.
        """
        b = self.base_body
        f_push = push_force_W(pushes, t_s, yaw_rad, self.cfg.push_duration_s)
        w = push_wrench_W(f_push, self.cfg.push_point, d.xipos[b], d.xpos[b], d.subtree_com[b])
        xfrc = jnp.zeros_like(d.xfrc_applied).at[b].set(w.astype(d.xfrc_applied.dtype))
        return d.replace(xfrc_applied=xfrc), f_push

    def _controller_inputs(self, s: SimState):
        """(controller state, qpos, qvel) the controller sees: a fallen robot's controller sees
        the resting keyframe instead of its frozen state, so its QPs converge at once and do not
        hold up the batch's solver loops under vmap."""
        q_key, v_key = self.keyframe_state()
        dt = s.data.qpos.dtype
        fell = s.fell
        q_in = jnp.where(fell, jnp.asarray(q_key, dt), s.data.qpos)
        v_in = jnp.where(fell, jnp.asarray(v_key, dt), s.data.qvel)
        ctl_key = jax.tree.map(lambda a, b: jnp.asarray(a, b.dtype), self._ctl_key, s.ctl)
        return _where(fell, ctl_key, s.ctl), q_in, v_in

    def _physics(self, d: mjx.Data, tau, pushes: Pushes, t_s, yaw_rad):
        """(data after one ``mjx.step`` with the torques and the push, the push force [3] [N])."""
        d_push, f_push = self.apply_push(d, pushes, t_s, yaw_rad)
        ctrl = jnp.zeros_like(d.ctrl).at[self.act_ids].set(tau.astype(d.ctrl.dtype))
        return mjx.step(self.mx, d_push.replace(ctrl=ctrl)), f_push

    def _events(self, s: SimState, d_new: mjx.Data, flags: ContactFlags, ctl_new, t_new
                ) -> SimState:
        """Fall (low CoM, a non-sole floor contact or a non-finite state) and self-collision,
        latched with their times; a fallen robot is frozen where it fell, so its state stays
        finite for the batch."""
        com_z = d_new.subtree_com[self.base_body, 2]
        finite = jnp.all(jnp.isfinite(d_new.qpos)) & jnp.all(jnp.isfinite(d_new.qvel))
        fell = s.fell | (com_z < self.cfg.fall_com_height_m) | flags.floor_nonfoot | ~finite
        coll = s.self_collision | flags.self_collision
        return SimState(
            data=_where(s.fell, s.data, d_new), ctl=_where(s.fell, s.ctl, ctl_new), flags=flags,
            fell=fell, fall_time_s=jnp.where(fell & ~s.fell, t_new, s.fall_time_s),
            self_collision=coll,
            collision_time_s=jnp.where(coll & ~s.self_collision, t_new, s.collision_time_s),
            nonfinite=s.nonfinite | ~finite)

    def _log(self, s: SimState, new: SimState, info: StepInfo, f_push, t_new) -> TickLog:
        """The tick's log sample (``s``: the state the tick started from)."""
        d = new.data
        return tick_log(t_new, d.qpos, d.subtree_com[self.base_body], info, s.ctl.planner,
                        new.flags.foot, new.fell, new.self_collision, f_push)

    def _shared_forward_tick(self, s: SimState, v_ref_W, pushes: Pushes, params):
        """Controller and physics of one tick on one forward pass (``SimConfig.shared_forward``).

        ``mjx.step`` is ``fwd_position``, ``fwd_velocity`` (neither reads the controls or the
        applied forces), ``fwd_actuation``, ``fwd_acceleration``, the constraint solve and the
        integrator. Here the first two run once, the controller reads its quantities from
        them (``DynamicsModel.from_forward_data``), and the rest run with its torques: the
        same arithmetic as the controller's own dynamics followed by ``mjx.step``. A fallen
        robot's lane runs on the resting keyframe, as its controller does
        (``_controller_inputs``); its physics result is dropped (``_events``), and its contact
        flags are kept from its fall.

        Returns:
          (new controller state, StepInfo, data after the step, push force [3] [N]).
        """
        ctl_in, q_in, v_in = self._controller_inputs(s)
        # the push's line of action from the kinematics the unshared step uses (s.data's)
        t = s.ctl.t_s
        d_push, f_push = self.apply_push(s.data, pushes, t, s.ctl.planner.yaw_rad)
        with jax.default_matmul_precision("highest"):  # the controller's own precision
            d = mjx.fwd_velocity(self.mx, mjx.fwd_position(
                self.mx, s.data.replace(qpos=q_in, qvel=v_in)))
        dyn = self.ctl.dyn_model.from_forward_data(d)
        ctl_new, tau, info = self.ctl.step(ctl_in, q_in, v_in, v_ref_W, s.flags.foot,
                                           mode=self.cfg.mode, params=params, dyn=dyn)
        ctrl = jnp.zeros_like(d.ctrl).at[self.act_ids].set(tau.astype(d.ctrl.dtype))
        d = d.replace(ctrl=ctrl, xfrc_applied=d_push.xfrc_applied)
        d = mjx.fwd_acceleration(self.mx, mjx.fwd_actuation(self.mx, d))
        efc_J = getattr(getattr(d, "_impl", d), "efc_J", None)  # as mjx.forward tests it
        no_rows = efc_J is not None and efc_J.size == 0
        d = d.replace(qacc=d.qacc_smooth) if no_rows else mjx.solve(self.mx, d)
        return ctl_new, info, mjx.euler(self.mx, d), f_push

    def step(self, s: SimState, v_ref_W, pushes: Pushes, params: StepParams | None = None
             ) -> tuple[SimState, TickLog]:
        """One 1 kHz tick: controller, push, ``mjx.step``, event detection, log sample."""
        t = s.ctl.t_s
        if self.cfg.shared_forward:  # static
            ctl_new, info, d_new, f_push = self._shared_forward_tick(s, v_ref_W, pushes, params)
            # a fallen lane stepped the keyframe: its contact flags stay those of its fall
            flags = _where(s.fell, s.flags, self.sensor(d_new))
        else:
            ctl_in, q_in, v_in = self._controller_inputs(s)
            ctl_new, tau, info = self.ctl.step(ctl_in, q_in, v_in, v_ref_W, s.flags.foot,
                                               mode=self.cfg.mode, params=params)
            d_new, f_push = self._physics(s.data, tau, pushes, t, s.ctl.planner.yaw_rad)
            flags = self.sensor(d_new)
        t_new = t + self.dt_s
        new = self._events(s, d_new, flags, ctl_new, t_new)
        return new, self._log(s, new, info, f_push, t_new)

    def advance(self, s: SimState, n_ticks: int, v_ref_W, pushes: Pushes,
                params: StepParams | None = None) -> tuple[SimState, TickLog]:
        """``n_ticks`` ticks in one scan, keeping only the last tick's log sample (no per-tick
        outputs are stored). ``n_ticks`` is static (>= 1)."""
        if not isinstance(n_ticks, int) or n_ticks < 1:
            raise ValueError(f"n_ticks must be an int >= 1, got {n_ticks!r}")
        log0 = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype),
                            jax.eval_shape(self.step, s, v_ref_W, pushes, params)[1])

        def tick(carry, _):
            return self.step(carry[0], v_ref_W, pushes, params), None

        (s, log), _ = jax.lax.scan(tick, (s, log0), None, length=n_ticks)
        return s, log

    def rollout(self, s: SimState, n_ticks: int, v_ref_W, pushes: Pushes,
                params: StepParams | None = None) -> tuple[SimState, TickLog]:
        """``n_ticks`` ticks in one scan; returns the final state and ``n_ticks // log_every``
        log samples (the last tick of every group). jit with ``n_ticks`` static."""
        k = self.cfg.log_every
        if n_ticks % k:
            raise ValueError(f"n_ticks must be a multiple of log_every={k}, got {n_ticks}")

        def group(st, _):
            return self.advance(st, k, v_ref_W, pushes, params)

        return jax.lax.scan(group, s, None, length=n_ticks // k)
