"""Scripts that regenerate each result, run from the repository root as
``python -m experiments.NAME``."""
