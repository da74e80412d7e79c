"""Write a trials file for ``python -m kangaroo_mjx.evaluate``: random pushes from a seed.

Usage::

    python -m experiments.make_trials --n 500 [--force 200,800] [--onset 3.0,4.25]
        [--seed 0] --out trials.csv

Each row draws the force uniformly from ``--force`` [N], the direction uniformly from
[0, 360) deg (heading frame) and the onset uniformly from ``--onset`` [s]. The default onset
window is one gait cycle (two steps at the nominal 1.6 Hz, 1.25 s) after 3 s of walking from
rest, so the pushes land in every phase quarter (the paper's protocol: 0.3 m/s, 200-800 N,
random directions and phases).
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from experiments.common import float_list


def make_trials(n: int, force_N=(200.0, 800.0), onset_s=(3.0, 4.25), seed: int = 0):
    """[n, 3] rows (force_N, direction_deg, onset_s)."""
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(*force_N, n), rng.uniform(0.0, 360.0, n),
                     rng.uniform(*onset_s, n)], axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.make_trials",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--force", type=float_list("--force", 0.0, 5000.0), default=[200.0, 800.0],
                    help="LO,HI [N]")
    ap.add_argument("--onset", type=float_list("--onset", 0.0, 120.0), default=[3.0, 4.25],
                    help="LO,HI [s]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    a = ap.parse_args(argv)
    if not 1 <= a.n <= 10**6:
        ap.error(f"--n must be in [1, 1000000], got {a.n}")
    for name, v in (("--force", a.force), ("--onset", a.onset)):
        if len(v) != 2 or v[0] > v[1]:
            ap.error(f"{name} must be LO,HI with LO <= HI, got {v}")
    rows = make_trials(a.n, a.force, a.onset, a.seed)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    with a.out.open("w") as f:
        f.write("force_N,direction_deg,onset_s\n")
        for r in rows:
            f.write(f"{r[0]:.1f},{r[1]:.1f},{r[2]:.3f}\n")
    print(f"wrote {a.n} trials to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
