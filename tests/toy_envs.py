"""A small Brax environment for testing the training loop: the action should be half the
observation (reward ``1 - (a - z / 2)^2``, z ~ U(-1, 1) drawn anew each step), so a policy that
learns raises its return from about 0.7 to about 1 per step within a few dozen iterations."""

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

# a small PPO configuration that learns HalfTarget within a few dozen iterations
TOY = dict(num_envs=8, unroll_length=10, batch_size=8, num_minibatches=4,
           num_updates_per_batch=4, learning_rate=3e-3, entropy_cost=1e-3, reward_scaling=1.0,
           policy_hidden_layer_sizes=[32, 32], value_hidden_layer_sizes=[32, 32],
           # Brax's own initial actor (std softplus(0) + 0.001, its kernel as drawn): the task
           # starts at about 0.7 per step only with a noisy, off-target policy
           init_action_std=0.6941, init_mean_scale=1.0)


def checkpoint_leaves(run_dir):
    """(the leaves of a run's checkpoint in order, its metadata)."""
    import json

    import flax.serialization
    blob = flax.serialization.msgpack_restore((run_dir / "checkpoint.msgpack").read_bytes())
    return [np.asarray(blob["leaves"][k]) for k in sorted(blob["leaves"])], json.loads(
        blob["meta"])


class HalfTarget(Env):
    observation_size = 1
    action_size = 1
    backend = "none"

    def reset(self, rng):
        z = jax.random.uniform(rng, (1,), minval=-1.0, maxval=1.0)
        zero = jnp.zeros(())
        return State(pipeline_state=None, obs=z, reward=zero, done=zero,
                     metrics={"reward/fit": zero}, info={"key": rng})

    def step(self, state, action):
        key, k = jax.random.split(state.info["key"])
        r = 1.0 - (action[0] - 0.5 * state.obs[0]) ** 2
        metrics = dict(state.metrics)
        metrics["reward/fit"] = r
        info = dict(state.info)  # the wrappers' keys stay
        info["key"] = key
        return state.replace(obs=jax.random.uniform(k, (1,), minval=-1.0, maxval=1.0),
                             reward=r, metrics=metrics, info=info)


class HalfTargetPrivileged(HalfTarget):
    """HalfTarget with a dict observation: the actor's ``"state"`` and, for the critic,
    ``"privileged_state"`` (the observation and a constant)."""

    observation_size = {"state": 1, "privileged_state": 2}

    def _wrap(self, st):
        return st.replace(obs={"state": st.obs,
                               "privileged_state": jnp.concatenate([st.obs, jnp.ones(1)])})

    def reset(self, rng):
        return self._wrap(super().reset(rng))

    def step(self, state, action):
        return self._wrap(super().step(state.replace(obs=state.obs["state"]), action))


def build_privileged(cfg):
    """``train.train``'s build_fn for HalfTargetPrivileged."""
    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    env = HalfTargetPrivileged()
    ppo = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ppo"].items()})
    return env, PPOTrainer(env, ppo, episode_length=10, nv=1)


def build(cfg):
    """``train.train``'s build_fn for HalfTarget (episodes of 10 steps)."""
    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    env = HalfTarget()
    ppo = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ppo"].items()})
    return env, PPOTrainer(env, ppo, episode_length=10, nv=1)


class PushThreshold(Env):
    """The push curriculum's bookkeeping without a robot: each step resolves one push in a
    random cell, whose force comes from the cell's level (or the paper's range, for a share
    of them) and which survives where the force is below the cell's capacity ``CAPACITY_N``
    (250 N + 10 N per cell index). A curriculum that holds survival at 50 % moves each level
    to its cell's capacity."""

    observation_size = 1
    action_size = 1
    backend = "none"

    def __init__(self):
        from kangaroo_mjx.envs.push_recovery import N_CELLS, PushRecoveryConfig

        self.cfg = PushRecoveryConfig(push_curriculum=True, curriculum_gain_N=40.0,
                                      curriculum_min_pushes=4, curriculum_spread_N=50.0)
        self.n_cells = N_CELLS
        self.capacity_N = 250.0 + 10.0 * jnp.arange(N_CELLS)

    def reset(self, rng):
        zero = jnp.zeros(())
        info = {"key": rng, "push_level_N": jnp.full((self.n_cells,), 300.0),
                "push_resolved_cell": -jnp.ones((), jnp.int32), "push_resolved_ok": zero,
                "push_resolved_paper": zero}
        return State(pipeline_state=None, obs=jnp.zeros(1), reward=zero, done=zero,
                     metrics={}, info=info)

    def step(self, state, action):
        cfg = self.cfg
        key, k_c, k_p, k_f, k_u = jax.random.split(state.info["key"], 5)
        cell = jax.random.randint(k_c, (), 0, self.n_cells)
        paper = jax.random.uniform(k_p) < cfg.curriculum_paper_share
        force = jnp.where(paper, jax.random.uniform(k_f, (), minval=200.0, maxval=400.0),
                          state.info["push_level_N"][cell] + cfg.curriculum_spread_N
                          * jax.random.uniform(k_u, (), minval=-1.0, maxval=1.0))
        info = dict(state.info)
        info.update(key=key, push_resolved_cell=cell.astype(jnp.int32),
                    push_resolved_ok=(force < self.capacity_N[cell]).astype(jnp.float32),
                    push_resolved_paper=paper.astype(jnp.float32))
        return state.replace(reward=-jnp.mean(action ** 2), info=info)


def build_curriculum(cfg):
    """``train.train``'s build_fn for PushThreshold (episodes of 10 steps)."""
    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    env = PushThreshold()
    ppo = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ppo"].items()})
    return env, PPOTrainer(env, ppo, episode_length=10, nv=1)
