"""What the experiment scripts share: run headers, batch tiling, timing, argument parsing.

Scripts are run from the repository root as ``python -m experiments.NAME`` (``make demo`` and
``make bench`` do so), which puts the root on the import path for ``experiments.common``.
"""

from __future__ import annotations

import argparse
import datetime
import logging
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.cpu_batch import lapack_inline_max
from kangaroo_mjx.results_io import tree_commit

# read once, when a script starts: a result names the tree its run began with, even where a
# commit is made (or the checkout changes) while a long run is on its way
START_COMMIT = tree_commit()


def run_info(**extra) -> dict:
    """The header of a result file: date, device, platform, versions, the commit the run
    started from (``START_COMMIT``), and ``extra``."""
    dev = jax.devices()[0]
    info = dict(date=datetime.date.today().isoformat(),
                device=str(getattr(dev, "device_kind", dev)), platform=dev.platform,
                jax=jax.__version__, python=platform.python_version(),
                host_cpu=platform.processor() or platform.machine() or "unknown",
                commit=START_COMMIT)
    info.update(extra)
    return info


def setup_logging(quiet: bool = False) -> None:
    """Progress lines of the package's loggers (e.g. ``envs.runners``) on stderr; other
    libraries' (MJX's and JAX's device notes) only from WARNING up."""
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    logging.getLogger("kangaroo_mjx").setLevel(logging.WARNING if quiet else logging.INFO)


def tile(tree, B: int):
    """Every leaf of ``tree`` repeated along a new leading batch axis of size B."""
    return jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a), (B,) + jnp.shape(a)), tree)


def robot_log(log, i: int):
    """Robot ``i``'s log from a batched log (leaves [B, T, ...]) as numpy arrays [T, ...]."""
    return jax.tree.map(lambda a: np.asarray(a[i]), log)


def timeit(fn, *args, repeats: int = 5, warmups: int = 2) -> float:
    """Median wall time [s] of ``fn(*args)``, blocking on the output, after ``warmups`` calls
    (two by default: the outputs of a first call can retrace once)."""
    for _ in range(warmups):
        jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def first_call(fn, *args):
    """(wall time [s] of the first call, compile included, its output)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0, out


def _list_of(kind, name: str, lo=None, hi=None):
    def parse(text):
        try:
            vals = [kind(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be comma-separated {kind.__name__}s, got {text!r}") from None
        if not vals:
            raise argparse.ArgumentTypeError(f"{name} needs at least one value, got {text!r}")
        bad = [v for v in vals if (lo is not None and v < lo) or (hi is not None and v > hi)]
        if bad:
            raise argparse.ArgumentTypeError(f"{name} values must lie in [{lo}, {hi}], got {bad}")
        return vals
    return parse


def int_list(name: str, lo: int | None = None, hi: int | None = None):
    """argparse type: comma-separated ints in [lo, hi]; errors name the argument."""
    return _list_of(int, name, lo, hi)


def float_list(name: str, lo: float | None = None, hi: float | None = None):
    """argparse type: comma-separated floats in [lo, hi]; errors name the argument."""
    return _list_of(float, name, lo, hi)


def choice_list(name: str, choices):
    """argparse type: comma-separated names, each one of ``choices``."""
    def parse(text):
        vals = [x for x in text.split(",") if x]
        bad = [v for v in vals if v not in choices]
        if bad or not vals:
            raise argparse.ArgumentTypeError(f"{name} entries must be among {tuple(choices)}, "
                                             f"got {text!r}")
        return vals
    return parse


def cpu_batch_error(sizes, nv: int, platform_name: str, arg: str = "--sizes") -> str | None:
    """Message for plain-vmap batch sizes that can hang jaxlib 0.10's CPU LAPACK kernels, else
    None. Benchmarks time one vmapped call as it is, so instead of grouping the lanes
    (``cpu_batch.group_vmap``) they refuse such sizes.

    Args:
      sizes: batch sizes asked for.
      nv: the model's degrees of freedom.
      platform_name: ``jax.devices()[0].platform``.
      arg: the command-line argument the sizes came from, named in the message.
    """
    g = lapack_inline_max(nv)
    big = [b for b in sizes if b > g]
    if platform_name != "cpu" or not big:
        return None
    return (f"{arg}: on the CPU a vmap of more than {g} lanes (nv = {nv}) can hang in jaxlib "
            f"0.10's LAPACK kernels (see kangaroo_mjx/cpu_batch.py); got {big}")


def parse_variant(text: str) -> tuple[str, list[str]]:
    """``NAME:SECTION.KEY=VALUE,...`` -> (name, overrides); ``NAME`` alone has none."""
    name, _, rest = text.partition(":")
    if not name.strip():
        raise argparse.ArgumentTypeError(f"--variant needs a NAME before ':', got {text!r}")
    return name.strip(), [x.strip() for x in rest.split(",") if x.strip()]


def split_sim_overrides(overrides) -> tuple[list[str], dict]:
    """(the setup's overrides, ``SimConfig`` keywords) of a variant's overrides, where
    ``sim.KEY=VALUE`` sets a field of ``envs.walking_sim.SimConfig`` (``config``'s value
    syntax, e.g. ``sim.shared_forward=false``).

    Raises:
      ValueError: naming an override ``sim.KEY`` whose KEY is not a SimConfig field, or
        whose value the config refuses.
    """
    from kangaroo_mjx.envs.walking_sim import SimConfig

    setup, cfg, named = [], SimConfig(), []
    for text in overrides:
        if not text.startswith("sim."):
            setup.append(text)
            continue
        _, path, value = config_lib.parse_override(text, ("sim",))
        try:  # config's own field lookup, kind check and validation
            cfg = config_lib.set_field("sim", cfg, path, value)
            named.append(path[0])
        except (TypeError, ValueError) as e:
            raise ValueError(f"--set {text!r}: {e}") from None
    return setup, {name: getattr(cfg, name) for name in named}


def checked_variants(ap: argparse.ArgumentParser, variants, sim_ok: bool = False):
    """``--variant`` values (default: one variant ``default`` with no overrides), each checked
    against ``config.resolve`` (with ``sim_ok``, ``sim.KEY=VALUE`` against ``SimConfig``:
    ``split_sim_overrides``); a bad override is a usage error naming it."""
    variants = variants or [("default", [])]
    try:
        for _, over in variants:
            config_lib.resolve("default", split_sim_overrides(over)[0] if sim_ok else over)
    except ValueError as e:
        ap.error(str(e))
    return variants
