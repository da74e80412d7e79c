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


def build(cfg):
    """``train.train``'s build_fn for HalfTarget (episodes of 10 steps)."""
    from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer

    env = HalfTarget()
    ppo = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ppo"].items()})
    return env, PPOTrainer(env, ppo, episode_length=10, nv=1)
