"""Benchmark: the WBC's solver on the saved QPs of a pushed robot, against PIQP's torques.

``docs/results/wbc_replay/baseline_300N_0deg_qps.npz`` holds the 19 whole-body QPs of a 300 N
push whose interior-point solve did not converge (float32, stacked ``wbc_jax.WBCQP`` arrays;
its README says how they were captured). For each ``--variant NAME:SECTION.KEY=VALUE,...``
(``config``'s override syntax, e.g. ``"p0:wbc.solver.polish=0"``; default: one variant
``default``, the code's settings) and each ``--dtype``, the 19 QPs are solved in one vmapped
batch with that WBC configuration, and the torques each solution applies (``tau = A_a x + h_a``
from the QP's torque rows, clipped to the limits) are compared with those of PIQP's solution
(float64, 1e-12 tolerances). Reported per variant: QPs solved, the median and largest torque
difference [Nm], and the largest over the solved ones. Takes about a minute on the CPU.

Usage::

    python -m experiments.wbc_replay [--variant NAME:OVERRIDES ...] [--dtype float32,float64]
        [--out results/wbc_replay.json]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import checked_variants, choice_list, parse_variant, run_info
from kangaroo_mjx import config as config_lib
from kangaroo_mjx import qp_reference, wbc_jax
from kangaroo_mjx.results_io import write_json_atomic

SAVED = (pathlib.Path(__file__).resolve().parents[1]
         / "docs/results/wbc_replay/baseline_300N_0deg_qps.npz")
N_ACT = 12  # the torque rows come first in A
FIELDS = ("H", "g", "lb", "ub", "A", "l", "u", "A_eq", "b_eq", "G")


def load_qps(path, dtype) -> wbc_jax.WBCQP:
    """The saved QPs as one ``WBCQP`` with a leading [N] axis, in ``dtype``."""
    z = np.load(path)
    return wbc_jax.WBCQP(*(jnp.asarray(z[k], dtype) for k in FIELDS))


def applied_torques(qp: dict, x) -> np.ndarray:
    """[12] torques a solution ``x`` of one QP applies: the torque rows are ``A_a x`` with ``l =
    -tau_max - h_a``, ``u = tau_max - h_a``, so ``tau = A_a x + h_a``, clipped to ``tau_max``."""
    A, l, u = (np.asarray(qp[k], float)[:N_ACT] for k in ("A", "l", "u"))
    h_a, tau_max = -(l + u) / 2, (u - l) / 2
    return np.clip(A @ np.asarray(x, float) + h_a, -tau_max, tau_max)


def piqp_x(qp: dict) -> np.ndarray:
    """PIQP's solution (float64) of one QP given as ``{field: array}`` (``FIELDS``)."""
    return qp_reference.piqp_solve(*(np.asarray(qp[f], float) for f in FIELDS[:9]))


def piqp_torques(path) -> list[np.ndarray]:
    """PIQP's applied torques for every saved QP (float64)."""
    z = np.load(path)
    qps = [{f: z[f][k] for f in FIELDS} for k in range(z["H"].shape[0])]
    return [applied_torques(qp, piqp_x(qp)) for qp in qps]


def replay(path, variants, dtypes) -> list[dict]:
    """One row per (variant, dtype): module docstring."""
    z = np.load(path)
    ref = piqp_torques(path)
    rows = []
    for name, overrides in variants:
        cfg = config_lib.resolve("default", overrides).wbc
        solve = jax.jit(jax.vmap(lambda q, c=cfg: wbc_jax.solve_wbc_qp(c, q)))
        for dt in dtypes:
            res = solve(load_qps(path, jnp.dtype(dt)))
            solved = np.asarray(res.status) == 0
            d = np.array([np.abs(applied_torques({f: z[f][k] for f in FIELDS}, res.x[k])
                                 - ref[k]).max() for k in range(len(ref))])
            rows.append(dict(variant=name, overrides=overrides, dtype=dt, n=len(ref),
                             solved=int(solved.sum()), dtau_median_Nm=float(np.median(d)),
                             dtau_max_Nm=float(d.max()),
                             dtau_max_solved_Nm=float(d[solved].max()) if solved.any()
                             else None, dtau_Nm=[float(v) for v in d]))
            r = rows[-1]
            solved_max = ("-" if r["dtau_max_solved_Nm"] is None
                          else f"{r['dtau_max_solved_Nm']:.4f}")
            print(f"{name:>12} {dt}: solved {r['solved']:2d} of {r['n']}  |tau - PIQP's| "
                  f"median {r['dtau_median_Nm']:.4f} Nm, max {r['dtau_max_Nm']:.3f} Nm "
                  f"(solved: {solved_max})", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", type=parse_variant, action="append", default=None,
                    metavar="NAME:SECTION.KEY=VALUE,...",
                    help="WBC settings to solve with (repeatable; default: the defaults)")
    ap.add_argument("--dtype", type=choice_list("--dtype", ("float32", "float64")),
                    default=["float32"], help="comma-separated (default float32)")
    ap.add_argument("--qps", type=pathlib.Path, default=SAVED, help="saved QPs (.npz)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/wbc_replay.json"))
    a = ap.parse_args(argv)
    if not a.qps.is_file():
        ap.error(f"--qps {a.qps}: no such file")
    if "float64" in a.dtype:
        jax.config.update("jax_enable_x64", True)
    variants = checked_variants(ap, a.variant)
    info = run_info()
    print(info, flush=True)
    rows = replay(a.qps, variants, a.dtype)
    write_json_atomic(a.out, dict(info=info, qps=str(a.qps), rows=rows))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
