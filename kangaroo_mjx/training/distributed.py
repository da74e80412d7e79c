"""Several processes (hosts) training one run: ``jax.distributed`` set-up and host-side helpers.

One process per host (or per GPU group), all running the same command. Each process calls
``initialize`` before any other JAX call; from then on ``jax.devices()`` lists the devices of
every process, and ``ppo.PPOTrainer`` (whose default is ``jax.devices()``) shards the
environment batch over all of them. The jitted training iteration is one SPMD program: XLA
inserts the all-reduce of the gradients and of the observation statistics across processes
(Gloo on the CPU, NCCL on GPUs), so a run over P processes with D devices each follows the
same iterates as one process with P x D devices (up to float32 summation order;
``tests/test_distributed.py`` checks it with 2 processes on the loopback interface).

How the processes find each other (``DistributedConfig``):

- ``coordinator_address`` ``HOST:PORT``: process 0 listens there, the others connect to it;
- ``num_processes`` (>= 1) and ``process_id`` (in [0, num_processes)).

``python -m kangaroo_mjx.training.train`` takes them as ``--coordinator``, ``--num-processes``
and ``--process-id``, or from the environment variables ``KANGAROO_COORDINATOR``,
``KANGAROO_NUM_PROCESSES`` and ``KANGAROO_PROCESS_ID`` (``DistributedConfig.from_env``). For
two hosts::

    # host a (10.0.0.1)                         # host b
    python -m kangaroo_mjx.training.train \\     python -m kangaroo_mjx.training.train \\
      --preset gpu --out /shared/run \\            --preset gpu --out /shared/run \\
      --coordinator 10.0.0.1:12355 \\              --coordinator 10.0.0.1:12355 \\
      --num-processes 2 --process-id 0            --num-processes 2 --process-id 1

Files: only process 0 (``is_primary``) writes the run folder (configuration, progress,
TensorBoard, curve, checkpoints, the bank cache); every process takes part in gathering a
checkpoint's sharded leaves (``host_array``). A resumed run reads the checkpoint in every
process, so the run folder must be on a file system all hosts see (or copied to each). Each
process records or loads the state bank itself (the recording is seeded, so the banks agree
on the CPU; on GPUs up to the non-deterministic order of XLA's reductions, which only moves
the start states a little).
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np

ENV_VARS = dict(coordinator_address="KANGAROO_COORDINATOR",
                num_processes="KANGAROO_NUM_PROCESSES", process_id="KANGAROO_PROCESS_ID")


@dataclasses.dataclass(frozen=True)
class DistributedConfig:
    """Where the processes of one run meet.

    Attributes:
      coordinator_address: ``HOST:PORT`` of process 0.
      num_processes: number of processes (>= 1).
      process_id: this process's index in [0, num_processes).

    Raises:
      ValueError: naming the bad field and its allowed range.
    """

    coordinator_address: str
    num_processes: int
    process_id: int

    def __post_init__(self):
        host, sep, port = str(self.coordinator_address).rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"coordinator_address must be HOST:PORT with a port in [1, 65535], "
                             f"got {self.coordinator_address!r}")
        if isinstance(self.num_processes, bool) or not isinstance(self.num_processes, int) \
                or self.num_processes < 1:
            raise ValueError(f"num_processes must be an integer >= 1, got {self.num_processes!r}")
        if isinstance(self.process_id, bool) or not isinstance(self.process_id, int) \
                or not 0 <= self.process_id < self.num_processes:
            raise ValueError(f"process_id must be an integer in [0, {self.num_processes - 1}] "
                             f"(num_processes = {self.num_processes}), got {self.process_id!r}")

    @classmethod
    def from_env(cls, environ=None) -> DistributedConfig | None:
        """The configuration from ``KANGAROO_COORDINATOR``, ``KANGAROO_NUM_PROCESSES`` and
        ``KANGAROO_PROCESS_ID``; None when none of them is set.

        Raises:
          ValueError: if only some are set, or one is not an integer where one is needed.
        """
        environ = os.environ if environ is None else environ
        got = {k: environ.get(v) for k, v in ENV_VARS.items()}
        if all(v is None for v in got.values()):
            return None
        missing = [ENV_VARS[k] for k, v in got.items() if v is None]
        if missing:
            raise ValueError(f"a multi-process run needs all of {', '.join(ENV_VARS.values())}; "
                             f"missing {', '.join(missing)}")
        ints = {}
        for k in ("num_processes", "process_id"):
            try:
                ints[k] = int(got[k])
            except ValueError:
                raise ValueError(f"{ENV_VARS[k]} must be an integer, got {got[k]!r}") from None
        return cls(got["coordinator_address"], **ints)


def initialize(cfg: DistributedConfig | None) -> None:
    """Join the run's processes (``jax.distributed.initialize``); nothing for None or a single
    process. Call it before any other JAX computation of the process."""
    if cfg is None or cfg.num_processes == 1:
        return
    jax.distributed.initialize(coordinator_address=cfg.coordinator_address,
                               num_processes=cfg.num_processes, process_id=cfg.process_id)


def is_primary() -> bool:
    """Whether this process writes the run's files (process 0; always True in one process)."""
    return jax.process_index() == 0


def host_array(x) -> np.ndarray:
    """The whole of a (possibly sharded, possibly multi-process) array as a NumPy array, on
    every process. With several processes every process must call it (a collective)."""
    if not isinstance(x, jax.Array) or x.is_fully_addressable or x.is_fully_replicated:
        return np.asarray(x)
    from jax.experimental import multihost_utils
    return np.asarray(multihost_utils.process_allgather(x, tiled=True))
