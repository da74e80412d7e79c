"""config: the setup's sections, the presets, one override syntax for every command line, and
the round trip a policy folder relies on; validation's checks name the argument."""

import dataclasses
import json

import pytest

from kangaroo_mjx import config as C
from kangaroo_mjx.controller import default_planner_config, default_wbc_config
from kangaroo_mjx.robot import RobotInfo, load_model, step_region
from kangaroo_mjx.validation import check_bool, check_choice, check_int, check_range

INFO = RobotInfo.from_model(load_model())


def test_base_is_the_models_configs_and_presets_differ_where_named():
    base = C.paper_base(INFO)
    assert base.planner == default_planner_config(INFO)
    assert base.wbc == default_wbc_config(INFO, com_height_m=base.planner.com_height_m)
    assert base.wbc.leg_clear_m == 0.02 and base.env.controller_mode == "parametrised_qp"
    paper = C.resolve("paper")
    assert paper.env.controller_mode == "parametrised" and paper.wbc.leg_clear_m is None
    assert (paper.planner, paper.controller, paper.rule) == (base.planner, base.controller,
                                                             base.rule)
    # capacity: the region of robot.step_region, the floors and f range, the re-planned swing
    cap = C.resolve("capacity")
    region = step_region(INFO)
    assert {k: getattr(cap.planner, k) for k in region} == region
    assert (cap.planner.T_ss_floor_s, cap.planner.T_ds_floor_s, cap.planner.f_max_hz) == (
        0.15, 0.02, 5.0)
    assert cap.controller.swing_replan and not base.controller.swing_replan
    assert (cap.wbc, cap.env, cap.rule) == (base.wbc, base.env, base.rule)
    assert cap.planner.T_ss_min_s == base.planner.T_ss_min_s  # the baseline's cycle: the paper's
    # learn: capacity's controller, the training task; learn_parametrised: in the paper's mode;
    # learn_residual: acting around the rule
    learn, res = C.resolve("learn"), C.resolve("learn_residual")
    par = C.resolve("learn_parametrised")
    assert (learn.planner, learn.wbc, learn.controller) == (cap.planner, cap.wbc, cap.controller)
    assert (learn.env.dcm_error, learn.env.colli_ends_episode, learn.env.push_curriculum,
            learn.env.privileged_critic, learn.env.action_mode) == (
        "residual", False, True, True, "direct")
    assert learn.env.controller_mode == "parametrised_qp"
    assert res == dataclasses.replace(
        learn, env=dataclasses.replace(learn.env, action_mode="rule_residual"))
    assert par == dataclasses.replace(
        learn, env=dataclasses.replace(learn.env, controller_mode="parametrised"))
    # the default: learn_parametrised (the default policy's setup)
    assert C.resolve() == C.defaults(INFO) == par
    with pytest.raises(ValueError, match="preset must be one of"):
        C.resolve("fast")


def test_overrides_reach_every_section_and_nested_fields():
    su = C.resolve("default", ["planner.T_ss_min_s=0.2", "wbc.solver.max_iter=60",
                               "wbc.leg_clear_m=null", "controller.swing_apex_m=0.08",
                               "env.controller_mode=parametrised", "rule.n_angles=31",
                               "planner.solver.loop=fixed"])
    assert su.planner.T_ss_min_s == 0.2 and su.wbc.solver.max_iter == 60
    assert su.wbc.leg_clear_m is None and su.controller.swing_apex_m == 0.08
    assert su.env.controller_mode == "parametrised" and su.rule.n_angles == 31
    assert su.planner.solver.loop == "fixed"
    assert isinstance(C.resolve("default", ["planner.T_ss_max_s=2"]).planner.T_ss_max_s, float)


@pytest.mark.parametrize("text, msg", [
    ("planner.T_ss_min_s", "expected SECTION.KEY=VALUE"),
    ("ppo.learning_rate=1", "SECTION one of"),
    ("wbc.nope=1", "wbc has no field 'nope'"),
    ("planner.T_ss_min_s=\"a\"", "planner.T_ss_min_s takes a number"),
    ("planner.T_ss_min_s=true", "takes a value like"),
    ("planner.T_ss_min_s=-1", r"T_ss_min_s must lie in \[0.001, 10.0\] s"),
    ("wbc.mu=2.0.x", "takes a number"),
    ("wbc.mu.x=1", "wbc.mu is not a nested config"),
    ("wbc.solver.start=\"warm\"", "start must be one of"),
])
def test_bad_overrides_name_the_override(text, msg):
    with pytest.raises(ValueError, match=msg):
        C.resolve("default", [text])


def test_to_dict_round_trip_and_missing_fields_take_defaults():
    su = C.resolve("default", ["planner.T_ss_min_s=0.2", "wbc.solver.max_iter=60"])
    d = json.loads(json.dumps(su.to_dict()))  # JSON-able
    assert C.Setup.from_dict(d) == su
    del d["planner"]["T_ss_max_s"], d["rule"]
    back = C.Setup.from_dict(d)
    assert back.planner.T_ss_max_s == C.resolve().planner.T_ss_max_s
    assert back.planner.T_ss_min_s == 0.2 and back.rule == su.rule
    # a recording made before solver polishing existed runs without it, as it was made; one
    # that records it keeps its value
    assert su.wbc.solver.polish == C.resolve().wbc.solver.polish > 0
    del d["wbc"]["solver"]["polish"]
    assert C.Setup.from_dict(d).wbc.solver.polish == 0
    assert C.Setup.from_dict(d).wbc.solver.max_iter == 60
    assert C.Setup.from_dict(su.to_dict()).wbc.solver.polish == su.wbc.solver.polish
    with pytest.raises(ValueError, match="unknown config sections"):
        C.Setup.from_dict({"optimizer": {}})
    with pytest.raises(ValueError, match="unknown fields"):
        C.Setup.from_dict({"planner": {"T_min": 0.1}})


def test_sim_builds_the_setups_controller():
    su = C.resolve("default", ["planner.T_ss_min_s=0.2"])
    sim = su.sim(mode="baseline", max_pushes=2)
    assert sim.ctl.planner_cfg == su.planner and sim.ctl.wbc_cfg == su.wbc
    assert sim.cfg.mode == "baseline" and sim.cfg.max_pushes == 2
    assert su.sim(m=sim.m).cfg.mode == su.env.controller_mode


def test_checks_name_the_argument():
    with pytest.raises(ValueError, match=r"speed must lie in \[0.0, 1.0\) m/s, got 2.0"):
        check_range("speed", 2.0, 0.0, 1.0, hi_open=True, unit="m/s")
    with pytest.raises(ValueError, match="n must be an int in"):
        check_int("n", 2.5, 0, 3)
    with pytest.raises(ValueError, match="n must be an int in"):
        check_int("n", True, 0, 3)
    with pytest.raises(ValueError, match="mode must be one of"):
        check_choice("mode", "x", ("a", "b"))
    with pytest.raises(ValueError, match="flag must be a bool"):
        check_bool("flag", 1)
