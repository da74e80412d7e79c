"""Batched simulation on the CPU without jaxlib 0.10's LAPACK deadlock.

jaxlib 0.10's CPU LAPACK kernels (``lapack_spotrf_ffi`` and its kin) split a batched call into
chunks on XLA's intra-op thread pool and wait for the chunks from inside that pool, whenever the
pool has at least two threads and ``batch * n^3 / 3 >= 200 000`` (read from the disassembled
``jax::CholeskyFactorization::Kernel`` of jaxlib 0.10.2). When the waiting calls occupy every
worker, nothing runs the chunks and the program hangs for good, with no error. MJX factorises
the ``nv x nv`` mass matrix and its Newton solver's Hessian with ``jax.scipy.linalg.cho_factor``:
for the Kangaroo (nv = 18) the split starts at 103 lanes, and on the 2-core CPU a bare
``jax.vmap(mjx.step)`` over 256 lanes in a ``lax.scan`` hung (both workers parked in
``ParallelBatchMap``), as did the controlled rollout of ``experiments/robustness.py --n-envs
256``. jaxlib 0.11 runs the batch inline; the GPU is not affected.

``group_vmap(fn, nv)`` is ``jax.vmap(fn)`` on other platforms. On the CPU it runs the batch as
groups of at most ``cpu_group_size(nv)`` lanes, one group after another (``lax.map`` over the
groups, ``vmap`` within each), padding the batch to whole groups with copies of its first lane
and dropping them from the result. The lanes are independent, so the result is that of the
plain vmap. The CPU gains little from wider vmaps, so the grouping costs nothing measurable
there (docs/benchmarks.md). The QP solver's own factorisations avoid the split in their own way
(``qp_linalg``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

# jaxlib 0.10.2's CPU LAPACK kernels run a batch inline while batch * n^3 / 3 stays below this
LAPACK_SPLIT_FLOPS = 200_000
# upper bound of a CPU group, well inside the range where wider vmaps stop paying off
MAX_CPU_GROUP = 64


def lapack_inline_max(nv: int) -> int:
    """Largest number of lanes whose ``nv x nv`` Cholesky factorisations LAPACK runs inline.

    Args:
      nv: size of the factorised matrices (the model's degrees of freedom), >= 1.

    Raises:
      ValueError: for nv < 1.
    """
    if isinstance(nv, bool) or not isinstance(nv, int) or nv < 1:
        raise ValueError(f"nv must be an int >= 1, got {nv!r}")
    per = -(-nv ** 3 // 3)  # ceil(nv^3 / 3): the kernel's work estimate per matrix
    return max(1, (LAPACK_SPLIT_FLOPS - 1) // per)


def cpu_group_size(nv: int) -> int:
    """Lanes per group of ``group_vmap`` on the CPU: ``lapack_inline_max(nv)``, at most
    ``MAX_CPU_GROUP``."""
    return min(MAX_CPU_GROUP, lapack_inline_max(nv))


def map_in_groups(batched_fn, args, group: int):
    """``batched_fn(*args)`` computed ``group`` lanes at a time, one group after another.

    The leading axis of every leaf of ``args`` (one size B) is padded to whole groups with
    copies of lane 0, split into ``ceil(B / group)`` groups that ``lax.map`` hands to
    ``batched_fn`` one after another, and the padding is dropped from the result.

    Args:
      batched_fn: function of pytrees with a leading batch axis, returning such pytrees, whose
        lanes are independent (e.g. a ``jax.vmap``).
      args: tuple of pytrees whose leaves share a leading batch size B.
      group: lanes per call, >= 1.

    Returns:
      ``batched_fn``'s outputs over all B lanes, leaves [B, ...].
    """
    (B,) = {x.shape[0] for x in jax.tree.leaves(args)}
    n_groups = -(-B // group)
    pad = n_groups * group - B

    def to_groups(x):
        if pad:
            x = jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)], 0)
        return x.reshape((n_groups, group) + x.shape[1:])

    out = jax.lax.map(lambda a: batched_fn(*a), jax.tree.map(to_groups, args))
    return jax.tree.map(lambda y: y.reshape((n_groups * group,) + y.shape[2:])[:B], out)


def group_vmap(fn, nv: int, *, group: int | None = None):
    """``jax.vmap(fn)`` over the leading axis of every argument, in groups on the CPU.

    Args:
      fn: function of unbatched pytrees, returning a pytree.
      nv: size of the matrices MJX factorises (``MjModel.nv``), which sets the group size.
      group: override of the CPU group size (lanes per group), for tests; None =
        ``cpu_group_size(nv)``.

    Returns:
      A function of pytrees whose leaves share a leading batch axis [B, ...], returning fn's
      outputs stacked along a leading [B] axis. The platform is read from
      ``jax.default_backend()`` when the function is traced.

    Raises:
      ValueError: for a group size < 1.
    """
    g = cpu_group_size(nv) if group is None else group
    if not isinstance(g, int) or g < 1:
        raise ValueError(f"group must be an int >= 1, got {group!r}")
    vfn = jax.vmap(fn)

    def run(*args):
        sizes = {x.shape[0] for x in jax.tree.leaves(args)}
        if len(sizes) != 1:
            raise ValueError(f"every argument leaf needs the same leading batch size, got "
                             f"{sorted(sizes)}")
        (B,) = sizes
        if jax.default_backend() != "cpu" or B <= g:
            return vfn(*args)
        return map_in_groups(vfn, args, g)

    return run
