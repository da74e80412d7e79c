"""Shared by gpu_wbc_status.py and tf32_wbc_status.py: WBC inputs of walking states, and one
status line per (Newton solve, matmul precision)."""
import jax
import jax.numpy as jnp
import numpy as np
from robustness import perturbed_states

from kangaroo_mjx import wbc_jax as W
from kangaroo_mjx.walking_env import WalkingSim


def walking_wbc_inputs(n=8, seed=0):
    """(controller, DynamicsQuantities, WBCTargets) of n perturbed stance states at 0.3 m/s,
    batched [n, ...]."""
    sim = WalkingSim()
    ctl = sim.ctl
    qpos, qvel = perturbed_states(sim, n, np.random.default_rng(seed), 0.02, 0.05, 0.05)
    s = sim.reset(qpos, qvel)
    v = jnp.tile(jnp.asarray([0.3, 0.0], jnp.float32), (n, 1))
    dyn, tgt = jax.jit(jax.vmap(ctl.wbc_targets))(s.ctl, s.data.qpos, s.data.qvel, v)
    return ctl, dyn, tgt


def wbc_status(ctl, dyn, tgt, mode, precision, label=""):
    """Solve the batch with ``qp_newton=mode`` and ``qp_matmul_precision=precision``, print
    the status codes, iterations and largest residuals, and return the torques [n, 12]."""
    cfg = ctl.wbc_cfg.replace(qp_newton=mode, qp_matmul_precision=precision)

    o, r = jax.jit(jax.vmap(lambda d, t: W.solve_wbc_with_result(cfg, d, t, ctl.tau_max)))(
        dyn, tgt)
    print(f"{label}{precision:8s} {mode:15s} status {np.asarray(o.status).tolist()} iters "
          f"{np.asarray(o.iterations).tolist()} primal {float(r.primal_residual.max()):.2e} "
          f"dual {float(r.dual_residual.max()):.2e} gap {float(r.gap.max()):.2e}", flush=True)
    return np.asarray(o.tau)
