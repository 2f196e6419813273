"""flexbench's MuJoCo 3.9 backend: N articulated-object instances in one MjModel built through MjSpec."""

import logging

import mujoco

from flexbench_mujoco.backend import MujocoBackend

__all__ = ["MujocoBackend"]


def _log_mujoco_warning(message: str) -> None:
    """MuJoCo's warnings (e.g. an unstable simulation) go to the `flexbench.mujoco` logger; without a handler
    MuJoCo prints them and appends them to MUJOCO_LOG.TXT in whatever directory the user runs from. The backend
    reports instability itself (the robot view's velocity bound, non-finite state)."""
    logging.getLogger("flexbench.mujoco").warning("MuJoCo: %s", message.strip())


if mujoco.get_mju_user_warning() is None:  # leave a handler the user installed alone
    mujoco.set_mju_user_warning(_log_mujoco_warning)
