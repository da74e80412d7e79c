"""Two evaluator runs of the same trials file side by side: per force band and per quarter.

Usage::

    python -m experiments.compare_trials A.json B.json [--labels baseline,rl]
        [--bands 200:800:100] [--out results/compare.png]

``A.json`` and ``B.json`` are the stdout of ``python -m kangaroo_mjx.evaluate ... --json`` on
the same rows (checked: force, direction and onset of each row). Printed as markdown tables:
per force band [N] and per quarter (of run A's phase at the onset), the trials that did not
fall within the window ("no fall"), that recovered, and that had a leg-vs-leg contact; then the
paired count of rows where only A or only B did not fall, with the exact two-sided McNemar
(binomial) p-value. The figure shows the no-fall fraction per force band for both runs.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

import numpy as np


def mcnemar_p(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value of b and c discordant pairs (binomial, p = 1/2)."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def load(path) -> list[dict]:
    return json.loads(pathlib.Path(path).read_text())["trials"]


def bands_of(text: str):
    lo, hi, step = (float(x) for x in text.split(":"))
    if not (step > 0 and hi > lo):
        raise ValueError(f"--bands must be LO:HI:STEP with HI > LO and STEP > 0, got {text!r}")
    return np.arange(lo, hi + 1e-9, step)


def compare(a: list[dict], b: list[dict], edges) -> dict:
    """Per band and quarter counts of both runs, and the paired no-fall comparison."""
    if len(a) != len(b) or any(
            (x["force_N"], x["direction_deg"], x["onset_s"]) != (y["force_N"], y["direction_deg"],
                                                                  y["onset_s"])
            for x, y in zip(a, b, strict=True)):
        raise ValueError("the two runs are not of the same trials (rows differ)")
    f = np.array([x["force_N"] for x in a])

    def counts(ts, m):
        sel = [t for t, k in zip(ts, m, strict=True) if k]
        return dict(n=len(sel), no_fall=sum(not t["fell"] for t in sel),
                    recovered=sum(bool(t["recovered"]) for t in sel),
                    self_collision=sum(bool(t["self_collision"]) for t in sel))

    bands = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        m = (f >= lo) & ((f < hi) | ((hi == edges[-1]) & (f <= hi)))
        bands.append(dict(lo=float(lo), hi=float(hi), a=counts(a, m), b=counts(b, m)))
    quarters = {}
    for q in ("DS1", "DS2", "SS1", "SS2"):
        m = [t["quarter"] == q for t in a]
        quarters[q] = dict(a=counts(a, m), b=counts(b, m))
    only_a = sum((not x["fell"]) and y["fell"] for x, y in zip(a, b, strict=True))
    only_b = sum(x["fell"] and (not y["fell"]) for x, y in zip(a, b, strict=True))
    return dict(bands=bands, quarters=quarters, all=dict(a=counts(a, [True] * len(a)),
                                                          b=counts(b, [True] * len(b))),
                only_a_no_fall=only_a, only_b_no_fall=only_b,
                mcnemar_p=mcnemar_p(only_a, only_b))


def markdown(res: dict, labels) -> str:
    la, lb = labels
    head = (f"| {{}} | trials | no fall, {la} / {lb} | recovered, {la} / {lb} | "
            f"leg contact, {la} / {lb} |\n| --- | ---: | --- | --- | --- |\n")

    def row(name, r):
        a, b = r["a"], r["b"]
        return (f"| {name} | {a['n']} | {a['no_fall']} / {b['no_fall']} | "
                f"{a['recovered']} / {b['recovered']} | "
                f"{a['self_collision']} / {b['self_collision']} |\n")

    out = head.format("force [N]")
    for bd in res["bands"]:
        out += row(f"{bd['lo']:.0f}-{bd['hi']:.0f}", bd)
    out += row("all", res["all"])
    out += "\n" + head.format("quarter")
    for q, r in res["quarters"].items():
        out += row(q, r)
    out += (f"\nNo fall in only one of the two runs: {la} {res['only_a_no_fall']}, "
            f"{lb} {res['only_b_no_fall']} (exact McNemar p = {res['mcnemar_p']:.3g}).\n")
    return out


def figure(res: dict, labels, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mid = [0.5 * (b["lo"] + b["hi"]) for b in res["bands"]]
    w = 0.4 * (res["bands"][0]["hi"] - res["bands"][0]["lo"])
    fig, ax = plt.subplots(figsize=(6.5, 3.6))
    for k, (key, lab) in enumerate(zip(("a", "b"), labels, strict=True)):
        frac = [b[key]["no_fall"] / max(b[key]["n"], 1) for b in res["bands"]]
        ax.bar(np.asarray(mid) + (k - 0.5) * w, frac, width=w, label=lab)
    ax.set_xlabel("push force [N] (0.1 s, random direction and phase)")
    ax.set_ylabel("no fall within 3 s (fraction)")
    ax.set_ylim(0, 1)
    ax.legend()
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.compare_trials",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=pathlib.Path)
    ap.add_argument("b", type=pathlib.Path)
    ap.add_argument("--labels", default="baseline,rl")
    ap.add_argument("--bands", default="200:800:100")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="the figure (PNG)")
    a = ap.parse_args(argv)
    labels = a.labels.split(",")
    if len(labels) != 2:
        ap.error(f"--labels must be two names A,B, got {a.labels!r}")
    try:
        edges = bands_of(a.bands)
        res = compare(load(a.a), load(a.b), edges)
    except (ValueError, OSError, KeyError) as e:
        ap.error(str(e))
    print(markdown(res, labels))
    if a.out is not None:
        figure(res, labels, a.out)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
