"""make eval-contours' analysis, report and figures on synthetic trial records whose contours
are known (two circles, 250 N and 400 N), without simulating."""

import json

import numpy as np
import pytest

from experiments import eval_contours as E
from kangaroo_mjx import config as config_lib


def _records(radius_N, n, seed):
    """Records whose success region is the disc of ``radius_N`` (a number, or a function of
    the direction in deg); the same seed gives the same pushes."""
    rng = np.random.default_rng(seed)
    radius = radius_N if callable(radius_N) else (lambda d: radius_N)
    out = []
    for q in E.QUARTERS:
        for _ in range(n):
            f, d = rng.uniform(0, 800), rng.uniform(0, 360)
            fell = bool(f > radius(d))
            out.append(dict(force_N=f, direction_deg=d, onset_s=3.0, quarter=q,
                            planned_quarter=q, fell=fell, recovered=not fell,
                            self_collision=False))
    return out


def _todo(rows, batch, resume, out, worker=(0, 1)):
    """run_trials' batching contract for the stand-ins below: the rows sorted by onset,
    ``batch`` at a time; a batch all in ``resume`` fills ``out`` from it, the worker's share of
    the others is yielded as (batch number, row indices) to simulate."""
    order = np.argsort(rows[:, 2], kind="stable")
    for b0 in range(0, len(rows), batch):
        idx = order[b0:b0 + batch]
        if all(int(i) in (resume or {}) for i in idx):
            for i in idx:
                out[i] = resume[int(i)]
        elif (b0 // batch) % worker[1] == worker[0]:
            yield b0 // batch, idx


def test_analysis_report_and_figures(tmp_path):
    records = dict(baseline=_records(250.0, 120, 0), rl=_records(400.0, 120, 0))
    res = E.analyse(records, n_boot=10, seed=0)
    for q in E.QUARTERS:
        base, rl = res[q]["baseline"], res[q]["rl"]
        assert np.median(base["max_force_N"]) == pytest.approx(250, abs=40)
        assert np.median(rl["max_force_N"]) == pytest.approx(400, abs=40)
        ratio = res[q]["area_ratio_rl_over_baseline"]
        assert ratio["lo"] <= ratio["median"] <= ratio["hi"]
        assert ratio["median"] == pytest.approx((400 / 250) ** 2, rel=0.35)
        assert base["n_trials"] == 120 and len(base["band_lo_N"]) == len(E.DIRECTIONS)
        # the same pushes: the larger disc survives all the smaller one does, and more
        f = np.array([r["force_N"] for r in records["baseline"] if r["planned_quarter"] == q])
        assert res[q]["paired"] == dict(
            both=int(np.sum(f <= 250)), baseline_only=0,
            rl_only=int(np.sum((f > 250) & (f <= 400))), neither=int(np.sum(f > 400)),
            p_mcnemar=pytest.approx(2 * 0.5 ** np.sum((f > 250) & (f <= 400))))
        assert res[q]["enclosure"]["encloses"] and res[q]["enclosure"]["below_deg"] == []
    meta = dict(methods=["baseline", "rl"], command="test", commit="x", device="cpu",
                platform="cpu", date="today", wall_s=1.0, policy="p", trials_per_quarter=120,
                windows={m: {q: (3.0, 3.1) for q in E.QUARTERS} for m in ("baseline", "rl")},
                n_boot=10,
                engine_check=dict(rl=dict(n=2, same=1, differing=[dict(row=3)])))
    text = E.report(res, meta, tmp_path)
    assert "## RL / baseline area ratio" in text and "| SS2 | rl |" in text
    assert "1 of 2 trials end the same way" in text
    E.figures(res, records, tmp_path)
    assert (tmp_path / "contours_polar.png").stat().st_size > 10_000
    assert (tmp_path / "contours_scatter.png").stat().st_size > 10_000
    json.dumps(res)  # JSON-able as written to contours.json


def test_rows_land_in_their_quarter_windows():
    win = dict(DS1=(3.0, 3.05), DS2=(3.05, 3.1), SS1=(3.1, 3.35), SS2=(3.35, 3.6))
    rows = E.make_rows(win, 50, seed=0)
    for q, r in rows.items():
        assert r.shape == (50, 3)
        assert np.all((r[:, 2] >= win[q][0]) & (r[:, 2] <= win[q][1]))
        assert r[:, 0].min() >= 0 and r[:, 0].max() <= 800
    again = E.make_rows(win, 50, seed=0)
    np.testing.assert_array_equal(rows["SS1"], again["SS1"])


def test_an_interrupted_run_continues_to_the_same_result(tmp_path, monkeypatch):
    """The partial records of an interrupted method are taken up by the re-run, which
    simulates only the batches not in them, with the same quarter windows; the records and
    contours equal those of an uninterrupted run. The simulation is replaced by a stand-in
    with run_trials' batching contract (sorted by onset, ``batch`` at a time, ``resume``,
    ``on_batch``); the real batching is checked in tests/test_evaluate.py."""

    calls = dict(windows=0, batches=[], setups=[])
    stop_after = [None]

    def windows(vref_mps, policy=None, **kw):
        calls["windows"] += 1
        return dict(DS1=(3.0, 3.05), DS2=(3.05, 3.1), SS1=(3.1, 3.35), SS2=(3.35, 3.6))

    def run_trials(rows, *, mode, policy=None, start, batch, resume=None, on_batch=None,
                   worker=(0, 1), **kw):
        calls["setups"].append(kw["setup"])
        out = [None] * len(rows)
        for b, idx in _todo(rows, batch, resume, out, worker):
            for i in idx:
                f, d, t = rows[i]
                out[i] = dict(force_N=float(f), direction_deg=float(d), onset_s=float(t),
                              quarter="DS1", fell=bool(f > 300 + 100 * np.cos(np.deg2rad(d))),
                              recovered=bool(f < 200), self_collision=False)
            calls["batches"].append(b)
            on_batch(idx, [out[i] for i in idx])
            if stop_after[0] is not None and len(calls["batches"]) >= stop_after[0]:
                raise KeyboardInterrupt
        return out

    monkeypatch.setattr(E, "quarter_windows", windows)
    monkeypatch.setattr(E, "run_trials", run_trials)
    args = ["--methods", "baseline", "--trials-per-quarter", "12", "--batch", "16",
            "--n-boot", "3", "--engine-check", "0", "--quiet", "--out"]
    assert E.main(args + [str(tmp_path / "straight")]) == 0
    assert calls["batches"] == [0, 1, 2] and calls["windows"] == 1
    assert calls["setups"] == [config_lib.resolve()]  # no policy: the code's defaults
    # --setup and --set replace the settings both methods run on
    assert E.main(args + [str(tmp_path / "capacity"), "--setup", "capacity", "--set",
                          "planner.f_max_hz=4.5"]) == 0
    assert calls["setups"][-1] == config_lib.resolve("capacity", ["planner.f_max_hz=4.5"])
    with pytest.raises(SystemExit):
        E.main(args + [str(tmp_path / "bad"), "--set", "planner.T_ss_min_s=-1"])
    # --policy rule: the capture-region rule on the controller of --setup and --set
    from kangaroo_mjx.region_rule import CaptureRegionRule
    seen = []

    def run_rule(rows, *, mode, policy=None, **kw):
        seen.append(policy)
        return run_trials(rows, mode=mode, policy=policy, **kw)

    monkeypatch.setattr(E, "run_trials", run_rule)
    assert E.main(["--methods", "rl"] + args[2:] + [str(tmp_path / "rule"), "--policy", "rule",
                                                    "--setup", "learn", "--set",
                                                    "rule.path_clear_x_m=0.3"]) == 0
    assert isinstance(seen[0], CaptureRegionRule)
    assert seen[0].setup == config_lib.resolve("learn", ["rule.path_clear_x_m=0.3"])
    monkeypatch.setattr(E, "run_trials", run_trials)

    calls.update(windows=0, batches=[], setups=[])
    stop_after[0] = 2
    out = tmp_path / "interrupted"
    with pytest.raises(KeyboardInterrupt):
        E.main(args + [str(out)])
    part = json.loads((out / "records_baseline.partial.json").read_text())
    assert len(part["trials"]) == 32 and not (out / "records_baseline.json").exists()
    calls.update(windows=0, batches=[])
    stop_after[0] = None
    assert E.main(args + [str(out)]) == 0
    assert calls["batches"] == [2] and calls["windows"] == 0
    assert not (out / "records_baseline.partial.json").exists()
    for name in ("records_baseline.json",):
        assert (json.loads((out / name).read_text()) ==
                json.loads((tmp_path / "straight" / name).read_text()))
    a, b = (json.loads((d / "contours.json").read_text())["quarters"]
            for d in (out, tmp_path / "straight"))
    assert a == b

    # two workers share the batches of an interrupted run, a run without --worker assembles
    calls.update(windows=0, batches=[])
    stop_after[0] = 1
    out = tmp_path / "workers"
    with pytest.raises(KeyboardInterrupt):
        E.main(args + [str(out)])
    stop_after[0] = None
    calls["batches"].clear()
    assert E.main(["--worker", "1/2"] + args + [str(out)]) == 0
    assert calls["batches"] == [1] and not (out / "contours.json").exists()
    assert E.main(["--worker", "0/2"] + args + [str(out)]) == 0
    assert calls["batches"] == [1, 2]
    assert sorted(f.name for f in out.glob("records_baseline.partial*.json")) == [
        "records_baseline.partial.json", "records_baseline.partial.w0of2.json",
        "records_baseline.partial.w1of2.json"]
    assert E.main(args + [str(out)]) == 0
    assert calls["batches"] == [1, 2] and calls["windows"] == 1
    assert not list(out.glob("records_baseline.partial*.json"))
    assert (json.loads((out / "records_baseline.json").read_text()) ==
            json.loads((tmp_path / "straight" / "records_baseline.json").read_text()))
    assert json.loads((out / "contours.json").read_text())["quarters"] == b

    # a worker interrupted and started again keeps its first batches in its own file
    calls["batches"].clear()
    stop_after[0] = 1
    out = tmp_path / "worker_resumed"
    with pytest.raises(KeyboardInterrupt):
        E.main(["--worker", "0/1"] + args + [str(out)])
    stop_after[0] = None
    assert E.main(["--worker", "0/1"] + args + [str(out)]) == 0
    assert calls["batches"] == [0, 1, 2]
    own = json.loads((out / "records_baseline.partial.w0of1.json").read_text())
    assert sorted(int(i) for i in own["trials"]) == list(range(48))
    assert E.main(args + [str(out)]) == 0
    assert (json.loads((out / "records_baseline.json").read_text()) ==
            json.loads((tmp_path / "straight" / "records_baseline.json").read_text()))


def test_the_engine_check_resumes_and_is_reused_by_a_run_of_both_methods(tmp_path,
                                                                         monkeypatch):
    """The plain-MuJoCo check keeps its records per method: an interrupted check is taken up
    batch by batch, a check run alone (``--engine-check-only``) is reused by a later full run
    (which checks only the policy), and a disagreement is listed with both fall times. The
    simulation is a stand-in with run_trials' batching contract, as above."""

    calls = dict(mujoco=[])
    stop_after = [None]

    def outcome(f, d, engine):  # MuJoCo disagrees above 600 N
        fell = bool(f > 300 + 100 * np.cos(np.deg2rad(d)))
        return (not fell) if (engine == "mujoco" and f > 600) else fell

    def run_trials(rows, *, mode, policy=None, engine="mjx", batch, resume=None,
                   on_batch=None, **kw):
        out = [None] * len(rows)
        for b, idx in _todo(rows, batch, resume, out):
            for i in idx:
                f, d, t = rows[i]
                fell = outcome(f, d, engine)
                out[i] = dict(force_N=float(f), direction_deg=float(d), onset_s=float(t),
                              quarter="DS1", fell=fell, fall_time_s=t + 1.0 if fell else None,
                              recovered=bool(f < 200), self_collision=False)
            if engine == "mujoco":
                calls["mujoco"].append((mode, b))
            if on_batch is not None:
                on_batch(idx, [out[i] for i in idx])
            if (engine == "mujoco" and stop_after[0] is not None
                    and len(calls["mujoco"]) >= stop_after[0]):
                raise KeyboardInterrupt
        return out

    class FakePolicy:
        fingerprint = "f00d"
        path = tmp_path / "policy"
        setup = config_lib.resolve()

    monkeypatch.setattr(E, "quarter_windows", lambda vref_mps, policy=None, **kw: dict(
        DS1=(3.0, 3.05), DS2=(3.05, 3.1), SS1=(3.1, 3.35), SS2=(3.35, 3.6)))
    monkeypatch.setattr(E, "run_trials", run_trials)
    from kangaroo_mjx import policy as policy_mod
    monkeypatch.setattr(policy_mod.Policy, "load", staticmethod(lambda path: FakePolicy()))
    out = tmp_path / "run"
    common = ["--trials-per-quarter", "40", "--batch", "160", "--n-boot", "3",
              "--engine-check", "150", "--quiet", "--out", str(out)]
    stop_after[0] = 2  # the baseline's check, alone, interrupted after two of three batches
    with pytest.raises(KeyboardInterrupt):
        E.main(["--methods", "baseline", "--engine-check-only"] + common)
    part = json.loads((out / "engine_baseline.partial.json").read_text())
    assert len(part["trials"]) == 128 and not (out / "engine_baseline.json").exists()
    calls["mujoco"].clear()
    stop_after[0] = None
    assert E.main(["--methods", "baseline", "--engine-check-only"] + common) == 0
    assert calls["mujoco"] == [("baseline", 2)]
    assert not (out / "engine_baseline.partial.json").exists()
    assert not (out / "records_baseline.json").exists()  # no MJX trials were run
    assert not (out / "contours.json").exists()
    calls["mujoco"].clear()
    assert E.main(["--methods", "baseline,rl"] + common) == 0
    assert calls["mujoco"] == [("rl", 0), ("rl", 1), ("rl", 2)]
    meta = json.loads((out / "contours.json").read_text())["meta"]
    rows = np.array([[r["force_N"], r["direction_deg"]]
                     for r in json.loads((out / "records_baseline.json").read_text())["trials"]])
    for m in ("baseline", "rl"):
        e = meta["engine_check"][m]
        assert e["n"] == 150 and e["same"] + len(e["differing"]) == 150
        assert len(e["differing"]) > 0
        for d in e["differing"]:
            assert d["force_N"] > 600 and d["mjx_fell"] != d["mujoco_fell"]
            assert d["force_N"] == pytest.approx(rows[d["row"], 0], abs=0.1)
            assert d["quarter"] == E.QUARTERS[d["row"] // 40]
            assert (d["mjx_fall_time_s"] is None) == (not d["mjx_fell"])
    text = (out / "report.md").read_text()
    assert "| baseline |" in text and "MuJoCo fall [s]" in text


def test_bad_worker_arguments(tmp_path, capsys):
    for bad in ("2/2", "1", "a/b", "-1/2"):
        with pytest.raises(SystemExit):
            E.main([f"--worker={bad}", "--out", str(tmp_path)])
        assert "--worker must be I/N with integers 0 <= I < N" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        E.main(["--worker", "0/2", "--engine-check-only", "--engine-check", "4", "--out",
                str(tmp_path)])
    assert "does not apply with --engine-check-only" in capsys.readouterr().err


def test_engine_check_only_needs_a_check(tmp_path, capsys):
    with pytest.raises(SystemExit):
        E.main(["--engine-check-only", "--engine-check", "0", "--out", str(tmp_path)])
    assert "--engine-check-only needs --engine-check K" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        E.main(["--engine-check", "-1", "--out", str(tmp_path)])
    assert "--engine-check must be in [0, 100000], got -1" in capsys.readouterr().err


def test_enclosure_names_the_directions_where_rl_is_smaller():
    """RL's disc is 400 N in front (|direction| < 90 deg) and 150 N behind; the baseline's
    250 N everywhere: RL's contour is below behind (in part beyond both bands) and not in
    front; McNemar counts pushes each method alone survives."""
    rl_radius = lambda d: 400.0 if (d < 90 or d > 270) else 150.0  # noqa: E731
    records = dict(baseline=_records(250.0, 300, 0), rl=_records(rl_radius, 300, 0))
    res = E.analyse(records, n_boot=20, seed=0)
    for q in E.QUARTERS:
        e = res[q]["enclosure"]
        assert not e["encloses"]
        assert 180.0 in e["below_deg"] and 0.0 not in e["below_deg"]
        assert all(80 <= d <= 280 for d in e["below_deg"])  # the SVM smooths the step at 90
        assert e["below_beyond_band_deg"]
        assert set(e["below_beyond_band_deg"]) <= set(e["below_deg"])
        assert e["largest_shortfall_N"] == pytest.approx(100, abs=60)
        pr = res[q]["paired"]
        assert pr["baseline_only"] > 0 and pr["rl_only"] > 0
        assert pr["both"] + pr["baseline_only"] + pr["rl_only"] + pr["neither"] == 300
    with pytest.raises(ValueError, match="not the same pushes"):
        E.analyse(dict(baseline=_records(250.0, 20, 0), rl=_records(250.0, 20, 1)),
                  n_boot=2, seed=0)


def test_direction_ranges_are_written_as_runs():
    assert E._ranges([]) == "none"
    assert E._ranges([30.0, 35.0, 40.0, 120.0]) == "30 to 40, 120"
    assert E._ranges([0.0, 5.0, 90.0, 350.0, 355.0]) == "-10 to 5, 90"
