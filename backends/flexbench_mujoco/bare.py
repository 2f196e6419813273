"""The bare MuJoCo loop that flexbench's step path is benchmarked against: same MjModel, no flexbench code."""

from __future__ import annotations

import time
from typing import Sequence

import mujoco
import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.geometry import transform_points
from flexbench.objects.model import ArticulatedObject
from flexbench_mujoco.scene import build_model


def bare_step_rate(
    objects: Sequence[ArticulatedObject],
    poses: np.ndarray,
    n_steps: int,
    force: np.ndarray,
    config: SimConfig | None = None,
) -> float:
    """Control steps/s of the leanest loop on the same MjModel: copy a generalized force into qfrc_applied,
    mj_step `substeps` times, read every joint position and velocity and the moving bodies' poses (after
    mj_kinematics: they are stale after mj_step), what the flexbench step path returns. The generalized force is the world `force` ((3,) or
    (N, 3), N) held at each instance's first handle point, converted once by mj_applyFT before the timed loop."""
    config = config or SimConfig()
    model, index = build_model(list(objects), np.asarray(poses, dtype=np.float64), config)
    data = mujoco.MjData(model)
    data.qpos[index.qpos_adr] = [sm.lower for sm in index.sim_models]
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)  # mj_applyFT's Jacobian needs subtree COMs
    link_poses = np.concatenate([data.xpos[index.moving_body], data.xquat[index.moving_body]], axis=1)
    points = transform_points(link_poses, np.array([obj.handle_points[0] for obj in objects]))
    forces = np.broadcast_to(np.asarray(force, dtype=np.float64), (len(objects), 3))
    qfrc = np.zeros(model.nv)
    for body, f, p in zip(index.moving_body, forces, points):
        mujoco.mj_applyFT(model, data, f, np.zeros(3), p, int(body), qfrc)
    q, qd = np.empty(len(objects)), np.empty(len(objects))
    xpos, xquat = np.empty((len(objects), 3)), np.empty((len(objects), 4))
    start = time.perf_counter()
    for _ in range(n_steps):
        data.qfrc_applied[:] = qfrc
        mujoco.mj_step(model, data, nstep=config.substeps)
        mujoco.mj_kinematics(model, data)
        np.take(data.qpos, index.qpos_adr, out=q)
        np.take(data.qvel, index.dof_adr, out=qd)
        np.take(data.xpos, index.moving_body, axis=0, out=xpos)
        np.take(data.xquat, index.moving_body, axis=0, out=xquat)
    return n_steps / (time.perf_counter() - start)
