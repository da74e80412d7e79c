"""A small Brax environment for testing the training loop: the action should be half the
observation (reward ``1 - (a - z / 2)^2``, z ~ U(-1, 1) drawn anew each step), so a policy that
learns raises its return from about 0.7 to about 1 per step within a few dozen iterations."""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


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
