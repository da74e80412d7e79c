"""Diagnostics and run scripts that are not part of the ``kangaroo_mjx`` package.

- ``tf32_emulation``: XLA:GPU's TF32 matrix products emulated on the CPU (patches a private JAX
  function; for tests and diagnostics only);
- ``wbc_status``: the WBC QP's status, iterations and residuals per Newton solve and matmul
  precision on walking states, on the device JAX runs on (``python -m tools.wbc_status``) or
  under emulated TF32 on the CPU (``--emulate-tf32``);
- ``gpu_campaign.sh``: the GPU measurements of docs/benchmarks.md as one script with parts.

Run them from the repository root (``python -m tools.NAME``).
"""
