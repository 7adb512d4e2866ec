"""Simulation: delta-robot kinematics and dynamics, servo plant, identification, the paper's
experiments, the closed-loop backends and the command line."""
