"""training.imitation and ppo.init_policy: the actor fitted to a known teacher reproduces it,
the fitted folder loads as a policy, and a PPO run started from it acts as that policy from its
first step; a folder made for another controller mode or settings is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from kangaroo_mjx.envs.push_recovery import OBS_NAMES
from kangaroo_mjx.policy import Policy, save_policy
from kangaroo_mjx.training import train
from kangaroo_mjx.training.imitation import fit_actor
from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer, initial_policy_params

SMALL = ["ppo.policy_hidden_layer_sizes=[64, 64]", "ppo.value_hidden_layer_sizes=[16, 16]",
         "ppo.num_envs=8", "ppo.batch_size=8", "ppo.num_minibatches=2", "ppo.unroll_length=4",
         "env.controller_mode=parametrised_qp"]
N_OBS = len(OBS_NAMES)


def _teacher(obs):
    """A smooth teacher with a range like the rule's: theta from two observation entries."""
    return np.stack([np.zeros(len(obs)), np.zeros(len(obs)),
                     0.9 * np.tanh(2.0 * obs[:, 3] - obs[:, 7])], -1).astype(np.float32)


def _data(n, seed):
    rng = np.random.default_rng(seed)
    scale = np.linspace(0.05, 2.0, N_OBS)  # entries of very different sizes, as observed
    return (rng.normal(size=(n, N_OBS)) * scale + 0.3).astype(np.float32)


class Obs25(Env):
    """An environment with the policy's observation and action sizes (for the trainer)."""

    observation_size = N_OBS
    action_size = 3
    backend = "none"

    def reset(self, rng):
        zero = jnp.zeros(())
        return State(pipeline_state=None, obs=jax.random.normal(rng, (N_OBS,)), reward=zero,
                     done=zero, metrics={}, info={"key": rng})

    def step(self, state, action):
        key, k = jax.random.split(state.info["key"])
        info = dict(state.info, key=key)
        return state.replace(obs=jax.random.normal(k, (N_OBS,)),
                             reward=-jnp.sum(action ** 2), info=info)


def _trainer(cfg):
    ppo = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg["ppo"].items()})
    return PPOTrainer(Obs25(), ppo, episode_length=10, nv=1, devices=jax.devices()[:1])


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    cfg = train.resolve_config("cpu", SMALL, setup="capacity")
    tr = _trainer(cfg)
    p0 = initial_policy_params(tr.networks.policy_network.init(jax.random.PRNGKey(1)), 0.15, 0.01)
    obs = _data(4096, 0)
    norm, params, losses = fit_actor(tr.networks, p0, obs, _teacher(obs), std0=0.15, epochs=40,
                                     key=jax.random.PRNGKey(2))
    path = save_policy(tmp_path_factory.mktemp("pol") / "bc", norm, params, cfg,
                       dict(kind="imitation"))
    return cfg, path, losses


def test_fitted_actor_reproduces_the_teacher_on_new_states(fitted):
    _, path, losses = fitted
    assert losses[-1] < 0.1 * losses[0]
    pol = Policy.load(path)
    obs = _data(1000, 7)
    a = np.asarray(pol.act(jnp.asarray(obs)))
    err = np.abs(a - _teacher(obs))
    assert err[:, :2].max() < 0.05
    assert err[:, 2].mean() < 0.05, err[:, 2].mean()


def test_ppo_started_from_the_folder_acts_as_the_folder_policy(fitted):
    cfg, path, _ = fitted
    cfg2 = train.resolve_config("cpu", SMALL + [f"ppo.init_policy={path}"], setup="capacity")
    tr = _trainer(cfg2)
    ts = train.start_from_policy(tr, tr.init(), cfg2)
    obs = jnp.asarray(_data(64, 3))
    a_run = np.asarray(tr.policy(ts)(obs, jax.random.PRNGKey(0))[0])
    a_pol = np.asarray(Policy.load(path).act(obs))
    np.testing.assert_allclose(a_run, a_pol, atol=1e-5)
    # and the run's own critic and optimiser are fresh: its first iteration runs
    ts2, m = tr.iteration(ts)
    assert int(ts2.iteration) == 1 and np.isfinite(float(m["total_loss"]))


def test_a_folder_of_another_controller_mode_is_refused(fitted):
    _, path, _ = fitted
    cfg3 = train.resolve_config("cpu", SMALL[:-1] + ["env.controller_mode=parametrised",
                                                     f"ppo.init_policy={path}"],
                                setup="capacity")
    tr = _trainer(cfg3)
    with pytest.raises(ValueError, match="controller_mode"):
        train.start_from_policy(tr, tr.init(), cfg3)
    cfg4 = train.resolve_config("cpu", SMALL + ["ppo.init_policy=/no/such/policy"],
                                setup="capacity")
    with pytest.raises(ValueError, match="init_policy"):
        train.start_from_policy(tr, tr.init(), cfg4)


def test_controller_settings_are_compared_as_settings(fitted, tmp_path):
    """Other controller settings are refused; a folder written before a config field existed
    (its section lacks the key) counts at that field's default and is accepted."""
    import json
    import shutil

    _, path, _ = fitted
    cfg5 = train.resolve_config("cpu", SMALL + ["controller.swing_apex_m=0.08",
                                                f"ppo.init_policy={path}"], setup="capacity")
    tr = _trainer(cfg5)
    with pytest.raises(ValueError, match="other controller settings"):
        train.start_from_policy(tr, tr.init(), cfg5)
    old = tmp_path / "old"
    shutil.copytree(path, old)
    conf = json.loads((old / "config.json").read_text())
    assert conf["controller"].pop("touchdown_min_frac") == 0.5
    (old / "config.json").write_text(json.dumps(conf))
    cfg6 = train.resolve_config("cpu", SMALL + [f"ppo.init_policy={old}"],
                                setup="capacity")
    train.start_from_policy(tr, tr.init(), cfg6)  # no error


@pytest.mark.parametrize("arg, msg", [("rule.bogus=1", "rule has no field 'bogus'"),
                                      ("rule.path_clear_x_m=5", "path_clear_x_m must lie in"),
                                      ("rule.path_clear_y_m=wide", "takes a number")])
def test_cli_refuses_a_bad_rule_setting_before_simulating(arg, msg, tmp_path, capsys):
    from kangaroo_mjx.training.imitation import main

    with pytest.raises(SystemExit) as e:
        main(["--out", str(tmp_path / "p"), "--set", arg])
    assert e.value.code == 2 and msg in capsys.readouterr().err
    assert not (tmp_path / "p").exists()
