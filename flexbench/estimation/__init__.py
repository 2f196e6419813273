"""Joint type and parameters by maximum likelihood from a trajectory of a grasped point, and the probing routine."""

from flexbench.estimation.fit import (
    CircleFit,
    EstimationError,
    FitConfig,
    JointEstimate,
    LineFit,
    check_trajectory,
    estimate_joint,
    fit_circle,
    fit_line,
)
from flexbench.estimation.probe import ProbeConfig, probe, set_open_fraction, world_directions

__all__ = [
    "CircleFit",
    "EstimationError",
    "FitConfig",
    "JointEstimate",
    "LineFit",
    "ProbeConfig",
    "check_trajectory",
    "estimate_joint",
    "fit_circle",
    "fit_line",
    "probe",
    "set_open_fraction",
    "world_directions",
]
