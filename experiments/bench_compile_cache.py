"""What JAX's persistent compilation cache saves on the controlled MJX step.

Usage::

    python -m experiments.bench_compile_cache [--mode baseline] [--out FILE.json]

Each new ``WalkingSim`` / ``ChunkRunner`` traces and compiles its jitted chunk anew, even for
a program compiled before in the same process (the functions are new closures). This runs the
same thing in three fresh processes, one after the other: without a cache (two simulators
built in turn), with an empty cache folder (two simulators: the second reads the first's
compiled code back), and once more with the now filled folder (a new process, as a second
``make demo`` would be). Each simulator runs one 20 ms chunk from rest; the time is the wall
time of building it and running that chunk (tracing, lowering, compiling or loading, and 20
controlled ticks). Prints and writes ``{"off": [t1, t2], "cold": [t1, t2], "warm": [t1]}``
[s] with the run header.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

CHILD = """
import json, sys, time
import jax.numpy as jnp
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
out = []
for _ in range(int(sys.argv[2])):
    t = time.perf_counter()
    sim = WalkingSim(cfg=SimConfig(mode=sys.argv[1], max_pushes=1))
    ChunkRunner(sim, chunk_s=0.02).run(sim.reset(), 0.02, jnp.asarray([0.3, 0.0]),
                                       Pushes.make([], 1))
    out.append(time.perf_counter() - t)
print("RESULT", json.dumps(out))
"""


def _child(mode: str, n: int, cache: str | None) -> list:
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    if cache is not None:
        env.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")
    r = subprocess.run([sys.executable, "-c", CHILD, mode, str(n)], capture_output=True,
                       text=True, env=env, timeout=1800)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-3000:])
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_compile_cache",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("baseline", "parametrised", "parametrised_qp"),
                    default="baseline")
    ap.add_argument("--out", type=pathlib.Path, default=None)
    a = ap.parse_args(argv)
    from experiments.common import run_info

    res = {}
    with tempfile.TemporaryDirectory(prefix="kangaroo-jax-cache-") as cache:
        for name, n, c in (("off", 2, None), ("cold", 2, cache), ("warm", 1, cache)):
            res[name] = _child(a.mode, n, c)
            print(f"{name:5s} " + "  ".join(f"{t:6.1f} s" for t in res[name]), flush=True)
    doc = dict(run_info(command="python -m experiments.bench_compile_cache "
                        + " ".join(sys.argv[1:] if argv is None else argv)),
               mode=a.mode, seconds=res)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
