"""Long simulations: compiled chunks of the MJX simulation, and the plain-MuJoCo loop.

``ChunkRunner`` runs a (batched) ``WalkingSim`` in compiled chunks of simulated time (one
compile for all chunks), concatenates their logs and reports progress through ``logging``
(logger ``kangaroo_mjx.envs.runners``; a script shows the lines with ``logging.basicConfig``).
Batched runs go through ``cpu_batch.group_vmap``, so large batches do not hit jaxlib 0.10's
CPU LAPACK hang. ``run_mujoco`` drives the same controller with plain MuJoCo (the C engine),
one robot in a Python loop, as the engine cross-check; ``run_mujoco_batch`` does the same for
N robots in lock step, the controller and policy batched (one jitted call per tick for all).
"""

from __future__ import annotations

import logging
import math
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from kangaroo_mjx.controller import StepParams
from kangaroo_mjx.cpu_batch import group_vmap
from kangaroo_mjx.envs.pushes import Pushes, push_force_W, push_wrench_W
from kangaroo_mjx.envs.walking_sim import SimState, TickLog, WalkingSim, tick_log
from kangaroo_mjx.validation import check_int, check_range

log = logging.getLogger(__name__)


class ChunkRunner:
    """Runs a (batched) simulation in compiled chunks of ``chunk_s`` and concatenates the logs.

    Args:
      sim: WalkingSim.
      chunk_s: seconds of simulated time per compiled call (one compile for all chunks).
      batched: vmap over a leading batch axis of state, v_ref, pushes and params.
      driver: None for the controller alone, or a ``policy.PolicyDriver`` (a policy sets the
        step parameters; the state is then its ``PolicyCarry``, whose ``sim`` is the
        SimState). Chunks are whole policy steps.
    """

    def __init__(self, sim: WalkingSim, chunk_s: float = 1.0, batched: bool = False,
                 driver=None):
        step = sim.cfg.log_every if driver is None else driver.ticks
        n = int(round(chunk_s / sim.dt_s))
        self.n_ticks = max(step, n - n % step)
        self.sim = sim
        self.batched = batched
        rollout = sim.rollout if driver is None else driver.rollout

        def chunk(s, v, p, a):
            return rollout(s, self.n_ticks, v, p, a)

        # batched: a vmap, in groups of lanes on the CPU (cpu_batch: jaxlib 0.10's LAPACK hang)
        self._chunk = jax.jit(group_vmap(chunk, sim.m.nv) if batched else chunk)

    def run(self, s: SimState, seconds: float, v_ref_W, pushes: Pushes,
            params: StepParams | None = None, *, label: str = "sim",
            on_chunk=None, until=None, progress_every: int = 1
            ) -> tuple[SimState, TickLog, dict]:
        """Simulate ``seconds`` (rounded up to whole chunks); returns (state, log, timing).

        ``s`` is a SimState, or a ``PolicyCarry`` when the runner has a driver.

        The log's time axis is the last (batched) or first axis. ``timing`` holds
        ``first_chunk_s`` (the first chunk's wall time, its compile included), ``wall_s`` and
        ``ticks``. After each chunk a progress line goes to this module's logger (INFO, with
        ``label``; with ``progress_every`` = k > 1 only after the first, every k-th and the
        last chunk), and ``on_chunk(i, n_chunks, state)``, if given, is called with the chunk
        number ``i`` (1-based) and the state reached, e.g. to save partial results.
        ``until(state) -> bool``, if given, ends the run early after the first chunk at which
        it returns True (e.g. once every robot of a batch has fallen); the log then ends there.
        """
        check_range("seconds", seconds, 0.0, 3600.0, lo_open=True, unit="s")
        check_int("progress_every", progress_every, 1, 10**9)
        n_chunks = int(math.ceil(seconds / (self.n_ticks * self.sim.dt_s) - 1e-9))
        logs, t0 = [], time.perf_counter()
        first = None
        for i in range(n_chunks):
            tc = time.perf_counter()
            s, lg = self._chunk(s, v_ref_W, pushes, params)
            sim_s = getattr(s, "sim", s)  # a PolicyCarry holds the SimState
            jax.block_until_ready(sim_s.fell)
            logs.append(jax.tree.map(np.asarray, lg))
            if first is None:
                first = time.perf_counter() - tc
            if on_chunk is not None:
                on_chunk(i + 1, n_chunks, s)
            if log.isEnabledFor(logging.INFO) and (i == 0 or i + 1 == n_chunks
                                                   or (i + 1) % progress_every == 0):
                fell = np.asarray(sim_s.fell)
                log.info("[%s] t = %6.2f s  chunk %d/%d  fallen %d/%d  wall %7.1f s", label,
                         float(np.max(np.asarray(sim_s.ctl.t_s))), i + 1, n_chunks,
                         int(fell.sum()), fell.size, time.perf_counter() - t0)
            if until is not None and i + 1 < n_chunks and bool(until(s)):
                log.info("[%s] stopped after chunk %d/%d: nothing left to simulate", label,
                         i + 1, n_chunks)
                n_chunks = i + 1
                break
        axis = 1 if self.batched else 0
        out = jax.tree.map(lambda *a: np.concatenate(a, axis=axis), *logs)
        wall = time.perf_counter() - t0
        return s, out, dict(first_chunk_s=first, wall_s=wall, ticks=n_chunks * self.n_ticks)


def mujoco_step(sim: WalkingSim, d: mujoco.MjData, tau, f_push_W):
    """One plain-MuJoCo tick of one robot: ``tau`` on its actuators, the push on its base,
    ``mj_step``, then its events read as ``WalkingSim`` reads them.

    Args:
      sim: WalkingSim (its model, actuator and base ids, contact sensor, ``SimConfig``).
      d: the robot's MjData, stepped in place.
      tau: [nu] joint torques [Nm] (or forces [N]) in the controller's actuator order.
      f_push_W: [3] push force on the base body, world frame [N].

    Returns:
      (flags, fell, self_collision): the ``ContactFlags`` after the step; whether the robot
      has fallen at this tick (a non-finite state, the CoM below ``fall_com_height_m``, or a
      non-foot body on the floor) and whether two of its bodies touch.
    """
    d.ctrl[:] = 0.0
    d.ctrl[sim.info.actuator_ids] = tau
    b = sim.base_body
    d.xfrc_applied[:] = 0.0
    d.xfrc_applied[b] = np.asarray(push_wrench_W(f_push_W, sim.cfg.push_point, d.xipos[b],
                                                 d.xpos[b], d.subtree_com[b]))
    mujoco.mj_step(sim.m, d)
    flags = sim.sensor.from_mujoco(d)
    finite = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
    fell = bool(not finite or d.subtree_com[sim.base_body, 2] < sim.cfg.fall_com_height_m
                or bool(flags.floor_nonfoot))
    return flags, fell, bool(flags.self_collision)


def run_mujoco(sim: WalkingSim, seconds: float, v_ref_W, pushes: Pushes, qpos=None, qvel=None,
               params: StepParams | None = None, driver=None,
               timing: dict | None = None) -> TickLog:
    """Plain-MuJoCo rollout of the same controller (one robot, a Python loop; slow).

    The engine check of the MJX simulation: the controller (and, with ``driver``, a
    ``policy.PolicyDriver``'s policy every ``driver.ticks`` ticks, from the same observation)
    is the same jitted code, the physics is MuJoCo's C engine (``mj_step``), and falls and
    self-collisions are detected as ``WalkingSim`` detects them. The run stops at the first log
    sample after a fall (as the MJX simulation freezes a fallen robot).

    ``timing``, if given, receives ``first_tick_s`` (the wall time of the first tick, its
    compiles included), ``wall_s`` and ``ticks``.

    Returns:
      TickLog of numpy arrays with a leading time axis, one sample every ``log_every`` ticks
      (``evaluation.metrics.summarize`` reads it as it reads an MJX log).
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
    dtype = state.t_s.dtype
    v_ref = jnp.asarray(v_ref_W, dtype)

    @jax.jit
    def tick(st, q, v, fc, t, prm):
        st2, tau, info = ctl.step(st, q, v, v_ref, fc, mode=cfg.mode, params=prm)
        return st2, tau, info, push_force_W(pushes, t, st.planner.yaw_rad, cfg.push_duration_s)

    sample = jax.jit(tick_log)
    if driver is not None:
        if params is not None:
            raise ValueError("run_mujoco: with a driver the policy chooses the step parameters; "
                             "params must be None")
        sole_ids = list(driver.env.sole_site_ids)

        @jax.jit
        def act(planner, soles, qv, lg, prev):
            a = driver.applied_action(driver.env.observe_arrays(planner, soles, qv, lg, prev))
            return a, driver.env.step_params(a)

        nominal = jax.jit(driver.env.step_params)

    flags = sim.sensor.from_mujoco(d)
    logs, last = [], None
    fell = coll = False
    prev_a = jnp.zeros(3, dtype)
    every = cfg.log_every
    n = int(round(seconds / sim.dt_s))
    t0 = time.perf_counter()
    for i in range(n):
        if i == 1 and timing is not None:
            timing["first_tick_s"] = time.perf_counter() - t0
        t = i * sim.dt_s
        if driver is not None and i % driver.ticks == 0:
            if last is None:  # the first policy step applies action 0, as PolicyDriver's does
                params = nominal(prev_a)
            else:
                prev_a, params = act(state.planner, jnp.asarray(d.site_xpos[sole_ids], dtype),
                                     jnp.asarray(d.qvel, dtype), last, prev_a)
        planner_before = state.planner
        state, tau, info, f_push = tick(state, jnp.asarray(d.qpos, dtype),
                                        jnp.asarray(d.qvel, dtype), jnp.asarray(flags.foot),
                                        jnp.asarray(t, dtype), params)
        flags, fell_now, coll_now = mujoco_step(sim, d, np.asarray(tau), np.asarray(f_push))
        fell |= fell_now
        coll |= coll_now
        at_sample = (i + 1) % every == 0
        if at_sample or (driver is not None and (i + 1) % driver.ticks == 0):
            last = sample(jnp.asarray((i + 1) * sim.dt_s, dtype), jnp.asarray(d.qpos, dtype),
                          jnp.asarray(d.subtree_com[sim.base_body], dtype), info,
                          planner_before, jnp.asarray(flags.foot), jnp.asarray(fell),
                          jnp.asarray(coll), f_push)
        if at_sample:
            logs.append(jax.tree.map(np.asarray, last))
            if fell:
                break
    if timing is not None:
        timing.update(wall_s=time.perf_counter() - t0, ticks=i + 1)
    return jax.tree.map(lambda *a: np.stack(a), *logs)



def run_mujoco_batch(sim: WalkingSim, seconds, v_ref_W, pushes: Pushes, driver=None,
                     label: str = "mujoco", timing: dict | None = None, params=None) -> list:
    """Plain-MuJoCo rollouts of N robots in lock step: the engine check at the cost of one.

    The same closed loop as ``run_mujoco`` (every robot starts at rest from the stance
    keyframe), with the controller, the log sample and (with ``driver``) the policy jitted and
    vmapped over the N robots, one call per tick for all of them; the physics is one
    ``mj_step`` per robot (MuJoCo's C engine) and the events are read from each ``MjData`` as
    ``run_mujoco`` reads them. A robot stops being stepped at its fall or at its own end time
    (its log stops at the first sample after either); the run stops when every robot has.

    Args:
      sim: WalkingSim (its model, controller and ``SimConfig``).
      seconds: [N] simulated time per robot [s] (or one value for all).
      v_ref_W: [2] reference walking velocity [m/s], shared.
      pushes: ``Pushes`` with leaves [N, P] (a row of push slots per robot).
      driver: None, or a ``policy.PolicyDriver`` (its policy sets every robot's step
        parameters every ``driver.ticks`` ticks; the first step applies action 0).
      params: without a driver, the step parameters of a parametrised simulation, one per
        robot (``StepParams`` or ``StepSchedule`` with leaves [N]).
      label: prefix of the progress lines (INFO, this module's logger, every simulated second).
      timing: if given, receives ``first_tick_s`` (the first tick's wall time, its compiles
        included), ``wall_s`` and ``ticks``.

    Returns:
      A list of N ``TickLog`` of numpy arrays, each with a leading time axis (one sample every
      ``log_every`` ticks), as ``run_mujoco`` returns for one robot.

    Raises:
      ValueError: if ``seconds`` and the pushes' rows differ in number, or a time is not in
        (0, 3600] s.
    """
    if driver is not None and params is not None:
        raise ValueError("run_mujoco_batch: with a driver the policy chooses the step "
                         "parameters; params must be None")
    n = int(np.asarray(pushes.force_N).shape[0])
    secs = np.broadcast_to(np.asarray(seconds, float), (n,)) if np.ndim(seconds) == 0 \
        else np.asarray(seconds, float)
    if secs.shape != (n,):
        raise ValueError(f"seconds: one value or one per robot ({n}), got shape {secs.shape}")
    for s_ in secs:
        check_range("seconds", float(s_), 0.0, 3600.0, lo_open=True, unit="s")
    m, ctl, cfg = sim.m, sim.ctl, sim.cfg
    q0, v0 = sim.keyframe_state()
    datas = []
    for _ in range(n):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = q0, v0
        mujoco.mj_forward(m, d)
        datas.append(d)
    state = jax.vmap(lambda q, v: ctl.init(q, v))(jnp.asarray(np.stack([d.qpos for d in datas])),
                                                  jnp.asarray(np.stack([d.qvel for d in datas])))
    dtype = state.t_s.dtype
    v_ref = jnp.asarray(v_ref_W, dtype)

    def tick1(st, q, v, fc, t, prm, p):
        st2, tau, info = ctl.step(st, q, v, v_ref, fc, mode=cfg.mode, params=prm)
        return st2, tau, info, push_force_W(p, t, st.planner.yaw_rad, cfg.push_duration_s)

    tick = jax.jit(group_vmap(tick1, m.nv))
    sample = jax.jit(jax.vmap(tick_log))
    if driver is not None:
        sole_ids = list(driver.env.sole_site_ids)

        def act1(planner, soles, qv, lg, prev):
            a = driver.applied_action(driver.env.observe_arrays(planner, soles, qv, lg, prev))
            return a, driver.env.step_params(a)

        act = jax.jit(jax.vmap(act1))
        prev_a = jnp.zeros((n, 3), dtype)
        params = jax.jit(jax.vmap(driver.env.step_params))(prev_a)
    every = cfg.log_every
    n_ticks = np.round(secs / sim.dt_s).astype(int)
    active = np.ones(n, bool)  # still stepped
    ended_at = np.full(n, -1)  # index of the last log sample kept per robot
    fell = np.zeros(n, bool)
    coll = np.zeros(n, bool)
    flags = [sim.sensor.from_mujoco(d) for d in datas]
    samples, last = [], None
    t0 = time.perf_counter()
    for i in range(int(n_ticks.max())):
        if i == 1 and timing is not None:
            timing["first_tick_s"] = time.perf_counter() - t0
        t = i * sim.dt_s
        if driver is not None and i % driver.ticks == 0 and last is not None:
            prev_a, params = act(state.planner, jnp.asarray(
                np.stack([d.site_xpos[sole_ids] for d in datas]), dtype),
                jnp.asarray(np.stack([d.qvel for d in datas]), dtype), last, prev_a)
        planner_before = state.planner
        q = jnp.asarray(np.stack([d.qpos for d in datas]), dtype)
        v = jnp.asarray(np.stack([d.qvel for d in datas]), dtype)
        fc = _foot_flags(flags)
        state, tau, info, f_push = tick(state, q, v, fc, jnp.full((n,), t, dtype), params,
                                        pushes)
        tau, f_push = np.asarray(tau), np.asarray(f_push)
        for k in np.nonzero(active)[0]:
            flags[k], fell_now, coll_now = mujoco_step(sim, datas[k], tau[k], f_push[k])
            fell[k] |= fell_now
            coll[k] |= coll_now
        at_sample = (i + 1) % every == 0
        if at_sample or (driver is not None and (i + 1) % driver.ticks == 0):
            last = sample(jnp.full((n,), (i + 1) * sim.dt_s, dtype),
                          jnp.asarray(np.stack([d.qpos for d in datas]), dtype),
                          jnp.asarray(np.stack([d.subtree_com[sim.base_body] for d in datas]),
                                      dtype), info, planner_before, _foot_flags(flags),
                          jnp.asarray(fell), jnp.asarray(coll), jnp.asarray(f_push, dtype))
        if at_sample:
            samples.append(jax.tree.map(np.asarray, last))
            stop = active & (fell | (i + 1 >= n_ticks))
            ended_at[stop] = len(samples) - 1
            active &= ~stop
            if (i + 1) % 1000 == 0 and log.isEnabledFor(logging.INFO):
                log.info("[%s] t = %6.2f s  running %d/%d  fallen %d  wall %7.1f s", label,
                         (i + 1) * sim.dt_s, int(active.sum()), n, int(fell.sum()),
                         time.perf_counter() - t0)
            if not active.any():
                break
    if timing is not None:
        timing.update(wall_s=time.perf_counter() - t0, ticks=i + 1)
    ended_at[ended_at < 0] = len(samples) - 1
    return [jax.tree.map(lambda *a, k=k: np.stack([x[k] for x in a]), *samples[:ended_at[k] + 1])
            for k in range(n)]


def _foot_flags(flags) -> jax.Array:
    """[N, 2] bool foot-contact flags of a list of ``ContactFlags`` (one per robot)."""
    return jnp.asarray(np.stack([np.asarray(f.foot) for f in flags]))
