"""flexbench mujoco backend (work in progress)."""
