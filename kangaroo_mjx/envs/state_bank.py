"""A bank of walking states recorded once from the baseline controller, sampled at reset.

Starting an episode from rest costs the start-from-rest transient (the first steps, about 2 s,
with the largest lateral deviation of the walk) and, in parametrised mode, does not work at all
(without the baseline's timing adaptation the robot does not start walking). ``record_bank``
instead runs ``n_robots`` robots from perturbed stance keyframes under the baseline controller
(batched, chunked like ``runners.ChunkRunner``), and after ``t_from_s`` snapshots every robot
every ``every_s`` seconds: the ``SimState`` and the ``TickLog`` sample of its last tick (from
which an observation is computed). Robots that fell are left out. ``StateBank.sample(key)``
draws one entry uniformly (an index into the stacked pytree: no simulation at reset).

A bank is saved and loaded as an ``.npz`` of its leaves (``save`` / ``load``, written
atomically), checked against the structure and shapes of the simulation it is loaded for
(``load_for(path, sim)`` builds that structure from the simulation without simulating).
"""

from __future__ import annotations

import json
import logging
import os
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from kangaroo_mjx.cpu_batch import group_vmap
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import SimState, TickLog, WalkingSim
from kangaroo_mjx.validation import check_int, check_range

log = logging.getLogger(__name__)


@struct.dataclass
class StateBank:
    """Recorded walking states (every leaf with a leading axis [N]).

    Attributes:
      state: SimState of each entry.
      log: TickLog sample of each entry's last tick.
    """

    state: SimState
    log: TickLog

    @property
    def size(self) -> int:
        """Number of entries N."""
        return int(jax.tree.leaves(self.state)[0].shape[0])

    def take(self, i):
        """Entry ``i`` ([] int, may be traced): (SimState, TickLog)."""
        return jax.tree.map(lambda a: a[i], (self.state, self.log))

    def sample(self, key):
        """One entry drawn uniformly with ``key``: (SimState, TickLog)."""
        return self.take(jax.random.randint(key, (), 0, self.size))

    def save(self, path) -> pathlib.Path:
        """Write the bank to ``path`` (.npz, compressed: a bank of 560 entries, 8 robots,
        takes 4.4 MB instead of 14 MB, easier to bring to another machine) atomically;
        returns the path."""
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        leaves = jax.tree.leaves(self)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, meta=json.dumps(dict(n_leaves=len(leaves), size=self.size)),
                 **{f"leaf_{k}": np.asarray(x) for k, x in enumerate(leaves)})
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path, like: StateBank) -> StateBank:
        """A bank from ``path``, with the pytree structure of ``like`` (a bank of the same
        simulation, e.g. one entry recorded in the caller's process).

        Raises:
          ValueError: if the file's leaves do not match ``like``'s structure, shapes or dtypes
            (a bank recorded for another model or configuration).
        """
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            leaves = [z[f"leaf_{k}"] for k in range(meta["n_leaves"])]
        ref, treedef = jax.tree.flatten(like)
        if len(leaves) != len(ref):
            raise ValueError(f"{path}: {len(leaves)} arrays, the simulation's state has "
                             f"{len(ref)}: a bank of another configuration")
        for k, (a, r) in enumerate(zip(leaves, ref, strict=True)):
            if a.shape[1:] != r.shape[1:] or a.dtype != r.dtype:
                raise ValueError(f"{path}: array {k} has shape {a.shape} {a.dtype}, the "
                                 f"simulation's is [N, {r.shape[1:]}] {r.dtype}")
        return jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves])

    @classmethod
    def load_for(cls, path, sim: WalkingSim) -> StateBank:
        """``load`` checked against ``sim``'s state and log structure, built without simulating
        (one ``eval_shape`` of a tick): for a bank cached by an earlier process.

        Raises:
          ValueError: as ``load``.
        """
        s = sim.reset()
        dtype = s.ctl.t_s.dtype
        lg = jax.eval_shape(sim.step, s, jnp.zeros(2, dtype), Pushes.make([], 1, dtype))[1]
        like = cls(state=jax.tree.map(lambda x: x[None], s),
                   log=jax.tree.map(lambda x: jax.ShapeDtypeStruct((1,) + x.shape, x.dtype), lg))
        return cls.load(path, like)


def record_bank(sim: WalkingSim, *, n_robots: int = 8, seconds: float = 6.0,
                t_from_s: float = 2.5, every_s: float = 0.02, v_ref_mps: float = 0.3,
                seed: int = 0, dq_rad: float = 0.02, dv_mps: float = 0.05,
                dqd_radps: float = 0.05) -> StateBank:
    """Record walking states of ``sim`` (baseline mode) from perturbed starts.

    Args:
      sim: the simulation (its ``cfg.mode`` must be ``"baseline"``).
      n_robots: robots walked at once.
      seconds: simulated time per robot [s].
      t_from_s: first snapshot time, after the start transient [s].
      every_s: time between snapshots, a multiple of the timestep [s].
      v_ref_mps: forward reference speed [m/s].
      seed: seed of the perturbations.
      dq_rad, dv_mps, dqd_radps: uniform perturbations of the actuated joint angles, the base
        horizontal velocity and the joint velocities of the stance keyframe.

    Returns:
      StateBank of ``n_robots * floor((seconds - t_from_s) / every_s)`` entries at most (the
      robots that fell are left out). Progress lines go to this module's logger (INFO): one
      before the first (compiling) step and one per simulated second.

    Raises:
      ValueError: for a non-baseline simulation or arguments out of range.
    """
    if sim.cfg.mode != "baseline":
        raise ValueError(f"record_bank needs a baseline simulation, got mode {sim.cfg.mode!r}")
    check_int("n_robots", n_robots, 1, 4096)
    check_range("seconds", seconds, 0.0, 600.0, lo_open=True, unit="s")
    check_range("t_from_s", t_from_s, 0.0, seconds, unit="s")
    n_every = int(round(every_s / sim.dt_s))
    if n_every < 1 or abs(n_every * sim.dt_s - every_s) > 1e-9:
        raise ValueError(f"every_s must be a positive multiple of the timestep {sim.dt_s} s, "
                         f"got {every_s}")
    qpos, qvel = sim.perturbed_states(n_robots, np.random.default_rng(seed), dq_rad, dv_mps,
                                      dqd_radps)
    s = sim.reset(qpos, qvel)
    dtype = jnp.result_type(float)
    v = jnp.broadcast_to(jnp.asarray([v_ref_mps, 0.0], dtype), (n_robots, 2))
    none = jax.tree.map(lambda a: jnp.broadcast_to(a, (n_robots,) + a.shape),
                        Pushes.make([], max_pushes=1, dtype=dtype))
    adv = jax.jit(group_vmap(lambda s_, v_, p_: sim.advance(s_, n_every, v_, p_), sim.m.nv))
    n_pre = int(round(t_from_s / sim.dt_s)) // n_every
    n_snap = int(round((seconds - t_from_s) / sim.dt_s)) // n_every
    per_s = max(1, int(round(1.0 / (n_every * sim.dt_s))))
    t0 = time.perf_counter()
    log.info("[state bank] %d robots x %g s, a snapshot every %g s from %g s; compiling the "
             "step (minutes on a CPU)", n_robots, seconds, every_s, t_from_s)
    states, logs = [], []
    for k in range(n_pre + n_snap):
        s, lg = adv(s, v, none)
        if k >= n_pre:
            states.append(s)
            logs.append(lg)
        if (k + 1) % per_s == 0 or k + 1 == n_pre + n_snap:
            log.info("[state bank] t = %5.2f s of %g s  fallen %d/%d  wall %.0f s",
                     (k + 1) * n_every * sim.dt_s, seconds, int(np.asarray(s.fell).sum()),
                     n_robots, time.perf_counter() - t0)
    alive = ~np.asarray(states[-1].fell)
    if not alive.any():
        raise ValueError("every robot fell while the bank was recorded")
    pick = jnp.asarray(np.flatnonzero(alive))

    def stack(*xs):
        return jnp.concatenate([x[pick] for x in xs], 0)

    return StateBank(state=jax.tree.map(stack, *states), log=jax.tree.map(stack, *logs))
