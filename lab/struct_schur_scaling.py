"""The structured Newton solve (``dense_head``) with and without the diagonal scaling of its
Schur complement, on random QPs of the whole-body controller's structure against PIQP.

Usage::

    python lab/struct_schur_scaling.py [--n 100] [--seed 0] --out FILE.json

Runs the code as it is checked out (the scaling is in ``qp_kkt._structured_kkt``; check out
the commit before it to measure without). Per condition number of H's head (10, 1e3, 1e5):
float64 with the solver's defaults and ``start="lsq"`` (solved, iterations against the dense
path's), and float32 with the WBC's solver (``wbc_jax.WBC_SOLVER``: 15 iterations, the
least-squares start, polishing; solved, relative error against PIQP).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # experiments/

from experiments.common import run_info  # noqa: E402
from kangaroo_mjx import qp_jax, wbc_jax  # noqa: E402
from kangaroo_mjx.qp_reference import piqp_solve, random_structured_qp, rel_err  # noqa: E402

K_HEAD = 18


def batch(rng, n, cond):
    probs = [random_structured_qp(rng, K_HEAD, 32, cond, m=12, p=6) for _ in range(n)]
    return [np.stack([p[i] for p in probs]) for i in range(9)], probs


def solver(opts):
    def one(H, g, lb, ub, A, l, u, Ae, be):
        return qp_jax.solve_qp(H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be,
                               **dataclasses.asdict(opts))
    return jax.jit(jax.vmap(one))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100, help="problems per condition number")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    a = ap.parse_args(argv)
    f64_struct = solver(qp_jax.SolverOptions(dense_head=K_HEAD, start="lsq"))
    f64_dense = solver(qp_jax.SolverOptions(start="lsq"))
    f32_struct = solver(dataclasses.replace(wbc_jax.WBC_SOLVER, dense_head=K_HEAD))
    out = dict(run=run_info(), n=a.n, seed=a.seed, rows=[])
    for cond in (10.0, 1e3, 1e5):
        rng = np.random.default_rng(a.seed + int(cond))
        arrays, probs = batch(rng, a.n, cond)
        refs = [piqp_solve(*p) for p in probs]
        s64, d64 = f64_struct(*arrays), f64_dense(*arrays)
        r32 = f32_struct(*[x.astype(np.float32) for x in arrays])
        err64 = [rel_err(s64.x[i], refs[i]) for i in range(a.n)]
        err32 = [rel_err(r32.x[i], refs[i]) for i in range(a.n)]
        row = dict(cond=cond,
                   f64_solved=int(np.sum(np.asarray(s64.status) == qp_jax.SOLVED)),
                   f64_dense_solved=int(np.sum(np.asarray(d64.status) == qp_jax.SOLVED)),
                   f64_iter_diff_max=int(np.max(np.abs(np.asarray(s64.iterations)
                                                       - np.asarray(d64.iterations)))),
                   f64_rel_err_max=float(np.max(err64)),
                   f32_solved=int(np.sum(np.asarray(r32.status) == qp_jax.SOLVED)),
                   f32_rel_err_median=float(np.median(err32)),
                   f32_rel_err_max=float(np.max(err32)))
        print(row, flush=True)
        out["rows"].append(row)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
