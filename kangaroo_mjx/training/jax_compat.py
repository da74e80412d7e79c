"""``jax.device_put_replicated`` for Brax 0.14 on jax >= 0.10, in this one place.

Brax 0.14.2's PPO (and its other agents) replicate the training state onto the local devices
with ``jax.device_put_replicated(x, devices)``, which jax 0.10 removed. ``device_put_replicated``
here does what it did: every leaf gains a leading axis of ``len(devices)`` copies, the copy
``i`` on ``devices[i]``, as one array sharded over a 1-D mesh of those devices (the layout a
``pmap`` over them consumes). ``install()`` puts it on the ``jax`` module where jax lacks it and
leaves jax alone where it still has its own; call it before Brax's training code runs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def device_put_replicated(x, devices):
    """Replicate the pytree ``x`` over ``devices`` along a new leading axis.

    Args:
      x: pytree of arrays (or scalars).
      devices: non-empty sequence of ``jax.Device``.

    Returns:
      The pytree with every leaf of shape ``[len(devices), *leaf.shape]``, copy ``i`` on
      ``devices[i]``.

    Raises:
      ValueError: for an empty device list.
    """
    devices = list(devices)
    if not devices:
        raise ValueError("devices must name at least one device, got an empty sequence")
    sharding = NamedSharding(Mesh(np.array(devices), ("devices",)), PartitionSpec("devices"))

    def put(leaf):
        leaf = jnp.asarray(leaf)
        shards = [jax.device_put(leaf[None], d) for d in devices]
        return jax.make_array_from_single_device_arrays((len(devices),) + leaf.shape, sharding,
                                                        shards)

    return jax.tree.map(put, x)


def install() -> bool:
    """Provide ``jax.device_put_replicated`` where jax lacks it.

    Returns:
      True if this module's function was installed, False if jax has (or was already given)
      one.
    """
    if hasattr(jax, "device_put_replicated"):
        return False
    jax.device_put_replicated = device_put_replicated
    return True
