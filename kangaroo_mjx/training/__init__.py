"""Training the step-timing and region policy with Brax PPO.

- ``ppo``: the PPO loop from Brax's public pieces (``PPOConfig``, ``TrainState``,
  ``PPOTrainer``), with everything a resume needs in the state;
- ``checkpoint``: atomic checkpoints of a ``TrainState`` with a configuration fingerprint;
- ``train``: the command line of ``make train`` (presets, progress, resume);
- ``jax_compat``: the ``jax.device_put_replicated`` that Brax 0.14 calls and jax >= 0.10 no
  longer has.
"""
