"""flexbench's MuJoCo 3.9 backend: N articulated-object instances in one MjModel built through MjSpec."""

from flexbench_mujoco.backend import MujocoBackend
from flexbench_mujoco.bare import bare_step_rate

__all__ = ["MujocoBackend", "bare_step_rate"]
