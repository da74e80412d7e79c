"""Status of the WBC QP on walking states, per Newton solve and matmul precision.

On ``--n`` perturbed stance states (the perturbations of ``experiments/robustness.py``) at
0.3 m/s it solves the WBC QP once per Newton solve (``wbc_jax.NEWTON_MODES``) and
``WBCConfig.qp_matmul_precision`` and prints the ``qp_jax`` status codes (0 = SOLVED, 1 =
MAX_ITER_REACHED), iterations, largest residuals and the torque difference to the first
solve, and the largest entry of the WBC Hessian outside the structure that ``dense_head``
assumes (0 expected).

``--emulate-tf32 {gemm,all}`` runs the solves with XLA:GPU's TF32 products emulated on the CPU
(``tools.tf32_emulation``: float32 operands of DEFAULT-precision products rounded to a 10-bit
mantissa; ``gemm`` rounds matrix-matrix products only, ``all`` every product). The dynamics
quantities are computed exactly, before the emulation is switched on.

Usage: ``python -m tools.wbc_status [--modes structured,dense] [--precisions default,highest]
[--emulate-tf32 gemm]``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import choice_list, tile
from kangaroo_mjx import qp_jax, wbc_jax
from kangaroo_mjx.envs.walking_sim import WalkingSim


def walking_wbc_inputs(n: int = 8, seed: int = 0):
    """(controller, DynamicsQuantities, WBCTargets) of n perturbed stance states at 0.3 m/s,
    batched [n, ...]."""
    sim = WalkingSim()
    ctl = sim.ctl
    qpos, qvel = sim.perturbed_states(n, np.random.default_rng(seed), 0.02, 0.05, 0.05)
    s = sim.reset(qpos, qvel)
    v = tile(jnp.asarray([0.3, 0.0], jnp.float32), n)
    dyn, tgt = jax.jit(jax.vmap(ctl.wbc_targets))(s.ctl, s.data.qpos, s.data.qvel, v)
    return ctl, dyn, tgt


def wbc_status(ctl, dyn, tgt, mode: str, precision: str, label: str = ""):
    """Solve the batch with ``qp_newton=mode`` and ``qp_matmul_precision=precision``, print
    the status codes, iterations and largest residuals, and return the torques [n, 12]."""
    cfg = ctl.wbc_cfg.replace(qp_newton=mode, qp_matmul_precision=precision)
    o, r = jax.jit(jax.vmap(lambda d, t: wbc_jax.solve_wbc_with_result(cfg, d, t, ctl.tau_max)))(
        dyn, tgt)
    print(f"{label}{precision:8s} {mode:15s} status {np.asarray(o.status).tolist()} iters "
          f"{np.asarray(o.iterations).tolist()} primal {float(r.primal_residual.max()):.2e} "
          f"dual {float(r.dual_residual.max()):.2e} gap {float(r.gap.max()):.2e}", flush=True)
    return np.asarray(o.tau)


def off_structure_max(ctl, dyn, tgt) -> float:
    """Largest |H| entry off ``blockdiag(H[:nv, :nv], diagonal)`` over the batch."""
    qp = jax.jit(jax.vmap(lambda d, t: wbc_jax.build_wbc_qp(ctl.wbc_cfg, d, t, ctl.tau_max)))(
        dyn, tgt)
    H = np.asarray(qp.H)
    k = dyn.M.shape[-1]
    off = np.ones(H.shape[1:], bool)
    off[:k, :k] = False
    off &= ~np.eye(H.shape[-1], dtype=bool)
    return float(np.abs(H[:, off]).max())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=choice_list("--modes", wbc_jax.NEWTON_MODES),
                    default=["structured", "dense"], help="WBC Newton solves, comma-separated")
    ap.add_argument("--precisions", type=choice_list("--precisions", qp_jax.MATMUL_PRECISIONS),
                    default=["default", "highest"], help="qp_matmul_precision values")
    ap.add_argument("--emulate-tf32", choices=("gemm", "all"), default=None)
    ap.add_argument("--n", type=int, default=8, help="number of walking states")
    a = ap.parse_args(argv)
    ctl, dyn, tgt = walking_wbc_inputs(a.n)
    print(f"device {jax.devices()[0].device_kind}; max |H| off the structure "
          f"{off_structure_max(ctl, dyn, tgt):.3e}", flush=True)
    if a.emulate_tf32:
        from tools.tf32_emulation import emulated_tf32
        ctx = emulated_tf32(a.emulate_tf32)
    else:
        ctx = contextlib.nullcontext()
    label = f"TF32 ({a.emulate_tf32}) " if a.emulate_tf32 else ""
    taus = {}
    with ctx:
        for prec in a.precisions:
            for mode in a.modes:
                taus[prec, mode] = wbc_status(ctl, dyn, tgt, mode, prec, label=label)
    key0 = next(iter(taus))
    for key, tau in taus.items():
        print(f"max |tau{key} - tau{key0}|: {float(np.abs(tau - taus[key0]).max()):.3e} N m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
