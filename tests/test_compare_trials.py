"""experiments.compare_trials: the exact McNemar p-value against scipy's binomial test, and the
band and paired counts of two small runs counted by hand."""

import pytest
from scipy.stats import binomtest

from experiments.compare_trials import bands_of, compare, mcnemar_p


@pytest.mark.parametrize("b, c", [(0, 0), (3, 9), (12, 7), (10, 10), (0, 6), (40, 61)])
def test_mcnemar_equals_scipy_binomial_test(b, c):
    ref = 1.0 if b + c == 0 else binomtest(b, b + c, 0.5).pvalue
    assert mcnemar_p(b, c) == pytest.approx(ref, rel=1e-12)


def _t(f, fell, rec=False, sc=False, q="SS1"):
    return dict(force_N=f, direction_deg=0.0, onset_s=3.0, quarter=q, fell=fell, recovered=rec,
                self_collision=sc)


def test_counts_per_band_and_pairs():
    a = [_t(210, True), _t(250, False, rec=True), _t(350, True, sc=True), _t(800, True, q="DS1")]
    b = [_t(210, False), _t(250, False), _t(350, True), _t(800, False, sc=True, q="DS1")]
    r = compare(a, b, bands_of("200:800:300"))
    assert [(x["a"]["n"], x["a"]["no_fall"], x["b"]["no_fall"]) for x in r["bands"]] == [
        (3, 1, 2), (1, 0, 1)]  # 800 N falls in the last band, closed on the right
    assert r["all"]["a"]["recovered"] == 1 and r["all"]["b"]["self_collision"] == 1
    assert r["only_a_no_fall"] == 0 and r["only_b_no_fall"] == 2
    assert r["quarters"]["DS1"]["b"]["no_fall"] == 1
    with pytest.raises(ValueError, match="same trials"):
        compare(a, b[:3], bands_of("200:800:300"))
    with pytest.raises(ValueError, match="--bands"):
        bands_of("800:200:100")
