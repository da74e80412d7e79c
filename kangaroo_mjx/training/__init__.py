"""Training the step-timing and region policy with Brax PPO: ``jax_compat`` (the
``jax.device_put_replicated`` that Brax 0.14 calls and jax >= 0.10 no longer has)."""
