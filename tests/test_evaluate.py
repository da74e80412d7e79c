"""The push-trial evaluator: CSV errors naming row and column, the phase quarter on a hand-made
log, one evaluator trial equal to simulate's result for the same push, and the policy in the
loop driven by MJX and by plain MuJoCo alike."""

import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx import evaluate, simulate
from kangaroo_mjx.evaluation.trials import side_at


def _csv(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, needle", [
    ("force,direction_deg,onset_s\n1,2,3\n", "header must be force_N,direction_deg,onset_s"),
    ("force_N,direction_deg,onset_s\n", "no trials"),
    ("force_N,direction_deg,onset_s\n100,0,2\n100,x,2\n", "row 2, column direction_deg: 'x'"),
    ("force_N,direction_deg,onset_s\n-5,0,2\n", "row 1, column force_N: -5 is outside"),
    ("force_N,direction_deg,onset_s\n100,0,nan\n", "row 1, column onset_s"),
    ("force_N,direction_deg,onset_s\n100,0,2,7\n", "row 1 has 4 values"),
])
def test_bad_trial_files_give_usage_errors(tmp_path, capsys, text, needle):
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--mode", "baseline", "--trials", str(_csv(tmp_path, text))])
    assert e.value.code == 2
    assert needle in capsys.readouterr().err


def test_other_usage_errors(tmp_path, capsys):
    good = str(_csv(tmp_path, "force_N,direction_deg,onset_s\n100,0,2\n"))
    for argv, needle in (
            (["--mode", "baseline", "--trials", str(tmp_path / "none.csv")], "no such file"),
            (["--mode", "baseline", "--policy", "x", "--trials", good], "only with --mode rl"),
            (["--mode", "rl", "--policy", str(tmp_path), "--trials", good], "policy.msgpack"),
            (["--mode", "baseline", "--vref", "3", "--trials", good], "--vref must be in"),
            (["--mode", "rl", "--setup", "learn", "--trials", good], "brings its own controller"),
            (["--mode", "rl", "--policy", "rule", "--set", "planner.f_max_hz=-1", "--trials",
              good], "f_max_hz")):
        with pytest.raises(SystemExit):
            evaluate.main(argv)
        assert needle in capsys.readouterr().err


def test_policy_rule_acts_through_the_named_setup():
    """``--policy rule`` is the capture-region rule on ``--setup``'s controller and ``--set``'s
    changes (the capacity floors of ``learn``, a changed rule setting), a folder keeps its own."""
    from kangaroo_mjx import config as config_lib
    from kangaroo_mjx.policy import DEFAULT_POLICY
    from kangaroo_mjx.region_rule import CaptureRegionRule
    rule = evaluate.load_policy("rule", "learn", ["rule.path_clear_x_m=0.3"])
    assert isinstance(rule, CaptureRegionRule)
    learn = config_lib.resolve("learn")
    assert rule.setup.planner == learn.planner and rule.setup.wbc == learn.wbc
    assert rule.setup.planner.T_ss_floor_s == pytest.approx(0.15)
    assert rule.setup.rule.path_clear_x_m == pytest.approx(0.3)
    assert rule.sim_mode == learn.env.controller_mode
    pol = evaluate.load_policy(None)
    assert pol.path.resolve() == DEFAULT_POLICY.resolve()
    assert evaluate.load_policy(None, "default", ["planner.f_max_hz=4.0"]).setup.planner.f_max_hz \
        == pytest.approx(4.0)


def test_quarter_from_phase_start_and_nominal_duration():
    # DS from 0 to 0.1 s (nominal 0.1 s), SS from 0.1 s (nominal 0.4 s), samples every 10 ms
    t = np.round(np.arange(1, 61) * 0.01, 3)
    ss = t > 0.1 + 1e-9
    T_rem_nom = np.where(ss, 0.5, 0.1) - t
    log = types.SimpleNamespace(t_s=t, in_ss=ss, T_rem_nom_s=T_rem_nom)
    assert evaluate.quarter_at(log, 0.03) == "DS1"
    assert evaluate.quarter_at(log, 0.07) == "DS2"
    assert evaluate.quarter_at(log, 0.2) == "SS1"
    assert evaluate.quarter_at(log, 0.38) == "SS2"
    # the side: the right foot swings (the left one stands) until 0.3 s, then the left one
    log.swing_left = t > 0.3 + 1e-9
    assert [side_at(log, 0.2, d) for d in (90.0, 270.0, 20.0, 160.0, 135.0)] == [
        "stance", "swing", "sagittal", "sagittal", "stance"]
    assert [side_at(log, 0.35, d) for d in (90.0, -90.0)] == ["swing", "stance"]


def test_run_trials_with_every_batch_resumed_builds_no_simulator(monkeypatch):
    # 3 rows in batches of 2: both batches come from ``resume``, in the rows' order, and the
    # simulator (whose construction would raise here) is never built
    from kangaroo_mjx.evaluation import trials

    def no_sim(*a, **k):
        raise AssertionError("the simulation built although every batch was resumed")

    monkeypatch.setattr(trials, "trial_sim", no_sim)
    rows = np.array([[300.0, 0.0, 3.2], [250.0, 90.0, 3.1], [400.0, 180.0, 3.3]])
    resume = {i: dict(row=i) for i in range(3)}
    out = evaluate.run_trials(rows, mode="baseline", batch=2, resume=resume)
    assert out == [dict(row=0), dict(row=1), dict(row=2)]
    # a worker whose batches are all someone else's simulates nothing either
    out = evaluate.run_trials(rows, mode="baseline", batch=2, resume={1: dict(row=1),
                                                                     0: dict(row=0)},
                              worker=(0, 2))
    assert out == [dict(row=0), dict(row=1), None]


@pytest.mark.slow
def test_branched_trials_equal_trials_from_rest_in_one_program():
    """Trials branched from a walk recorded in the trials' own batched program equal the
    same trials walked from rest in that program, record by record (a robot's lanes do not
    depend on where it started its walk); a 0.3 s window keeps it short."""
    rows = np.asarray([[250.0, 90.0, 0.3], [0.0, 0.0, 0.3], [120.0, 180.0, 0.32]])
    kw = dict(mode="baseline", batch=3, sim_kw=dict(recovery_window_s=0.3))
    branched = evaluate.run_trials(rows, start="branch", walk_in_batch=True, **kw)
    rest = evaluate.run_trials(rows, start="rest", chunk_s=0.02, **kw)
    assert branched == rest
    assert [r["onset_s"] for r in rest] == [0.3, 0.3, 0.32]
    assert not rest[1]["fell"] and rest[1]["quarter"] in evaluate.QUARTERS


@pytest.mark.slow
def test_one_trial_equals_simulate(tmp_path, capsys):
    """The same push through simulate (one robot) and through the batched evaluator, walked
    from rest and branched from a recorded walk."""
    f, d, t0 = 250.0, 90.0, 0.6
    simulate.main(["--mode", "baseline", "--seconds", f"{t0 + 3.0}", "--push", f"{f},{d},{t0}",
                   "--json", "--quiet"])
    sim_res = json.loads(capsys.readouterr().out)
    rows = np.asarray([[f, d, t0], [0.0, 0.0, t0]])
    res = evaluate.run_trials(rows, mode="baseline", batch=2)
    # the same trials branched from a recorded walk's states instead of walked from rest, in
    # the first of two batches (sorted by onset), the second one unpushed and one pushed back
    rows4 = np.asarray([[0.0, 0.0, t0 + 0.02], [f, d, t0], [150.0, 180.0, t0 + 0.02],
                        [0.0, 0.0, t0]])
    straight = evaluate.run_trials(rows4, mode="baseline", batch=2, start="branch")
    branched = [straight[1], straight[3]]
    push = sim_res["pushes"][0]
    for r in (res, branched):
        assert r[0]["fell"] == sim_res["fell"]
        assert r[0]["recovered"] == push["recovered"]
        if push["recovered"]:
            assert r[0]["recovery_time_s"] == pytest.approx(push["recovery_time_s"], abs=0.011)
        else:
            assert r[0]["fall_time_s"] == pytest.approx(sim_res["fall_time_s"], abs=0.011)
        assert r[1]["recovered"] and not r[1]["fell"] and r[1]["recovery_time_s"] is None
    assert res[0]["quarter"] in evaluate.QUARTERS
    assert branched[0]["quarter"] == branched[1]["quarter"] == res[0]["quarter"]
    s = evaluate.summary(res)
    assert s["n"] == 2 and sum(q["n"] for q in s["per_quarter"].values()) == 2

    # resumed after its first batch (the earliest onsets, as an interrupted run leaves it):
    # only the second batch is simulated, and the records equal the uninterrupted run's
    simulated = []
    resumed = evaluate.run_trials(rows4, mode="baseline", batch=2, start="branch",
                                  resume={1: straight[1], 3: straight[3]},
                                  on_batch=lambda idx, recs: simulated.extend(idx.tolist()))
    assert sorted(simulated) == [0, 2]
    assert resumed == straight
    # the second of two workers simulates the second batch alone, as the straight run did
    second = evaluate.run_trials(rows4, mode="baseline", batch=2, start="branch",
                                 worker=(1, 2))
    assert second == [straight[0], None, straight[2], None]
    with pytest.raises(ValueError, match="worker must be"):
        evaluate.run_trials(rows4, mode="baseline", worker=(2, 2))


@pytest.mark.slow
def test_policy_in_the_loop_mjx_against_mujoco():
    """The default policy walking 0.6 s from rest, the physics by MJX and by plain MuJoCo
    (``run_mujoco_batch``: two robots in lock step, the second ending at 0.4 s): the same
    actions path (the base within 5 mm) and the same phases, for each robot."""
    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.envs.runners import ChunkRunner, run_mujoco_batch
    from kangaroo_mjx.policy import DEFAULT_POLICY, Policy, PolicyDriver

    pol = Policy.load(DEFAULT_POLICY)
    sim = pol.make_sim()
    driver = PolicyDriver(sim, pol)
    v = jnp.asarray([0.3, 0.0])
    pushes = Pushes.make([])
    _, log, _ = ChunkRunner(sim, chunk_s=0.6, driver=driver).run(
        driver.init(sim.reset()), 0.6, v, pushes)
    two = jax.tree.map(lambda x: jnp.stack([x, x]), pushes)
    refs = run_mujoco_batch(sim, [0.6, 0.4], v, two, driver=driver)
    for ref, seconds in zip(refs, (0.6, 0.4), strict=True):
        n = ref.t_s.size
        assert n == round(seconds / sim.dt_s / sim.cfg.log_every)
        np.testing.assert_allclose(ref.t_s[-1], seconds, atol=1e-6)
        err = np.abs(np.asarray(log.base_W)[:n] - ref.base_W).max()
        assert err < 5e-3, err
        assert np.mean(np.asarray(log.in_ss)[:n] == ref.in_ss) >= 0.95
        np.testing.assert_allclose(np.asarray(log.theta_rad)[:n], ref.theta_rad, atol=0.05)


@pytest.mark.slow
def test_batch_sharded_over_four_cpu_devices_equals_one_device():
    """The same 4 trials (a fall, a recovery, two unpushed) with the batch on one device and
    sharded over 4 forced CPU devices: the same records; a batch of 3 is rounded up to 4."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent("""
        import os, json
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import jax, numpy as np
        from kangaroo_mjx import evaluate
        assert len(jax.devices()) == 4
        rows = np.asarray([[700.0, 90.0, 0.4], [120.0, 0.0, 0.4], [0.0, 0.0, 0.3],
                           [0.0, 0.0, 0.4]])
        one = evaluate.run_trials(rows, mode="baseline", batch=4, devices=jax.devices()[:1])
        four = evaluate.run_trials(rows, mode="baseline", batch=3)
        print(json.dumps([one, four]))
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    one, four = json.loads(r.stdout.strip().splitlines()[-1])
    assert one[0]["fell"] and not one[2]["fell"] and not one[3]["fell"]
    for a, b in zip(one, four, strict=True):
        for k in ("quarter", "recovered", "fell", "self_collision"):
            assert a[k] == b[k], (k, a, b)
        for k in ("fall_time_s", "recovery_time_s"):
            assert (a[k] is None) == (b[k] is None), (k, a, b)
            if a[k] is not None:
                assert a[k] == pytest.approx(b[k], abs=0.011), (k, a, b)


@pytest.mark.slow
def test_paper_mode_trials_branch_from_the_baseline_walk_and_refuse_a_fall_before_the_push():
    """The paper's mode with the nominal parameters cannot walk from rest on this robot (it
    falls at about 1.4 s): from rest its trial at 1.6 s is an error naming the fall, while
    the same trial branched (from the baseline's walk, as training's state bank) walks on."""
    from kangaroo_mjx import config as config_lib
    from kangaroo_mjx.controller import StepSchedule

    rows = np.asarray([[60.0, 90.0, 1.6]])
    params = StepSchedule(f_hz=np.array([1.6]), r_ss=np.array([0.8]), theta_rad=np.zeros(1),
                          t_start_s=np.array([1.6]), t_end_s=np.array([1.9]))
    kw = dict(mode="parametrised", batch=1, params=params, setup=config_lib.resolve("capacity"),
              sim_kw=dict(recovery_window_s=0.2))
    branched = evaluate.run_trials(rows, start="branch", **kw)
    assert not branched[0]["fell"], branched
    with pytest.raises(ValueError, match=r"fell at 1\.\d+ s, before its push \(parametrised"):
        evaluate.run_trials(rows, start="rest", **kw)
    # a walk to branch from that falls is refused as well
    from kangaroo_mjx.evaluation.trials import record_walk, trial_sim

    sim, _ = trial_sim("parametrised", setup=config_lib.resolve("capacity"))
    nominal = jax.tree.map(lambda x: jnp.asarray(x[0]), params).replace(
        t_start_s=jnp.asarray(-1.0), t_end_s=jnp.asarray(-1.0))
    with pytest.raises(ValueError, match=r"walk to branch from fell at about 1\.\d+ s"):
        record_walk(sim, None, jnp.asarray([0.3, 0.0]), 1.6, t_from_s=1.0, params=nominal)
