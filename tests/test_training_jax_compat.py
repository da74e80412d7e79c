"""training.jax_compat: the replicated pytree has the layout Brax's pmapped training expects."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx.training import jax_compat


def test_replicates_every_leaf_on_every_device():
    devices = jax.local_devices()
    tree = {"w": jnp.arange(6.0).reshape(2, 3), "step": jnp.asarray(7, jnp.int32), "s": 1.5}
    out = jax_compat.device_put_replicated(tree, devices)
    n = len(devices)
    assert out["w"].shape == (n, 2, 3) and out["step"].shape == (n,) and out["s"].shape == (n,)
    assert out["step"].dtype == jnp.int32
    for i in range(n):
        np.testing.assert_array_equal(np.asarray(out["w"][i]), np.asarray(tree["w"]))
    assert {s.device for s in out["w"].addressable_shards} == set(devices)
    # what a pmap over the devices makes of it: one copy per device
    summed = jax.pmap(lambda t: t["w"].sum() + t["step"], devices=devices)(out)
    np.testing.assert_array_equal(np.asarray(summed), np.full(n, 15.0 + 7))


def test_empty_device_list_is_refused_and_install_is_idempotent():
    with pytest.raises(ValueError, match="devices"):
        jax_compat.device_put_replicated({"a": 1.0}, [])
    had = hasattr(jax, "device_put_replicated")
    first = jax_compat.install()
    assert first == (not had)
    assert jax_compat.install() is False
    assert callable(jax.device_put_replicated)
