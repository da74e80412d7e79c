"""cpu_batch: group_vmap matches jax.vmap, and batches that hung jaxlib 0.10's LAPACK finish.

The two regression tests run in a subprocess with a time limit, so a hang fails the test
instead of stalling the suite. Without the fixes both configurations hung on the 2-core CPU
(jaxlib 0.10.2): three independent batched 50 x 50 Cholesky factorisations in a vmapped loop
at B = 64, and ``jax.vmap(mjx.step)`` over 256 lanes in a scan.
"""

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.common import cpu_batch_error
from kangaroo_mjx.cpu_batch import cpu_group_size, group_vmap, lapack_inline_max


def _f(x, tree):
    return {"a": jnp.sin(x) * tree["w"].sum(), "b": (x[:2] @ tree["m"], tree["k"] + 1)}


@pytest.mark.parametrize("B, group", [(7, 3), (6, 3), (2, 3), (1, 1)])
def test_group_vmap_equals_vmap(B, group):
    rng = np.random.default_rng(B)
    x = jnp.asarray(rng.standard_normal((B, 4)))
    tree = {"w": jnp.asarray(rng.standard_normal((B, 3))),
            "m": jnp.asarray(rng.standard_normal((B, 2, 5))),
            "k": jnp.arange(B, dtype=jnp.int32)}
    ref = jax.vmap(_f)(x, tree)
    out = jax.jit(group_vmap(_f, nv=18, group=group))(x, tree)
    assert jax.tree.structure(out) == jax.tree.structure(ref)
    for o, r in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True):
        assert o.shape == r.shape and o.dtype == r.dtype
        np.testing.assert_array_equal(np.asarray(o), np.asarray(r))


def test_group_sizes_and_errors():
    # jaxlib 0.10.2 splits a batch when batch * ceil(n^3 / 3) >= 200 000
    for nv in (1, 12, 18, 50):
        per = -(-nv ** 3 // 3)
        g = lapack_inline_max(nv)
        assert g * per < 200_000 <= (g + 1) * per
        assert 1 <= cpu_group_size(nv) <= min(g, 64)
    assert cpu_batch_error([1, 64], 18, "cpu") is None
    assert cpu_batch_error([1024], 18, "gpu") is None
    msg = cpu_batch_error([1, 256], 18, "cpu")
    assert "--sizes" in msg and "102" in msg and "[256]" in msg
    with pytest.raises(ValueError, match="nv"):
        lapack_inline_max(0)
    with pytest.raises(ValueError, match="group"):
        group_vmap(_f, 18, group=0)
    with pytest.raises(ValueError, match="leading batch size"):
        group_vmap(_f, 18, group=2)(jnp.zeros((3, 4)), {"w": jnp.zeros((2, 3)),
                                                        "m": jnp.zeros((3, 2, 5)),
                                                        "k": jnp.zeros(3, jnp.int32)})


def _run(code, timeout_s):
    try:
        r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                           text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"did not finish within {timeout_s} s (the LAPACK hang?)")
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_qp_factorisations_under_vmap_do_not_hang():
    out = _run("""
        import jax, jax.numpy as jnp, numpy as np
        from kangaroo_mjx import qp_jax, qp_linalg
        B, n = 64, 50
        rng = np.random.default_rng(0)
        X = rng.standard_normal((3, B, n, n)).astype(np.float32)
        As = jnp.asarray(X @ np.swapaxes(X, -1, -2) + n * np.eye(n, dtype=np.float32))
        tiny = 1e-19

        def lane(A0, A1, A2):
            def body(i, acc):  # three independent factorisations per iteration
                return acc + sum(qp_linalg.chol_inv(A * (1.0 + 1e-3 * i), tiny)[0].sum()
                                 for A in (A0, A1, A2))
            return jax.lax.fori_loop(0, 50, body, 0.0)

        r = jax.jit(jax.vmap(lane))(As[0], As[1], As[2])
        ref = sum(np.linalg.inv(np.linalg.cholesky(np.asarray(A, np.float64) * (1 + 1e-3 * i)))
                  .sum(axis=(-1, -2)) for i in range(50) for A in As)
        print(float(np.max(np.abs(np.asarray(r) - ref) / np.abs(ref))))
        """, timeout_s=120)
    assert float(out.strip().splitlines()[-1]) < 1e-3


MJX_STEP_GROUPED = "group_vmap(lambda x: mjx.step(sim.mx, x), sim.m.nv)"


@pytest.mark.slow
def test_grouped_mjx_step_over_256_lanes_does_not_hang():
    out = _run(_MJX_SCRIPT.replace("STEP", MJX_STEP_GROUPED), timeout_s=300)
    finite, t, dt = out.strip().splitlines()[-1].split()
    assert finite == "True"
    assert abs(float(t) - 20 * float(dt)) < 1e-6


_MJX_SCRIPT = """
        import jax, jax.numpy as jnp, numpy as np
        from mujoco import mjx
        from kangaroo_mjx.cpu_batch import group_vmap
        from kangaroo_mjx.envs.walking_sim import WalkingSim
        sim = WalkingSim()
        q0, v0 = sim.keyframe_state()
        B = 256
        rng = np.random.default_rng(0)
        d0 = mjx.make_data(sim.mx).replace(qpos=jnp.asarray(q0, jnp.float32))
        d = jax.tree.map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), d0)
        d = d.replace(qvel=jnp.asarray(rng.uniform(-0.05, 0.05, (B, sim.m.nv)), jnp.float32))
        step = STEP
        roll = jax.jit(lambda d: jax.lax.scan(lambda d, _: (step(d), None), d, None,
                                              length=20)[0])
        d = jax.block_until_ready(roll(d))
        print(bool(np.all(np.isfinite(np.asarray(d.qpos)))), float(np.asarray(d.time)[0]),
              sim.m.opt.timestep)
        """


def test_nested_vmap_factorisations_match_numpy():
    """vmap(vmap(_chol_inv)) over 3 x 40 matrices of 50 x 50 (the CPU splits batches above 4 of
    them, so this runs in chunks folded across both vmaps): the inverse factors and pivots match
    numpy's, in float64 arithmetic on float32 inputs."""
    from kangaroo_mjx import qp_linalg

    rng = np.random.default_rng(3)
    n = 50
    X = rng.standard_normal((3, 40, n, n)).astype(np.float32)
    A = X @ np.swapaxes(X, -1, -2) + n * np.eye(n, dtype=np.float32)
    Linv, minp = jax.jit(jax.vmap(jax.vmap(lambda a: qp_linalg.chol_inv(a, 1e-19))))(A)
    L_ref = np.linalg.cholesky(A.astype(np.float64))
    Linv_ref = np.linalg.inv(L_ref)
    rel = np.linalg.norm(np.asarray(Linv) - Linv_ref) / np.linalg.norm(Linv_ref)
    assert rel < 1e-5, rel
    np.testing.assert_allclose(np.asarray(minp),
                               np.min(np.diagonal(L_ref, axis1=-2, axis2=-1), -1) ** 2, rtol=1e-4)
