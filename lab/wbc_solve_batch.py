"""How the WBC's QP solve scales with the batch on the CPU, and what its factorisations cost.

The whole-body QPs of ``--batch`` robots of the stance keyframe (float32, the default setup's
WBC, built as the controller builds them), solved under ``jit(vmap(...))`` with the default
solver and with one option changed at a time:

  - ``default``: ``wbc_jax.WBC_SOLVER`` (15 interior-point iterations, polishing; the
    (m + p) x (m + p) = 27 x 27 Schur complement factorised by LAPACK, in inline-sized chunks
    on the CPU, ``qp_linalg``);
  - ``unroll32``: the 27 x 27 factorisation unrolled into whole-array steps
    (``unroll_max_n=32``) instead of LAPACK;
  - ``nochunk``: one batched LAPACK call (``chunk_cpu_lapack=False``);
  - ``polish0``: no polishing; ``fixed10p0``: 10 iterations, fixed trip count, no polishing.

Each is timed as the median of 5 calls after two warm-ups. Usage (repository root)::

    PYTHONPATH=. python lab/wbc_solve_batch.py OUT.json [--batch 16,64,256]
"""

import argparse
import dataclasses
import json
import sys

import jax
import numpy as np

from experiments.bench_compile import keyframe_batch
from experiments.common import int_list, run_info, timeit
from kangaroo_mjx import config as config_lib
from kangaroo_mjx import wbc_jax

VARIANTS = {"default": {}, "unroll32": dict(unroll_max_n=32),
            "nochunk": dict(chunk_cpu_lapack=False), "polish0": dict(polish=0),
            "fixed10p0": dict(polish=0, loop="fixed", max_iter=10)}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--batch", type=int_list("--batch", 1, 4096), default=[16, 64, 256])
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    sim = config_lib.resolve("default", []).sim(mode="baseline")
    ctl = sim.ctl
    rows = []
    for B in a.batch:
        qp = keyframe_batch(sim, B)[-1]
        for name, opts in VARIANTS.items():
            cfg = dataclasses.replace(ctl.wbc_cfg,
                                      solver=dataclasses.replace(ctl.wbc_cfg.solver, **opts))
            f = jax.jit(jax.vmap(lambda qp, cfg=cfg: wbc_jax.solve_wbc_qp(cfg, qp)))
            res = jax.block_until_ready(f(qp))
            t = timeit(f, qp, repeats=5)
            solved = int(np.sum(np.asarray(res.status) == 0))
            rows.append(dict(batch=B, variant=name, solve_ms=1e3 * t, solved=solved,
                             iterations_max=int(np.max(np.asarray(res.iterations)))))
            print(f"B={B:4d} {name:10s} {1e3 * t:7.2f} ms  solved {solved}/{B}", flush=True)
    cmd = "PYTHONPATH=. python lab/wbc_solve_batch.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    with open(a.out, "w") as fh:
        json.dump(dict(run_info(command=cmd), rows=rows), fh, indent=1)


if __name__ == "__main__":
    main()
