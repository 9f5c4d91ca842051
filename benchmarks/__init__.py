"""Benchmarks of planner against Crocoddyl FDDP, CasADi + IPOPT and the paper's method."""
