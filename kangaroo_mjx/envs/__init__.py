"""Simulated environments of the controlled Kangaroo (MJX, batched).

- ``walking_sim``: ``WalkingSim``, the walking controller coupled to MJX physics at 1 kHz, with
  pushes, fall and self-collision detection (``SimConfig``, ``SimState``, ``TickLog``);
- ``pushes``: push schedules on the torso;
- ``contacts``: contact flags (soles on the floor, other floor contacts, leg against leg);
- ``runners``: long runs in compiled chunks with progress lines, and the same controller driven
  by plain MuJoCo;
- ``state_bank``: walking states recorded once from the baseline controller, to start episodes
  from;
- ``push_recovery``: the paper's RL environment (a Brax ``Env``) on ``WalkingSim``.
"""
