"""The bare MuJoCo loop that flexbench's step path is benchmarked against: same MjModel, no flexbench code."""

from __future__ import annotations

import time
from typing import Sequence

import mujoco
import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.objects.model import ArticulatedObject
from flexbench_mujoco.scene import build_model


def bare_step_rate(
    objects: Sequence[ArticulatedObject], poses: np.ndarray, n_steps: int, force: float, config: SimConfig | None = None
) -> float:
    """Control steps per second of the leanest loop: write a constant generalized force into qfrc_applied,
    mj_step `substeps` times, read qpos. The force is `force` N along each instance's opening direction at its
    first handle point (tau = force for prismatic joints, force * lever arm for revolute ones)."""
    config = config or SimConfig()
    model, index = build_model(list(objects), np.asarray(poses, dtype=np.float64), config)
    data = mujoco.MjData(model)
    data.qpos[index.qpos_adr] = [sm.lower for sm in index.sim_models]
    tau = np.empty(len(objects))
    for i, (obj, sm) in enumerate(zip(objects, index.sim_models)):
        h = obj.handle_points[0]
        lever = np.linalg.norm(h - (h @ sm.axis) * sm.axis)
        tau[i] = force if sm.joint_type == "prismatic" else force * lever
    q = np.empty(len(objects))
    for step in range(n_steps + 10):  # the first 10 steps are a warm-up
        if step == 10:
            start = time.perf_counter()
        data.qfrc_applied[index.dof_adr] = tau
        mujoco.mj_step(model, data, nstep=config.substeps)
        np.take(data.qpos, index.qpos_adr, out=q)
    return n_steps / (time.perf_counter() - start)
