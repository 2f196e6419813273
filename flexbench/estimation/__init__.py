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

__all__ = [
    "CircleFit",
    "EstimationError",
    "FitConfig",
    "JointEstimate",
    "LineFit",
    "check_trajectory",
    "estimate_joint",
    "fit_circle",
    "fit_line",
]
