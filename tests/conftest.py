"""Test-wide settings: float64 for cross-checks (float32 tests pass float32 arrays), and one
persistent XLA compilation cache for the run.

Many tests build their own simulator, controller or environment of the same model, and each new
object's jitted functions are traced and compiled anew (about 50 s for a controlled MJX chunk
on 2 CPU cores). With ``JAX_COMPILATION_CACHE_DIR`` set, the compiled code of an identical
program is read back from disk instead (about 13 s, the tracing and lowering left). The folder
is a fresh temporary one per run (``KANGAROO_TEST_JAX_CACHE=DIR`` names one to keep), so a run
never reads code compiled by an earlier one. The environment variables reach the tests'
subprocesses and pytest-xdist's workers: the controlling process loads this file before it
starts them, so ``make test``'s two workers share one folder, and a program that both compile
is compiled once (an entry read while the other worker still writes it fails to load, with a
warning, and is compiled again).
"""

import atexit
import os
import shutil
import tempfile

if os.environ.get("KANGAROO_TEST_JAX_CACHE"):
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ["KANGAROO_TEST_JAX_CACHE"]
else:
    _cache = tempfile.mkdtemp(prefix="kangaroo-test-jax-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ["KANGAROO_TEST_JAX_CACHE"] = _cache  # for the xdist workers started after this

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_enable_x64", True)
