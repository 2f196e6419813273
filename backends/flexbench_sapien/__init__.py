"""flexbench's SAPIEN 3 backend: CPU PhysX, no render device needed."""

from flexbench_sapien.backend import SapienBackend
from flexbench_sapien.rate import bare_step_rate

__all__ = ["SapienBackend", "bare_step_rate"]
