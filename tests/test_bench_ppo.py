"""experiments.bench_ppo: the profile of one PPO iteration runs its parts on a toy trainer, and
the parts it times (``PPOTrainer._collect`` and ``_update``) compose to the iteration that
training runs (to float64 rounding: the iteration is one jitted program)."""

import json

import jax
import numpy as np
import pytest
from toy_envs import TOY, build

from experiments import bench_ppo
from kangaroo_mjx.training import train


def _toy_cfg():
    return train.resolve_config("cpu", [f"ppo.{k}={json.dumps(v)}" for k, v in TOY.items()])


def test_collect_then_update_is_the_iteration():
    _, trainer = build(_toy_cfg())
    ts = trainer.init()
    new, _ = trainer.iteration(ts)
    k_sgd, k_unroll, _ = jax.random.split(ts.key, 3)
    env_state, data = trainer._collect(ts, k_unroll)
    normalizer, opt_state, params, actor_on, _ = trainer._update(ts, data, k_sgd)
    for a, b in zip(jax.tree.leaves((new.params, new.normalizer, new.opt_state,
                                     new.env_state.obs)),
                    jax.tree.leaves((params, normalizer, opt_state, env_state.obs)),
                    strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-12)
    assert bool(actor_on)
    n = trainer.cfg.batch_size * trainer.cfg.num_minibatches
    assert data.reward.shape == (n, trainer.cfg.unroll_length)


def test_profile_times_every_part_and_reports_after_each():
    seen = []
    out = bench_ppo.profile(_toy_cfg(), repeats=1, warmups=0, settle=1,
                            build_fn=lambda cfg, _: build(cfg),
                            on_part=lambda o: seen.append(sorted(o)))
    for k in ("iteration_compile_s", "env_only_s", "unroll_s", "update_s", "iteration_s"):
        assert out[k] > 0, (k, out)
    steps = TOY["batch_size"] * TOY["num_minibatches"] * TOY["unroll_length"]
    assert out["steps_per_iteration"] == steps
    np.testing.assert_allclose(out["policy_steps_per_s"], steps / out["iteration_s"])
    np.testing.assert_allclose(out["ratio"], out["env_only_s"] / out["iteration_s"])
    # one report per part, each holding the parts before it
    assert len(seen) == 5 and all(set(a) < set(b) for a, b in zip(seen[:-1], seen[1:], strict=True))
    assert "update_s" in seen[3] and "update_s" not in seen[2]


@pytest.mark.parametrize("kw, match", [(dict(settle=0), "settle"), (dict(repeats=0), "repeats")])
def test_profile_refuses_bad_counts_before_building(kw, match):
    def never(cfg, _):
        raise AssertionError("built")

    args = dict(repeats=1, warmups=0, settle=1) | kw
    with pytest.raises(ValueError, match=match):
        bench_ppo.profile(_toy_cfg(), build_fn=never, **args)
