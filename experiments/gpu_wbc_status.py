"""Status codes of the WBC QP on a few states, per Newton solve (a quick device diagnostic).

Usage: ``PYTHONPATH=experiments python experiments/gpu_wbc_status.py [MODE ...]`` with MODE
among ``wbc_jax.NEWTON_MODES`` (default: structured dense). On 8 perturbed stance states it
prints each mode's ``qp_jax`` status codes (0 = SOLVED), iteration counts and final residuals,
once per matmul precision in ``$WBC_STATUS_PRECISIONS`` (comma-separated names of
``qp_jax.MATMUL_PRECISIONS``, default ``default,highest``, set as ``WBCConfig.qp_matmul_precision``:
``default`` is the platform's float32 matmul, TF32 on recent NVIDIA GPUs), and the largest
entry of the WBC Hessian outside the structure that ``dense_head`` assumes (0 expected). Written
for the GPU failure of 2026-12-15 (docs/benchmarks.md, section GPU); on the 2-core CPU both
modes solve all 8 states, in 13-24 (structured) and 14-18 (dense) iterations. The setup is
shared with tf32_wbc_status.py (wbc_status_common.py).
"""
import os
import sys

import jax
import numpy as np
from wbc_status_common import walking_wbc_inputs, wbc_status

from kangaroo_mjx import qp_jax
from kangaroo_mjx import wbc_jax as W

ctl, dyn, tgt = walking_wbc_inputs()
taus = {}
for prec in os.environ.get("WBC_STATUS_PRECISIONS", "default,highest").split(","):
    for mode in sys.argv[1:] or ["structured", "dense"]:
        taus[prec, mode] = wbc_status(ctl, dyn, tgt, mode, prec)
key0 = next(iter(taus))
for key, tau in taus.items():
    print(f"max |tau{key} - tau{key0}|: {float(np.abs(tau - taus[key0]).max()):.3e} N m")
qp = jax.jit(jax.vmap(lambda d, t: W.build_wbc_qp(ctl.wbc_cfg, d, t, ctl.tau_max)))(dyn, tgt)
H = np.asarray(qp.H)
k = dyn.M.shape[-1]
off = np.ones(H.shape[1:], bool)
off[:k, :k] = False
off &= ~np.eye(H.shape[-1], dtype=bool)
print("max |H| off the structure", float(np.abs(H[:, off]).max()),
      "| status codes: SOLVED", qp_jax.SOLVED, "MAX_ITER_REACHED", qp_jax.MAX_ITER_REACHED,
      "INVALID_STRUCTURE", qp_jax.INVALID_STRUCTURE, "| device", jax.devices()[0].device_kind)
