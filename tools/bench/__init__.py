"""Benchmarks of speed: the planner, the live loop, the simulator, the estimators."""
