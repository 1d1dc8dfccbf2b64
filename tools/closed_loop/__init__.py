"""The in-process closed loop: the simulator's world and the planner in one process."""
