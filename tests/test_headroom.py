"""evaluation.headroom: the grid, the best-schedule choice and the summary by hand, its usage
errors, and a trial it reports replayed through ``simulate`` with the same constant schedule;
the push point's wrench against MuJoCo's angular momentum."""

import json

import mujoco
import numpy as np
import pytest

from kangaroo_mjx import config as config_lib
from kangaroo_mjx import simulate
from kangaroo_mjx.envs.pushes import PUSH_POINTS, push_wrench_W
from kangaroo_mjx.evaluation import headroom as H
from kangaroo_mjx.robot import RobotInfo, load_model


def _rec(fell, recovered=False, rec_t=None, coll=False, fall_t=None):
    return dict(fell=fell, recovered=recovered, recovery_time_s=rec_t, self_collision=coll,
                fall_time_s=fall_t, quarter="SS1", side="stance")


def test_grid_and_lanes():
    g = H.grid([-30.0, 0.0, 30.0], [1.6, 2.4], [0.8])
    assert g[:3] == [(-30.0, 1.6, 0.8), (0.0, 1.6, 0.8), (30.0, 1.6, 0.8)]
    assert len(g) == 6 and g[3] == (-30.0, 2.4, 0.8)
    rows = np.array([[300.0, 90.0, 3.2], [250.0, 0.0, 3.5]])
    lanes, p = H.schedule_rows(rows, g, hold_s=0.8)
    assert lanes.shape == (12, 3)
    np.testing.assert_array_equal(lanes[:6], np.repeat(rows[:1], 6, 0))  # trial-major
    np.testing.assert_allclose(p.theta_rad[:6], np.radians([-30, 0, 30, -30, 0, 30]))
    np.testing.assert_allclose(p.t_start_s, lanes[:, 2])
    np.testing.assert_allclose(p.t_end_s - p.t_start_s, 0.8)


def test_best_schedule_and_summary_by_hand():
    # a survivor beats any fall; no contact beats a contact; recovered beats not settled;
    # then the shorter recovery; among falls, the latest
    recs = [_rec(True, fall_t=3.9), _rec(False, coll=True, recovered=True, rec_t=0.5),
            _rec(False, recovered=True, rec_t=0.9), _rec(False, recovered=True, rec_t=0.7)]
    assert H.best_of(recs) == 3
    assert H.best_of([_rec(False), _rec(False, recovered=True, rec_t=2.0)]) == 1
    assert H.best_of([_rec(False, coll=True, recovered=True, rec_t=0.3), _rec(False)]) == 1
    assert H.best_of([_rec(True, fall_t=3.5), _rec(True, fall_t=4.0)]) == 1
    rows = np.array([[250.0, 0.0, 3.2], [350.0, 90.0, 3.5]])
    g = [(0.0, 1.6, 0.8), (60.0, 1.6, 0.8)]
    base = [_rec(False), _rec(True, fall_t=4.0)]
    base[1]["quarter"] = "DS2"
    grid_recs = [_rec(False), _rec(True, fall_t=3.6), _rec(True, fall_t=4.1),
                 _rec(False, coll=True)]
    trials = H.trial_summary(rows, base, grid_recs, g)
    assert [t["survived_schedules"] for t in trials] == [1, 1]
    assert trials[1]["best"]["theta_deg"] == 60.0 and trials[1]["quarter"] == "DS2"
    s = H.summarize(trials)
    assert s["all"] == dict(n=2, baseline_survived=1, best_survived=2, best_self_collision=1)
    assert s["per_quarter"]["DS2"]["best_survived"] == 1
    assert set(s["per_band"]) == {"200-300", "300-400"}
    # per quarter and side: the baseline's survivor (250 N, SS1) and the best one (350 N, DS2)
    assert s["per_quarter_side"]["SS1"]["stance"]["max_survived_N"] == dict(baseline=250.0,
                                                                           best=250.0)
    assert s["per_quarter_side"]["DS2"]["stance"]["max_survived_N"] == dict(baseline=None,
                                                                           best=350.0)
    assert s["per_quarter_side"]["DS1"] == {}
    assert "best of 2 schedules" in H.table(s, 2)


@pytest.mark.parametrize("argv, needle", [
    (["--theta-deg", "95"], "--theta-deg values must lie in [-90, 90]"),
    (["--f-hz", "9"], "--f-hz and --r must lie in the planner's"),
    (["--r", "x"], "--r must be comma-separated numbers"),
    (["--hold-s", "0"], "--hold-s must be in (0, 3] s"),
    (["--set", "planner.T_ss_min_s=-1"], "T_ss_min_s must lie in"),
])
def test_usage_errors(tmp_path, capsys, argv, needle):
    p = tmp_path / "t.csv"
    p.write_text("force_N,direction_deg,onset_s\n300,90,3.0\n")
    with pytest.raises(SystemExit) as e:
        H.main(["--trials", str(p)] + argv)
    assert e.value.code == 2 and needle in capsys.readouterr().err


@pytest.mark.parametrize("point", PUSH_POINTS)
def test_push_point_wrench_against_mujocos_angular_momentum(point):
    """A push through a point ``p`` changes the robot's angular momentum about its CoM by
    ``(p - com) x F dt`` (MuJoCo's own ``subtree_angmom``, the robot free-floating with zero
    torques, a 0.1 s push): none through the CoM, the most through the torso's CoM."""
    m = load_model()
    info = RobotInfo.from_model(m)
    b = info.base_body_id
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, info.stance_key_id)
    d.qpos[2] += 3.0  # high above the floor
    mujoco.mj_forward(m, d)
    F = np.array([0.0, 300.0, 0.0])
    L0 = d.subtree_angmom[b].copy()
    expect = np.zeros(3)
    for _ in range(100):
        w = np.asarray(push_wrench_W(F, point, d.xipos[b], d.xpos[b], d.subtree_com[b]))
        d.xfrc_applied[b] = w
        p = {"torso_com": d.xipos[b], "pelvis": d.xpos[b], "com": d.subtree_com[b]}[point]
        expect += np.cross(p - d.subtree_com[b], F) * m.opt.timestep
        mujoco.mj_step(m, d)
    mujoco.mj_subtreeVel(m, d)
    dL = d.subtree_angmom[b] - L0
    np.testing.assert_allclose(dL, expect, atol=0.02 * max(np.abs(expect).max(), 1.0))
    if point == "com":
        assert np.abs(dL).max() < 0.05
    if point == "torso_com":
        assert abs(dL[0]) > 5.0  # about 0.33 m x 300 N x 0.1 s = 10 N m s


@pytest.mark.slow
def test_a_reported_trial_replays_in_simulate(tmp_path, capsys):
    """One push, two schedules, branched from a walk recorded in the trials' own batch (as on
    a GPU): each schedule's outcome equals simulate's (from rest) with the same constant
    parameters over the same window (parametrised_qp mode), and the baseline's (a lane of the
    grid's batch) equals simulate's baseline."""
    rows = np.array([[280.0, 90.0, 0.7]])
    sched = [(0.0, 1.6, 0.8), (-45.0, 2.4, 0.8)]
    res = H.headroom(rows, sched, hold_s=1.0, start="branch", batch=3, walk_in_batch=True)
    recs = res["records"]["grid"]
    assert res["trials"][0]["n_schedules"] == 2
    for (theta, f, r), rec in zip(sched, recs, strict=True):
        simulate.main(["--mode", "parametrised_qp", "--f", str(f), "--r", str(r), "--theta",
                       str(theta), "--window", "0.7,1.7", "--seconds", "3.7", "--push",
                       "280,90,0.7", "--json", "--quiet"])
        out = json.loads(capsys.readouterr().out)
        assert out["fell"] == rec["fell"], (theta, f, out, rec)
        if rec["fell"]:
            assert out["fall_time_s"] == pytest.approx(rec["fall_time_s"], abs=0.05)
    # the baseline's lane, run in the grid's program with the nominal parameters, is the
    # baseline mode's trial
    simulate.main(["--mode", "baseline", "--seconds", "3.7", "--push", "280,90,0.7", "--json",
                   "--quiet"])
    out = json.loads(capsys.readouterr().out)
    base = res["records"]["baseline"][0]
    assert out["fell"] == base["fell"] == res["trials"][0]["baseline_fell"], (out, base)
    if base["fell"]:
        assert out["fall_time_s"] == pytest.approx(base["fall_time_s"], abs=0.05)


def test_headroom_table_cuts_grids_to_each_variant_and_reads_back(tmp_path, monkeypatch):
    """experiments.headroom_table with the simulation replaced: each variant's grid keeps the
    f values its planner allows (and the nominal one), the table has a row per variant, and a
    second run reads the results back instead of running again."""
    from experiments import headroom_table as T

    calls = []

    def fake(rows, sched, *, setup, **kw):
        calls.append((setup.planner.f_max_hz, sorted({f for _, f, _ in sched})))
        # the first schedule survives each push with a leg contact, the second without one
        # and without settling; the baseline falls above 250 N
        base = [_rec(f > 250, fall_t=4.0) for f, _, _ in rows]
        grid_recs = [_rec(False, coll=j == 0, recovered=j == 0, rec_t=0.5 if j == 0 else None)
                     if j < 2 else _rec(True, fall_t=3.6)
                     for _ in rows for j in range(len(sched))]
        trials = H.trial_summary(rows, base, grid_recs, sched)
        return dict(trials=trials, summary=H.summarize(trials),
                    records=dict(baseline=base, grid=grid_recs))

    monkeypatch.setattr(H, "headroom", fake)
    csv, csv2 = tmp_path / "t.csv", tmp_path / "u.csv"
    csv.write_text("force_N,direction_deg,onset_s\n200,90,3.2\n300,90,3.4\n")
    csv2.write_text("force_N,direction_deg,onset_s\n450,90,3.3\n")
    argv = ["--trials", str(csv), "--trials", str(csv2), "--out", str(tmp_path / "out"),
            "--theta-deg", "0,30", "--f-hz", "2.5,4", "--quiet", "--variant", "default",
            "--variant", "slow:planner.f_max_hz=3", "--variant", "cap@capacity"]
    assert T.main(argv) == 0
    f_nom = config_lib.resolve().planner.f_nom_hz
    assert calls == [(5.0, [f_nom, 2.5, 4.0]), (3.0, [f_nom, 2.5]), (5.0, [f_nom, 2.5, 4.0])]
    table = (tmp_path / "out" / "table.md").read_text()
    t_part, u_part = table.split("### u.csv")
    assert "| slow | 4 | 2 | 1 (50 %) | 2 (100 %) | 0 | - / - | - / - | 200 / 300 |" in t_part
    assert "| default | 6 | 2 |" in t_part
    assert "| slow | 4 | 1 | 0 (0 %) | 1 (100 %) | 0 | - / - | - / - | - / 450 |" in u_part
    assert T.main(argv) == 0 and len(calls) == 3  # read back
    # a file whose summaries were written under another rule (altered here to say 2 best
    # schedules touched) is scored again from its records: the table says 0
    path = tmp_path / "out" / "slow.json"
    res = json.loads(path.read_text())
    res["per_file"]["t.csv"]["all"]["best_self_collision"] = 2
    path.write_text(json.dumps(res))
    assert T.main(argv) == 0 and len(calls) == 3
    assert "| slow | 4 | 2 | 1 (50 %) | 2 (100 %) | 0 |" in (
        tmp_path / "out" / "table.md").read_text()
    with pytest.raises(SystemExit):
        T.main(argv[:-4] + ["--variant", "fast:planner.f_max_hz=-5"])


def test_a_list_that_starts_with_a_minus_is_a_value():
    """``--theta-deg -90,0,90`` (as the README writes it) parses as the list, not as an
    unknown option; other arguments pass unchanged."""
    argv = ["--trials", "t.csv", "--theta-deg", "-90,-45,0,45,90", "--f-hz", "1.6", "--json"]
    fixed = H.attach_list_values(argv)
    assert fixed == ["--trials", "t.csv", "--theta-deg=-90,-45,0,45,90", "--f-hz", "1.6",
                     "--json"]
    assert H.build_parser().parse_args(fixed).theta_deg == [-90.0, -45.0, 0.0, 45.0, 90.0]
    assert H.attach_list_values(["--theta-deg", "30,60", "--quiet"]) == ["--theta-deg", "30,60",
                                                                        "--quiet"]
    assert H.attach_list_values(["--theta-deg", "--quiet"]) == ["--theta-deg", "--quiet"]
