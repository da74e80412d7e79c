"""The Kangaroo walking under the model-based controller, simulated in MJX (batched) or MuJoCo.

Design
------
``WalkingSim`` couples ``controller.WalkingController`` to MJX physics at 1 kHz: a tick is
(contact flags from the last physics step) -> controller tick -> torques and the push force on
the torso (``xfrc_applied`` of the base body, at its CoM) -> ``mjx.step``. Everything is a pure
function of a small ``SimState`` pytree, so ``jax.vmap`` runs thousands of robots at once and
``rollout`` scans a chunk of ticks in one compiled call (long runs are a Python loop over
chunks, with progress lines).

Events, all masks:
  - **touchdown**: a sole box touching the floor (``dist <= 0`` in a floor-sole contact slot);
    the controller switches SS -> DS on it (see ``controller.WalkingController.step``);
  - **fall**: CoM below ``SimConfig.fall_com_height_m``, any floor contact of a geom other than
    the two soles (torso, shanks), or a non-finite state. A fallen robot's physics state is
    frozen at the fall (so a batch never carries NaNs);
  - **self-collision**: any contact between a left-leg geom and a right-leg geom (thigh, shank,
    ankle cap), latched with the time of the first one.

Pushes (``Pushes``): up to ``SimConfig.max_pushes`` per robot, each a force [N] for
``push_duration_s`` from its onset, pointing ``dir_deg`` in the robot's heading frame
(0 = forward, 90 = left; ``frames.push_direction_W``). A slot with zero force is unused.

Logs (``TickLog``) are taken every ``SimConfig.log_every`` ticks; ``summarize`` turns one
robot's log into the figures of merit (fell, speed, lateral deviation, per-push recovery).
The same contact flags come from plain MuJoCo data through ``contact_flags_mujoco``, so the
controller runs identically on both engines (``run_mujoco``).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from kangaroo_mjx.controller import MODES, ControllerState, StepParams, WalkingController
from kangaroo_mjx.cpu_batch import group_vmap
from kangaroo_mjx.frames import heading_axes, push_direction_W
from kangaroo_mjx.planner_jax import check_range

# mjx through robot, which keeps MJX's import notes off stdout
from kangaroo_mjx.robot import SIDES, load_model, mjx


@struct.dataclass
class SimConfig:
    """Static simulation settings.

    Attributes:
      mode: ``"baseline"`` or ``"parametrised"`` (see ``controller.WalkingController.step``).
      fall_com_height_m: a CoM below this height is a fall [m] (nominal 0.829 m).
      push_duration_s: duration of every push [s] (the paper's 0.1 s).
      max_pushes: push slots per robot.
      log_every: ticks between two log samples.
      settle_xi_step_m: a push counts as recovered once the step part of the DCM error stays
        below this [m] for ``settle_time_s`` (the ankle strategy suffices again).
      settle_time_s: see above [s].
      recovery_window_s: a push is recovered if the robot has not fallen and has settled
        within this time after its onset [s] (the issue's 3 s).
    """

    mode: str = struct.field(pytree_node=False, default="baseline")
    fall_com_height_m: float = struct.field(pytree_node=False, default=0.55)
    push_duration_s: float = struct.field(pytree_node=False, default=0.1)
    max_pushes: int = struct.field(pytree_node=False, default=4)
    log_every: int = struct.field(pytree_node=False, default=10)
    settle_xi_step_m: float = struct.field(pytree_node=False, default=0.005)
    settle_time_s: float = struct.field(pytree_node=False, default=0.5)
    recovery_window_s: float = struct.field(pytree_node=False, default=3.0)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        check_range("fall_com_height_m", self.fall_com_height_m, 0.0, 2.0, lo_open=True,
                    unit="m")
        check_range("push_duration_s", self.push_duration_s, 0.0, 10.0, lo_open=True, unit="s")
        if not isinstance(self.max_pushes, int) or not 1 <= self.max_pushes <= 64:
            raise ValueError(f"max_pushes must be an int in [1, 64], got {self.max_pushes!r}")
        if not isinstance(self.log_every, int) or not 1 <= self.log_every <= 1000:
            raise ValueError(f"log_every must be an int in [1, 1000], got {self.log_every!r}")
        check_range("settle_xi_step_m", self.settle_xi_step_m, 0.0, 1.0, lo_open=True, unit="m")
        check_range("settle_time_s", self.settle_time_s, 0.0, 10.0, unit="s")
        check_range("recovery_window_s", self.recovery_window_s, 0.0, 60.0, lo_open=True,
                    unit="s")


@struct.dataclass
class Pushes:
    """Push schedule of one robot (leading batch axis under vmap).

    Attributes:
      force_N: [P] magnitudes [N] (0 = unused slot).
      dir_deg: [P] directions in the heading frame [deg] (0 forward, 90 left).
      t_onset_s: [P] onset times [s].
    """

    force_N: jax.Array
    dir_deg: jax.Array
    t_onset_s: jax.Array

    @classmethod
    def make(cls, pushes=(), max_pushes: int = 4, dtype=jnp.float32) -> Pushes:
        """From a list of ``(force_N, dir_deg, t_onset_s)``, padded to ``max_pushes`` slots.

        Raises:
          ValueError: for more than ``max_pushes`` pushes, a negative or non-finite force, or
            a negative or non-finite onset time.
        """
        pushes = list(pushes)
        if len(pushes) > max_pushes:
            raise ValueError(f"at most max_pushes={max_pushes} pushes, got {len(pushes)}")
        arr = np.zeros((max_pushes, 3))
        for i, p in enumerate(pushes):
            f, d, t = (float(x) for x in p)
            check_range(f"pushes[{i}].force_N", f, 0.0, 1e5, unit="N")
            check_range(f"pushes[{i}].dir_deg", d, -360.0, 360.0, unit="deg")
            check_range(f"pushes[{i}].t_onset_s", t, 0.0, 1e4, unit="s")
            arr[i] = (f, d, t)
        return cls(*(jnp.asarray(arr[:, k], dtype) for k in range(3)))


class ContactFlags(NamedTuple):
    """foot: [2] bool (left, right) sole on the floor; floor_nonfoot: [] bool another geom on
    the floor; self_collision: [] bool a left-leg geom touching a right-leg geom."""

    foot: jax.Array
    floor_nonfoot: jax.Array
    self_collision: jax.Array


class ContactSensor:
    """Contact flags from MJX data (static slot masks resolved once) or plain MuJoCo data."""

    def __init__(self, mx: mjx.Model, info):
        # The contact slots (geom pairs) are fixed per model; collision fills them in. MJX 3.17
        # deprecates ``Data.contact`` and its own warning names ``data._impl.contact`` instead;
        # ``Contact.geom1/geom2`` are deprecated for ``geom[:, 0/1]``.
        c = jax.jit(mjx.forward)(mx, mjx.make_data(mx))._impl.contact
        g1, g2 = np.asarray(c.geom[:, 0]), np.asarray(c.geom[:, 1])
        if g1.size == 0:
            raise ValueError("the model has no contact slots (no floor-sole contact possible)")
        self.floor = info.floor_geom_id
        self.feet = np.array([info.foot_geom_ids[s] for s in SIDES])
        self.leg = [set(info.leg_geom_ids[s]) | {info.foot_geom_ids[s]} for s in SIDES]
        self.foot_mask = np.stack([self._pair_mask(g1, g2, self.floor, f) for f in self.feet])
        floor_any = (g1 == self.floor) | (g2 == self.floor)
        self.nonfoot_mask = floor_any & ~self.foot_mask.any(0)
        self.self_mask = np.array([self._is_self(a, b) for a, b in zip(g1, g2, strict=True)],
                                  bool)

    @staticmethod
    def _pair_mask(g1, g2, a, b):
        return ((g1 == a) & (g2 == b)) | ((g1 == b) & (g2 == a))

    def _is_self(self, a, b) -> bool:
        return bool((a in self.leg[0] and b in self.leg[1]) or (a in self.leg[1]
                                                                   and b in self.leg[0]))

    def __call__(self, d: mjx.Data) -> ContactFlags:
        active = d._impl.contact.dist <= 0.0
        return ContactFlags(
            foot=jnp.any(active[None, :] & self.foot_mask, axis=1),
            floor_nonfoot=jnp.any(active & self.nonfoot_mask),
            self_collision=jnp.any(active & self.self_mask))

    def from_mujoco(self, d: mujoco.MjData) -> ContactFlags:
        """The same flags from plain MuJoCo data (its active contacts)."""
        foot = np.zeros(2, bool)
        nonfoot = selfc = False
        for c in d.contact[: d.ncon]:
            if c.dist > 0.0:
                continue
            a, b = int(c.geom1), int(c.geom2)
            for k in range(2):
                foot[k] |= {a, b} == {self.floor, int(self.feet[k])}
            if self.floor in (a, b) and not ({a, b} & set(self.feet.tolist())):
                nonfoot = True
            selfc |= self._is_self(a, b)
        return ContactFlags(jnp.asarray(foot), jnp.asarray(nonfoot), jnp.asarray(selfc))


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


def push_force_W(pushes: Pushes, t_s, yaw_rad, duration_s: float):
    """[3] total push force at time ``t_s`` (onset inclusive, end exclusive) [N]."""
    on = (t_s >= pushes.t_onset_s - 1e-9) & (t_s < pushes.t_onset_s + duration_s - 1e-9)
    u = push_direction_W(pushes.dir_deg, yaw_rad)
    return jnp.sum(jnp.where(on[:, None], pushes.force_N[:, None] * u, 0.0), axis=0)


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
        self.mx = mjx.put_model(self.m)
        self.sensor = ContactSensor(self.mx, self.info)
        self.base_body = self.info.base_body_id
        self.act_ids = jnp.asarray(self.info.actuator_ids)
        self.dt_s = float(self.m.opt.timestep)
        self._reset = jax.jit(self._reset_impl)
        q_key, v_key = self.keyframe_state()
        self._ctl_key = jax.tree.map(np.asarray, jax.jit(self.ctl.init)(jnp.asarray(q_key),
                                                                        jnp.asarray(v_key)))
        if abs(self.dt_s - self.ctl.planner_cfg.dt_s) > 1e-12:
            raise ValueError(f"model timestep {self.dt_s} s differs from the planner's dt_s "
                             f"{self.ctl.planner_cfg.dt_s} s")

    # ---------------------------------------------------------------------------- state
    def keyframe_state(self):
        """(qpos [nq], qvel [nv]) of the nominal stance keyframe, as numpy float64."""
        k = self.info.stance_key_id
        return self.m.key_qpos[k].copy(), np.zeros(self.m.nv)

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
        """(data with the push force on the torso at time t_s, that force [3] [N]).

        The force acts on the base body at its CoM (``xfrc_applied``) from each onset for
        ``push_duration_s``; any other applied wrench is cleared.
        """
        f_push = push_force_W(pushes, t_s, yaw_rad, self.cfg.push_duration_s)
        xfrc = jnp.zeros_like(d.xfrc_applied).at[self.base_body, :3].set(
            f_push.astype(d.xfrc_applied.dtype))
        return d.replace(xfrc_applied=xfrc), f_push

    def step(self, s: SimState, v_ref_W, pushes: Pushes, params: StepParams | None = None
             ) -> tuple[SimState, TickLog]:
        """One 1 kHz tick: controller, push, ``mjx.step``, event detection."""
        cfg = self.cfg
        d = s.data
        # a fallen robot's controller sees the resting keyframe instead of its frozen state, so
        # its QPs converge at once and do not hold up the batch's solver loops under vmap
        q_key, v_key = self.keyframe_state()
        dt = d.qpos.dtype
        q_in = jnp.where(s.fell, jnp.asarray(q_key, dt), d.qpos)
        v_in = jnp.where(s.fell, jnp.asarray(v_key, dt), d.qvel)
        ctl_key = jax.tree.map(lambda a, b: jnp.asarray(a, b.dtype), self._ctl_key, s.ctl)
        ctl_in = jax.tree.map(lambda a, b: jnp.where(s.fell, a, b), ctl_key, s.ctl)
        ctl_new, tau, info = self.ctl.step(ctl_in, q_in, v_in, v_ref_W, s.flags.foot,
                                           mode=cfg.mode, params=params)
        t = s.ctl.t_s
        d_push, f_push = self.apply_push(d, pushes, t, s.ctl.planner.yaw_rad)
        ctrl = jnp.zeros_like(d.ctrl).at[self.act_ids].set(tau.astype(d.ctrl.dtype))
        d_new = mjx.step(self.mx, d_push.replace(ctrl=ctrl))
        flags = self.sensor(d_new)
        com_z = d_new.subtree_com[self.base_body, 2]
        finite = jnp.all(jnp.isfinite(d_new.qpos)) & jnp.all(jnp.isfinite(d_new.qvel))
        t_new = t + self.dt_s
        fell_now = (com_z < cfg.fall_com_height_m) | flags.floor_nonfoot | ~finite
        fell = s.fell | fell_now
        coll = s.self_collision | flags.self_collision
        # a fallen robot is frozen where it fell: its state stays finite for the batch
        keep = s.fell
        d_out = jax.tree.map(lambda a, b: jnp.where(keep, a, b), d, d_new)
        ctl_out = jax.tree.map(lambda a, b: jnp.where(keep, a, b), s.ctl, ctl_new)
        new = SimState(
            data=d_out, ctl=ctl_out, flags=flags, fell=fell,
            fall_time_s=jnp.where(fell & ~s.fell, t_new, s.fall_time_s),
            self_collision=coll,
            collision_time_s=jnp.where(coll & ~s.self_collision, t_new, s.collision_time_s),
            nonfinite=s.nonfinite | ~finite)
        refs = info["refs"]
        log = TickLog(
            t_s=t_new, qpos=d_out.qpos, base_W=d_out.qpos[:3],
            com_W=d_out.subtree_com[self.base_body],
            xi_W=info["xi_W"][:2], xi_ref_W=refs.xi_ref_W[:2], xi1_des_W=refs.xi1_des_W,
            xi_step_W=refs.xi_step_W, T_rem_s=refs.T_rem_s, T_rem_nom_s=refs.T_rem_nom_s,
            footstep_W=refs.footsteps_W[0], footstep_nom_W=refs.footsteps_nom_W[0],
            p_stance_W=s.ctl.planner.p_stance_W, in_ss=s.ctl.planner.in_ss,
            swing_left=s.ctl.planner.swing_left, foot_contact=flags.foot, fell=fell,
            self_collision=coll, qp_ok=refs.qp_status == 0, wbc_ok=info["wbc"].status == 0,
            wbc_iters=info["wbc"].iterations,
            f_hz=info["f_hz"], r_ss=info["r_ss"], theta_rad=info["theta_rad"], eta=info["eta"],
            push_W=f_push)
        return new, log

    def rollout(self, s: SimState, n_ticks: int, v_ref_W, pushes: Pushes,
                params: StepParams | None = None) -> tuple[SimState, TickLog]:
        """``n_ticks`` ticks in one scan; returns the final state and ``n_ticks // log_every``
        log samples (the last tick of every group). jit with ``n_ticks`` static."""
        k = self.cfg.log_every
        if n_ticks % k:
            raise ValueError(f"n_ticks must be a multiple of log_every={k}, got {n_ticks}")

        def group(st, _):
            def tick(st_, _):
                return self.step(st_, v_ref_W, pushes, params)
            st, logs = jax.lax.scan(tick, st, None, length=k)
            return st, jax.tree.map(lambda a: a[-1], logs)

        return jax.lax.scan(group, s, None, length=n_ticks // k)


# -------------------------------------------------------------------------------------------
# long runs in chunks, with progress lines
# -------------------------------------------------------------------------------------------
class ChunkRunner:
    """Runs a (batched) simulation in compiled chunks of ``chunk_s`` and concatenates the logs.

    Args:
      sim: WalkingSim.
      chunk_s: seconds of simulated time per compiled call (one compile for all chunks).
      batched: vmap over a leading batch axis of state, v_ref, pushes and params.
    """

    def __init__(self, sim: WalkingSim, chunk_s: float = 1.0, batched: bool = False):
        n = int(round(chunk_s / sim.dt_s))
        self.n_ticks = max(sim.cfg.log_every, n - n % sim.cfg.log_every)
        self.sim = sim
        self.batched = batched

        def chunk(s, v, p, a):
            return sim.rollout(s, self.n_ticks, v, p, a)

        # batched: a vmap, in groups of lanes on the CPU (cpu_batch: jaxlib 0.10's LAPACK hang)
        self._chunk = jax.jit(group_vmap(chunk, sim.m.nv) if batched else chunk)

    def run(self, s: SimState, seconds: float, v_ref_W, pushes: Pushes,
            params: StepParams | None = None, *, progress: bool = True, label: str = "sim",
            on_chunk=None) -> tuple[SimState, TickLog, dict]:
        """Simulate ``seconds`` (rounded up to whole chunks); returns (state, log, timing).

        The log's time axis is the last (batched) or first axis. ``timing`` holds
        ``compile_s`` (first chunk, compile included), ``wall_s`` and ``ticks``.
        ``on_chunk(i, n_chunks, state)``, if given, is called after each chunk ``i``
        (1-based) with the state reached, e.g. to save partial results of a long run.
        """
        check_range("seconds", seconds, 0.0, 3600.0, lo_open=True, unit="s")
        n_chunks = int(math.ceil(seconds / (self.n_ticks * self.sim.dt_s) - 1e-9))
        logs, t0 = [], time.perf_counter()
        first = None
        for i in range(n_chunks):
            tc = time.perf_counter()
            s, lg = self._chunk(s, v_ref_W, pushes, params)
            jax.block_until_ready(s.fell)
            logs.append(jax.tree.map(np.asarray, lg))
            if first is None:
                first = time.perf_counter() - tc
            if on_chunk is not None:
                on_chunk(i + 1, n_chunks, s)
            if progress:
                fell = np.asarray(s.fell)
                sim_t = float(np.max(np.asarray(s.ctl.t_s)))
                print(f"[{label}] t = {sim_t:6.2f} s  chunk {i + 1}/{n_chunks}  "
                      f"fallen {int(fell.sum())}/{fell.size}  "
                      f"wall {time.perf_counter() - t0:7.1f} s", flush=True)
        axis = 1 if self.batched else 0
        log = jax.tree.map(lambda *a: np.concatenate(a, axis=axis), *logs)
        wall = time.perf_counter() - t0
        return s, log, dict(compile_s=first, wall_s=wall, ticks=n_chunks * self.n_ticks)


# -------------------------------------------------------------------------------------------
# figures of merit from one robot's log
# -------------------------------------------------------------------------------------------
def touchdowns(log: TickLog):
    """Every SS -> DS switch of one robot's log: a list of ``(t_s, landed_left, p_landed_W
    [2], p_other_W [2])``, the landed foot (the new stance foot) and the foot it stepped from
    (the stance foot of the single support) [m]."""
    p = np.asarray(log.p_stance_W)
    swl = np.asarray(log.swing_left).astype(bool)
    ss = np.asarray(log.in_ss).astype(bool)
    t = np.asarray(log.t_s)
    return [(float(t[i]), bool(swl[i - 1]), p[i], p[i - 1]) for i in range(1, t.size)
            if ss[i - 1] and not ss[i]]


# -------------------------------------------------------------------------------------------
PHASE_QUARTERS = ("DS first half", "DS second half", "SS first half", "SS second half")


def phase_quarter_onsets(log: TickLog, t_after_s: float):
    """Push onsets [s] in the middle of the four phase quarters of one robot's log.

    The quarters (``PHASE_QUARTERS``) are the first and second half of the first double support
    that starts at or after ``t_after_s``, and of the single support that follows it; the onset
    is the middle of each half (at 1/4 and 3/4 of the phase).

    Args:
      log: one robot's ``TickLog`` (fields ``t_s [T]`` and ``in_ss [T]``).
      t_after_s: earliest start of the double support [s].

    Returns:
      ``(onsets_s, timing)``: four onset times [s], and a dict with ``ds_start_s``,
      ``ss_start_s``, ``T_ds_s`` and ``T_ss_s``.

    Raises:
      ValueError: if the log holds no such double support followed by a whole single support.
    """
    t = np.asarray(log.t_s)
    ss = np.asarray(log.in_ss).astype(bool)
    ds_start = [t[i] for i in range(1, t.size) if ss[i - 1] and not ss[i] and t[i] >= t_after_s]
    if not ds_start:
        raise ValueError(f"no double support starts at or after t_after_s = {t_after_s} s in a "
                         f"log of [{t[0]:.3f}, {t[-1]:.3f}] s")
    t_ds = ds_start[0]
    ss_start = [t[i] for i in range(1, t.size) if not ss[i - 1] and ss[i] and t[i] > t_ds]
    ds_next = [x for x in ds_start if x > t_ds]
    if not ss_start or not ds_next:
        raise ValueError(f"the log ends at {t[-1]:.3f} s, before the single support after the "
                         f"double support at {t_ds:.3f} s is complete")
    t_ss, t_end = ss_start[0], ds_next[0]
    T_ds, T_ss = t_ss - t_ds, t_end - t_ss
    onsets = [t_ds + 0.25 * T_ds, t_ds + 0.75 * T_ds, t_ss + 0.25 * T_ss, t_ss + 0.75 * T_ss]
    return [round(float(x), 3) for x in onsets], dict(
        ds_start_s=float(t_ds), ss_start_s=float(t_ss), T_ds_s=float(T_ds), T_ss_s=float(T_ss))


def _settle_time(t, xi_step_norm, t_from, t_to, thresh, hold_s):
    """First time in [t_from, t_to] from which ``xi_step_norm < thresh`` holds for ``hold_s``
    (or until the end of the log); None if never."""
    idx = np.where((t >= t_from) & (t <= t_to + hold_s))[0]
    if idx.size == 0:
        return None
    ok = xi_step_norm[idx] < thresh
    tt = t[idx]
    for j in range(idx.size):
        if not ok[j] or tt[j] > t_to:
            continue
        later = (tt >= tt[j]) & (tt <= tt[j] + hold_s)
        if ok[later].all():
            return float(tt[j])
    return None


def summarize(log: TickLog, pushes_list, cfg: SimConfig, *, v_ref_W=(0.3, 0.0), yaw_rad=0.0,
              speed_from_s: float = 1.0) -> dict:
    """Figures of merit of one robot's log (numpy arrays with a leading time axis).

    Args:
      log: TickLog of one robot.
      pushes_list: the ``(force_N, dir_deg, t_onset_s)`` pushes of the run.
      cfg: the run's SimConfig.
      v_ref_W: reference velocity [m/s] (for the nominal path).
      yaw_rad: heading [rad].
      speed_from_s: the mean speed is taken over [speed_from_s, end] (the start from rest is
        left out) [s].

    Returns:
      dict with ``fell``, ``fall_time_s``, ``self_collision``, ``collision_time_s``,
      ``mean_speed_mps`` (CoM, along the heading; None when fewer than two samples lie after
      ``speed_from_s`` before any fall), ``max_lateral_dev_m`` (largest CoM offset
      from the nominal straight path through the start), ``lateral_drift_m`` (that offset,
      averaged over the last second), ``pushes`` (each with ``recovered`` and
      ``recovery_time_s``), ``planner_qp_failures``, ``wbc_qp_failures``.
    """
    t = np.asarray(log.t_s)
    com = np.asarray(log.com_W)
    fell = bool(np.asarray(log.fell)[-1])
    fall_idx = np.argmax(np.asarray(log.fell)) if fell else None
    fall_t = float(t[fall_idx]) if fell else None
    coll = np.asarray(log.self_collision)
    fwd, left = (np.asarray(a) for a in heading_axes(yaw_rad))
    alive = np.ones_like(t, bool) if not fell else t < fall_t
    t_a, com_a = t[alive], com[alive]
    rel = com_a[:, :2] - com[0, :2]
    lat = rel @ left
    sel = t_a >= speed_from_s
    if sel.sum() >= 2:
        tt, xx = t_a[sel], rel[sel] @ fwd
        speed = float((xx[-1] - xx[0]) / (tt[-1] - tt[0]))
    else:
        speed = None  # too short a run: no speed, and no NaN that strict JSON would reject
    last = t_a >= (t_a[-1] - 1.0) if t_a.size else alive
    xs = np.linalg.norm(np.asarray(log.xi_step_W), axis=-1)
    out_p = []
    for (f_n, d_deg, t0) in pushes_list:
        t_end = t0 + cfg.recovery_window_s
        ran = t[-1] >= t_end - 2e-3 or fell
        fell_in = fell and fall_t <= t_end
        ts = _settle_time(t, xs, t0 + cfg.push_duration_s, t_end, cfg.settle_xi_step_m,
                          cfg.settle_time_s) if not fell_in else None
        rec = bool(ran and not fell_in and ts is not None)
        out_p.append(dict(force_N=float(f_n), dir_deg=float(d_deg), t_s=float(t0),
                          recovered=rec, recovery_time_s=(ts - t0) if rec else None,
                          window_complete=bool(ran)))
    return dict(
        fell=fell, fall_time_s=fall_t, self_collision=bool(coll[-1]),
        collision_time_s=float(t[np.argmax(coll)]) if coll[-1] else None,
        mean_speed_mps=speed, max_lateral_dev_m=float(np.abs(lat).max()) if lat.size else 0.0,
        lateral_drift_m=float(lat[last].mean()) if lat.size else 0.0,
        pushes=out_p, planner_qp_failures=int((~np.asarray(log.qp_ok)).sum()),
        wbc_qp_failures=int((~np.asarray(log.wbc_ok)).sum()),
        sim_time_s=float(t[-1]))


# -------------------------------------------------------------------------------------------
# the same controller driven by plain MuJoCo
# -------------------------------------------------------------------------------------------
def run_mujoco(sim: WalkingSim, seconds: float, v_ref_W, pushes: Pushes, qpos=None, qvel=None,
               params: StepParams | None = None):
    """Plain-MuJoCo rollout of the same controller (one robot, a Python loop; slow).

    Returns:
      dict of numpy arrays sampled every ``log_every`` ticks: ``t_s``, ``qpos``, ``com_W``,
      ``foot_contact``, ``in_ss`` and the final ``fell``.
    """
    m = sim.m
    d = mujoco.MjData(m)
    q0, v0 = sim.keyframe_state()
    d.qpos[:] = q0 if qpos is None else np.asarray(qpos)
    d.qvel[:] = v0 if qvel is None else np.asarray(qvel)
    mujoco.mj_forward(m, d)
    ctl = sim.ctl
    cfg = sim.cfg
    state = ctl.init(jnp.asarray(d.qpos), jnp.asarray(d.qvel))

    @jax.jit
    def tick(st, q, v, fc, t):
        st2, tau, _ = ctl.step(st, q, v, v_ref_W, fc, mode=cfg.mode, params=params)
        return st2, tau, push_force_W(pushes, t, st.planner.yaw_rad, cfg.push_duration_s)

    flags = sim.sensor.from_mujoco(d)
    rec = dict(t_s=[], qpos=[], com_W=[], foot_contact=[], in_ss=[])
    fell = False
    n = int(round(seconds / sim.dt_s))
    for i in range(n):
        t = i * sim.dt_s
        in_ss = bool(state.planner.in_ss)
        state, tau, f_push = tick(state, jnp.asarray(d.qpos), jnp.asarray(d.qvel), flags.foot,
                                  jnp.asarray(t))
        d.ctrl[:] = 0.0
        d.ctrl[sim.info.actuator_ids] = np.asarray(tau)
        d.xfrc_applied[:] = 0.0
        d.xfrc_applied[sim.base_body, :3] = np.asarray(f_push)
        mujoco.mj_step(m, d)
        flags = sim.sensor.from_mujoco(d)
        fell |= bool(d.subtree_com[sim.base_body, 2] < cfg.fall_com_height_m
                     or flags.floor_nonfoot)
        if (i + 1) % cfg.log_every == 0:
            rec["t_s"].append((i + 1) * sim.dt_s)
            rec["qpos"].append(d.qpos.copy())
            rec["com_W"].append(d.subtree_com[sim.base_body].copy())
            rec["foot_contact"].append(np.asarray(flags.foot))
            rec["in_ss"].append(in_ss)
    out = {k: np.asarray(v) for k, v in rec.items()}
    out["fell"] = fell
    return out
