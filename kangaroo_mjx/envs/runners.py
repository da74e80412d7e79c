"""Long simulations: compiled chunks of the MJX simulation, and the plain-MuJoCo loop.

``ChunkRunner`` runs a (batched) ``WalkingSim`` in compiled chunks of simulated time (one
compile for all chunks), concatenates their logs and reports progress through ``logging``
(logger ``kangaroo_mjx.envs.runners``; a script shows the lines with ``logging.basicConfig``).
Batched runs go through ``cpu_batch.group_vmap``, so large batches do not hit jaxlib 0.10's
CPU LAPACK hang. ``run_mujoco`` drives the same controller with plain MuJoCo (the C engine),
one robot in a Python loop, as the engine cross-check.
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
from kangaroo_mjx.envs.pushes import Pushes, push_force_W
from kangaroo_mjx.envs.walking_sim import SimState, TickLog, WalkingSim
from kangaroo_mjx.validation import check_range

log = logging.getLogger(__name__)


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
            params: StepParams | None = None, *, label: str = "sim",
            on_chunk=None) -> tuple[SimState, TickLog, dict]:
        """Simulate ``seconds`` (rounded up to whole chunks); returns (state, log, timing).

        The log's time axis is the last (batched) or first axis. ``timing`` holds
        ``first_chunk_s`` (the first chunk's wall time, its compile included), ``wall_s`` and
        ``ticks``. After each chunk a progress line goes to this module's logger (INFO, with
        ``label``), and ``on_chunk(i, n_chunks, state)``, if given, is called with the chunk
        number ``i`` (1-based) and the state reached, e.g. to save partial results.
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
            if log.isEnabledFor(logging.INFO):
                fell = np.asarray(s.fell)
                log.info("[%s] t = %6.2f s  chunk %d/%d  fallen %d/%d  wall %7.1f s", label,
                         float(np.max(np.asarray(s.ctl.t_s))), i + 1, n_chunks,
                         int(fell.sum()), fell.size, time.perf_counter() - t0)
        axis = 1 if self.batched else 0
        out = jax.tree.map(lambda *a: np.concatenate(a, axis=axis), *logs)
        wall = time.perf_counter() - t0
        return s, out, dict(first_chunk_s=first, wall_s=wall, ticks=n_chunks * self.n_ticks)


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
