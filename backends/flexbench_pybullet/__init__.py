"""flexbench pybullet backend (work in progress)."""
