"""Simulated environments of the controlled Kangaroo (MJX, batched).

- ``walking_sim``: ``WalkingSim``, the walking controller coupled to MJX physics at 1 kHz, with
  pushes, fall and self-collision detection (``SimConfig``, ``SimState``, ``TickLog``);
- ``pushes``: push schedules on the torso;
- ``contacts``: contact flags (soles on the floor, other floor contacts, leg against leg);
- ``runners``: long runs in compiled chunks with progress lines, and the same controller driven
  by plain MuJoCo.

The reinforcement-learning environment builds on ``WalkingSim``.
"""
