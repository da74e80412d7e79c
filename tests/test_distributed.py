"""training.distributed: the multi-process configuration's checks, and a run of 2 processes on
the loopback interface (2 CPU devices each) against one process with the same 4 devices: the
same checkpoint (parameters, normaliser, optimiser state, environment states), written once.

The processes run in subprocesses with JAX's float32 default, as in a real run.
"""

import json
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from toy_envs import TOY, checkpoint_leaves

from kangaroo_mjx.training.distributed import DistributedConfig


@pytest.mark.parametrize("args, match", [
    (("localhost", 2, 0), "HOST:PORT"),
    (("localhost:0", 2, 0), "port in"),
    (("localhost:12355", 0, 0), "num_processes must be an integer >= 1"),
    (("localhost:12355", 2, 2), r"process_id must be an integer in \[0, 1\]"),
    (("localhost:12355", 2, -1), r"process_id must be an integer in \[0, 1\]"),
])
def test_bad_configuration_names_the_field(args, match):
    with pytest.raises(ValueError, match=match):
        DistributedConfig(*args)


def test_configuration_from_the_environment():
    assert DistributedConfig.from_env({}) is None
    env = dict(KANGAROO_COORDINATOR="10.0.0.1:12355", KANGAROO_NUM_PROCESSES="2",
               KANGAROO_PROCESS_ID="1")
    assert DistributedConfig.from_env(env) == DistributedConfig("10.0.0.1:12355", 2, 1)
    with pytest.raises(ValueError, match="missing KANGAROO_PROCESS_ID"):
        DistributedConfig.from_env({k: v for k, v in env.items() if k != "KANGAROO_PROCESS_ID"})
    with pytest.raises(ValueError, match="KANGAROO_NUM_PROCESSES must be an integer"):
        DistributedConfig.from_env(dict(env, KANGAROO_NUM_PROCESSES="two"))


def test_command_line_refuses_incomplete_flags():
    r = subprocess.run([sys.executable, "-m", "kangaroo_mjx.training.train", "--coordinator",
                        "127.0.0.1:12355"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "--coordinator, --num-processes and --process-id go together" in r.stderr


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_code(run_dir, devices, dist):
    sets = [f"ppo.{k}={json.dumps(v)}" for k, v in TOY.items()]
    return textwrap.dedent(f"""
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count={devices}"
        sys.path.insert(0, "tests")
        from kangaroo_mjx.training import distributed, train
        distributed.initialize({dist!r} and distributed.DistributedConfig(*{dist!r}))
        import jax, toy_envs
        assert len(jax.devices()) == 4, jax.devices()
        cfg = train.resolve_config("cpu", {sets!r})
        cfg["run"]["iterations"] = 2
        cfg["run"]["checkpoint_every"] = 2
        train.train(cfg, {str(run_dir)!r}, build_fn=toy_envs.build)
        print("process", jax.process_index(), "of", jax.process_count())
    """)


@pytest.mark.slow
def test_two_processes_on_loopback_equal_one_process(tmp_path):
    one = tmp_path / "one"
    r = subprocess.run([sys.executable, "-c", _run_code(one, 4, None)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    two = tmp_path / "two"
    addr = f"127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([sys.executable, "-c", _run_code(two, 2, (addr, 2, i))],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    outs = []
    for p in procs:
        try:
            outs.append(p.communicate(timeout=600))
        finally:
            p.kill()
    for p, (_out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-4000:]
    assert "process 0 of 2" in outs[0][0] and "process 1 of 2" in outs[1][0]
    a, b = checkpoint_leaves(one)[0], checkpoint_leaves(two)[0]
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.shape == y.shape
        np.testing.assert_allclose(x, y, rtol=2e-4, atol=2e-5)
    # the progress was written once (by process 0): a header and one row per iteration
    assert len((two / "progress.csv").read_text().splitlines()) == 1 + 2
