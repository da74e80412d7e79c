"""How many operations one interior-point iteration of the WBC QP compiles to (XLA, this device).

On a GPU each operation of the iteration's loop body is at least one kernel launch, and on the
CPU one runtime call; for a batch of small QPs the iteration's time follows that count more
than its arithmetic (docs/benchmarks.md). This compiles ``jit(vmap(wbc_jax.solve_wbc_qp))`` for
``--batch`` lanes of one WBC QP (the stance keyframe's, double support) with the controller's
WBC settings and counts the instructions of the ``while`` loop's body in the optimised HLO, by
kind (``fusion``, ``dot``, ``custom-call``, ...; parameters, tuples and bitcasts are not
operations at run time and are listed apart).

    python -m experiments.qp_op_count [--batch 64] [--wbc-newton structured_stacked]
        [--out results/qp_op_count.json]
"""

from __future__ import annotations

import argparse
import collections
import re
import sys

import jax
import jax.numpy as jnp

from experiments.common import run_info, tile
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.envs.walking_sim import WalkingSim
from kangaroo_mjx.results_io import write_json_atomic

NOT_RUN = ("parameter", "get-tuple-element", "tuple", "bitcast", "constant")


def loop_body_ops(hlo_text: str) -> collections.Counter:
    """Instruction kinds of the largest ``while`` body in an optimised HLO module's text."""
    bodies = re.findall(r"body=%?([\w.\-]+)", hlo_text)
    best = collections.Counter()
    for name in set(bodies):
        m = re.search(r"^%?" + re.escape(name) + r" .*?\{\n(.*?)\n\}", hlo_text, re.S | re.M)
        if not m:
            continue
        ops = collections.Counter(re.findall(r"= \S+ ([a-z][\w\-]*)\(", m.group(1)))
        if sum(ops.values()) > sum(best.values()):
            best = ops
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64, help="lanes (vmap) [1, 65536]")
    ap.add_argument("--wbc-newton", choices=wbc_jax.NEWTON_MODES, default=None,
                    help="the WBC QP's Newton solve (default: the controller's)")
    ap.add_argument("--out", default="results/qp_op_count.json")
    a = ap.parse_args(argv)
    if not 1 <= a.batch <= 65536:
        ap.error(f"--batch must be in [1, 65536], got {a.batch}")
    sim = WalkingSim()
    ctl = sim.ctl
    if a.wbc_newton is not None:
        ctl.wbc_cfg = ctl.wbc_cfg.replace(qp_newton=a.wbc_newton)
    q, v = sim.keyframe_state()
    state = ctl.init(jnp.asarray(q, jnp.float32), jnp.asarray(v, jnp.float32))
    dyn, tgt = jax.jit(ctl.wbc_targets)(state, jnp.asarray(q, jnp.float32),
                                        jnp.asarray(v, jnp.float32),
                                        jnp.asarray([0.3, 0.0], jnp.float32))
    qp = tile(wbc_jax.build_wbc_qp(ctl.wbc_cfg, dyn, tgt, ctl.tau_max), a.batch)
    solve = jax.jit(jax.vmap(lambda p: wbc_jax.solve_wbc_qp(ctl.wbc_cfg, p).x))
    ops = loop_body_ops(solve.lower(qp).compile().as_text())
    run = {k: n for k, n in ops.most_common() if k not in NOT_RUN}
    out = dict(info=run_info(), batch=a.batch, qp_newton=ctl.wbc_cfg.qp_newton,
               loop_body_ops=sum(run.values()), by_kind=run,
               not_run={k: ops[k] for k in NOT_RUN if ops[k]})
    print(f"{ctl.wbc_cfg.qp_newton}, B = {a.batch}: {out['loop_body_ops']} operations per "
          f"iteration {run}", flush=True)
    write_json_atomic(a.out, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
