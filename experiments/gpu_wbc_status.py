"""Status codes of the WBC QP on a few states, per Newton solve (a quick device diagnostic).

Usage: ``PYTHONPATH=experiments python experiments/gpu_wbc_status.py [MODE ...]`` with MODE
among ``wbc_jax.NEWTON_MODES`` (default: structured dense). On 8 perturbed stance states it
prints each mode's ``qp_jax`` status codes (0 = SOLVED), iteration counts and final residuals,
once per matmul precision in ``$WBC_STATUS_PRECISIONS`` (comma-separated names of
``qp_jax.MATMUL_PRECISIONS``, default ``default,highest``, set as ``WBCConfig.qp_matmul_precision``:
``default`` is the platform's float32 matmul, TF32 on recent NVIDIA GPUs), and the largest
entry of the WBC Hessian outside the structure that ``dense_head`` assumes (0 expected). Written
for the GPU failure of 2026-12-15 (docs/benchmarks.md, section GPU); on the 2-core CPU both
modes solve all 8 states in 13-18 iterations.
"""
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np
from robustness import perturbed_states

from kangaroo_mjx import qp_jax
from kangaroo_mjx import wbc_jax as W
from kangaroo_mjx.walking_env import WalkingSim

sim = WalkingSim()
ctl = sim.ctl
B = 8
qpos, qvel = perturbed_states(sim, B, np.random.default_rng(0), 0.02, 0.05, 0.05)
s = sim.reset(qpos, qvel)
v = jnp.tile(jnp.asarray([0.3, 0.0], jnp.float32), (B, 1))
dyn, tgt = jax.jit(jax.vmap(ctl.wbc_targets))(s.ctl, s.data.qpos, s.data.qvel, v)
taus = {}
for prec in os.environ.get("WBC_STATUS_PRECISIONS", "default,highest").split(","):
    for mode in sys.argv[1:] or ["structured", "dense"]:
        cfg = ctl.wbc_cfg.replace(qp_newton=mode, qp_matmul_precision=prec)

        def solve(d, t, cfg=cfg):
            with jax.default_matmul_precision(cfg.qp_matmul_precision):
                qp = W.build_wbc_qp(cfg, d, t, ctl.tau_max)
            return W.solve_wbc(cfg, d, t, ctl.tau_max), W.solve_wbc_qp(cfg, qp)
        o, r = jax.jit(jax.vmap(solve))(dyn, tgt)
        taus[prec, mode] = np.asarray(o.tau)
        print(f"{prec:8s} {mode:15s} status", np.asarray(o.status).tolist(), "iters",
              np.asarray(o.iterations).tolist(), "primal", f"{float(r.primal_residual.max()):.2e}",
              "dual", f"{float(r.dual_residual.max()):.2e}", "gap", f"{float(r.gap.max()):.2e}",
              flush=True)
key0 = next(iter(taus))
for key, tau in taus.items():
    print(f"max |tau{key} - tau{key0}|: {float(np.abs(tau - taus[key0]).max()):.3e} N m")
qp = jax.jit(jax.vmap(lambda d, t: W.build_wbc_qp(ctl.wbc_cfg, d, t, ctl.tau_max)))(dyn, tgt)
H = np.asarray(qp.H)
k = sim.m.nv
off = np.ones(H.shape[1:], bool)
off[:k, :k] = False
off &= ~np.eye(H.shape[-1], dtype=bool)
print("max |H| off the structure", float(np.abs(H[:, off]).max()),
      "| status codes: SOLVED", qp_jax.SOLVED, "MAX_ITER_REACHED", qp_jax.MAX_ITER_REACHED,
      "INVALID_STRUCTURE", qp_jax.INVALID_STRUCTURE, "| device", jax.devices()[0].device_kind)
