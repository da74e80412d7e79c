"""compare_contours on synthetic records of eval_contours' format whose contours are known
(discs of 250 N and 400 N on the same pushes), without simulating."""

import json

import numpy as np
import pytest

from experiments import compare_contours as CC
from experiments import eval_contours as E
from tests.test_eval_contours import _records


def _write(folder, method, records, key=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"records_{method}.json").write_text(json.dumps(dict(key=key or {}, trials=records)))


def test_a_larger_disc_beats_a_smaller_one_on_the_same_pushes(tmp_path, capsys):
    small, large = _records(250.0, 120, 0), _records(400.0, 120, 0)
    base = _records(150.0, 120, 0)
    _write(tmp_path / "a", "rl", small)
    _write(tmp_path / "b", "rl", large)
    for d, key in (("a", {"s": 1}), ("b", {"s": 2})):
        _write(tmp_path / d, "baseline", base, key)
    assert CC.main([str(tmp_path / "a"), str(tmp_path / "b"), "--names", "rule,ppo",
                    "--n-boot", "10", "--out", str(tmp_path / "out")]) == 0
    res = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert res["meta"]["baseline_agreement"] == dict(n=480, same_outcome=480, same_key=False,
                                                     same_windows=True)
    for q in E.QUARTERS:
        r = res["quarters"][q]
        f = np.array([x["force_N"] for x in small if x["planned_quarter"] == q])
        only_b = int(np.sum((f > 250) & (f <= 400)))
        assert r["paired"] == dict(both=int(np.sum(f <= 250)), A_only=0, B_only=only_b,
                                   neither=int(np.sum(f > 400)),
                                   p_mcnemar=pytest.approx(2 * 0.5 ** only_b))
        assert r["area_ratio_B_over_A"]["median"] == pytest.approx((400 / 250) ** 2, rel=0.35)
        assert r["B_below_A"]["encloses"]
    text = (tmp_path / "out" / "comparison.md").read_text()
    assert "# ppo against rule on the same pushes" in text and "| SS1 |" in text
    assert "480 of 480 trials end the same way; same settings: no" in text
    assert (tmp_path / "out" / "comparison_polar.png").stat().st_size > 10_000


def test_other_pushes_or_a_missing_file_are_usage_errors(tmp_path, capsys):
    _write(tmp_path / "a", "rl", _records(250.0, 20, 0))
    _write(tmp_path / "b", "rl", _records(250.0, 20, 1))
    _write(tmp_path / "c", "rl", _records(250.0, 10, 0))
    for b, needle in (("b", "trial 0 differs"), ("c", "holds 80 trials and B 40"),
                      ("d", "no such records file")):
        with pytest.raises(SystemExit) as e:
            CC.main([str(tmp_path / "a"), str(tmp_path / b), "--out", str(tmp_path / "o")])
        assert e.value.code == 2 and needle in capsys.readouterr().err
    with pytest.raises(SystemExit):
        CC.main([str(tmp_path / "a"), str(tmp_path / "a"), "--methods", "rl,foo",
                 "--out", str(tmp_path / "o")])
    assert "--methods must be two of baseline, rl" in capsys.readouterr().err
