"""Test-wide precision policy: float64 for cross-checks (float32 tests pass float32 arrays)."""

import jax

jax.config.update("jax_enable_x64", True)
