"""flexbench's PyBullet 3 backend (entry point `pybullet`)."""

from flexbench_pybullet.backend import PybulletBackend, bare_step_rate

__all__ = ["PybulletBackend", "bare_step_rate"]
