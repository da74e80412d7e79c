"""Figures and videos of simulated runs: ``walk_figure`` (footsteps, DCM, T_rem) and ``video``
(MuJoCo's offscreen renderer). Imports matplotlib and the renderer only when called."""
