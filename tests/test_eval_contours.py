"""make eval-contours' analysis, report and figures on synthetic trial records whose contours
are known (two circles, 250 N and 400 N), without simulating."""

import json

import numpy as np
import pytest

from experiments import eval_contours as E


def _records(radius_N, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for q in E.QUARTERS:
        for _ in range(n):
            f, d = rng.uniform(0, 800), rng.uniform(0, 360)
            fell = bool(f > radius_N)
            out.append(dict(force_N=f, direction_deg=d, onset_s=3.0, quarter=q,
                            planned_quarter=q, fell=fell, recovered=not fell,
                            self_collision=False))
    return out


def test_analysis_report_and_figures(tmp_path):
    records = dict(baseline=_records(250.0, 120, 0), rl=_records(400.0, 120, 1))
    res = E.analyse(records, n_boot=10, seed=0)
    for q in E.QUARTERS:
        base, rl = res[q]["baseline"], res[q]["rl"]
        assert np.median(base["max_force_N"]) == pytest.approx(250, abs=40)
        assert np.median(rl["max_force_N"]) == pytest.approx(400, abs=40)
        ratio = res[q]["area_ratio_rl_over_baseline"]
        assert ratio["lo"] <= ratio["median"] <= ratio["hi"]
        assert ratio["median"] == pytest.approx((400 / 250) ** 2, rel=0.35)
        assert base["n_trials"] == 120 and len(base["band_lo_N"]) == len(E.DIRECTIONS)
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
    from kangaroo_mjx import evaluate

    calls = dict(windows=0, batches=[])
    stop_after = [None]

    def windows(vref_mps, policy=None):
        calls["windows"] += 1
        return dict(DS1=(3.0, 3.05), DS2=(3.05, 3.1), SS1=(3.1, 3.35), SS2=(3.35, 3.6))

    def run_trials(rows, *, mode, policy=None, start, batch, resume=None, on_batch=None,
                   **kw):
        order = np.argsort(rows[:, 2], kind="stable")
        out = [None] * len(rows)
        for b0 in range(0, len(rows), batch):
            idx = order[b0:b0 + batch]
            if all(int(i) in (resume or {}) for i in idx):
                for i in idx:
                    out[i] = resume[int(i)]
                continue
            for i in idx:
                f, d, t = rows[i]
                out[i] = dict(force_N=float(f), direction_deg=float(d), onset_s=float(t),
                              quarter="DS1", fell=bool(f > 300 + 100 * np.cos(np.deg2rad(d))),
                              recovered=bool(f < 200), self_collision=False)
            calls["batches"].append(b0 // batch)
            on_batch(idx, [out[i] for i in idx])
            if stop_after[0] is not None and len(calls["batches"]) >= stop_after[0]:
                raise KeyboardInterrupt
        return out

    monkeypatch.setattr(E, "quarter_windows", windows)
    monkeypatch.setattr(evaluate, "run_trials", run_trials)
    args = ["--methods", "baseline", "--trials-per-quarter", "12", "--batch", "16",
            "--n-boot", "3", "--engine-check", "0", "--quiet", "--out"]
    assert E.main(args + [str(tmp_path / "straight")]) == 0
    assert calls["batches"] == [0, 1, 2] and calls["windows"] == 1

    calls.update(windows=0, batches=[])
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
