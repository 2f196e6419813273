"""The gymnasium ids flexbench registers when it is imported (gymnasium 1.x has no plugin entry points), so
`gymnasium.make("flexbench:flexbench/ForceSpace-v0", backend="sapien")` works with no other import:
ForceSpace-v0 (flexbench.envs.gym, with a vector entry point) and RobotExecution-v0 (flexbench.envs.robot)."""

from __future__ import annotations

import gymnasium

FORCE_SPACE_ID = "flexbench/ForceSpace-v0"
ROBOT_EXECUTION_ID = "flexbench/RobotExecution-v0"


def register_envs() -> None:
    """Register flexbench's ids (once; the factories are imported only when an env is made)."""
    if FORCE_SPACE_ID not in gymnasium.registry:
        gymnasium.register(
            id=FORCE_SPACE_ID,
            entry_point="flexbench.envs.gym:make_env",
            vector_entry_point="flexbench.envs.gym:make_vector_env",
            disable_env_checker=False,
        )
    if ROBOT_EXECUTION_ID not in gymnasium.registry:
        gymnasium.register(id=ROBOT_EXECUTION_ID, entry_point="flexbench.envs.robot:make_robot_env",
                           disable_env_checker=False)
