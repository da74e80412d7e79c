"""The WBC QP with TF32 matrix products emulated on the CPU (a test of the GPU failure's lead).

XLA:GPU computes float32 matrix products in TF32 on Ampere and later cards unless the precision
is raised: the operands are rounded to a 10-bit mantissa (relative error up to 2^-11, about
4.9e-4), the sums stay in float32. On the H100 of 2026-12-15, 1000 robots with the structured
WBC Newton solve fell within 0.83 s with every WBC QP unsolved, while the same code walks on the
CPU (docs/benchmarks.md, section GPU). This script reproduces the GPU's arithmetic on the CPU
with ``kangaroo_mjx.tf32_emulation``: float32 operands are rounded to TF32 whenever a product's
precision is left at DEFAULT, as XLA:GPU does, and products at HIGH or HIGHEST stay exact. Two
scopes are run: every float32 product rounded (matrix-vector ones too: the pessimistic end of
what the GPU does), and matrix-matrix products only (the GEMM kernels that use TF32).

Usage: ``PYTHONPATH=experiments python experiments/tf32_wbc_status.py [MODE ...]`` (MODE among
``wbc_jax.NEWTON_MODES``; default structured dense). For each mode and
``WBCConfig.qp_matmul_precision`` in (default, highest) (default only for the matrix-matrix
scope) it prints the QP status codes (0 = SOLVED, 1 = MAX_ITER_REACHED), iterations and
residuals on 8 perturbed stance states, and the torque difference to the exact float32 solve.
The dynamics quantities are computed once, exactly (the emulation is switched on for the QP
only).
"""
import contextlib
import sys

import jax.numpy as jnp
import numpy as np
from wbc_status_common import walking_wbc_inputs, wbc_status

from kangaroo_mjx.tf32_emulation import emulated_tf32, round_tf32


def main(modes):
    x = jnp.asarray([1.0, 1.0 + 2.0**-12, 1.0 + 3 * 2.0**-12, 3.14159265], jnp.float32)
    print("TF32 rounding check:", np.asarray(round_tf32(x)).tolist(),
          "(expected 1.0, 1.0, 1.0009765625, 3.140625)")
    ctl, dyn, tgt = walking_wbc_inputs()
    exact = {}
    for emulate in (False, "all", "gemm"):
        what = f"TF32 ({emulate} products)" if emulate else "exact float32"
        with emulated_tf32(emulate) if emulate else contextlib.nullcontext():
            for prec in ("default", "highest") if emulate != "gemm" else ("default",):
                for mode in modes:
                    tau = wbc_status(ctl, dyn, tgt, mode, prec, label=f"{what:21s} ")
                    exact.setdefault((prec, mode), tau)
                    print(f"{'':21s} max |tau - exact float32| "
                          f"{float(np.abs(tau - exact[prec, mode]).max()):.3e} N m")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["structured", "dense"]))
