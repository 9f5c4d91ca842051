"""Test twins and fixtures shared by the tests and the benchmarks: independent
implementations to cross-check the planner against, and seeded problem generators."""
