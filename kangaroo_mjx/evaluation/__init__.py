"""Evaluation of simulated runs: ``metrics`` (figures of merit of one robot's log: fall,
speed, deviation, push recovery, phase quarters)."""
