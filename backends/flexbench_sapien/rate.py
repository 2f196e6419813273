"""The bare SAPIEN loop that benchmarks/step_rate.py compares every backend against."""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from flexbench.backends.base import SimConfig
from flexbench.geometry import transform_points
from flexbench.objects.model import ArticulatedObject

from flexbench_sapien.backend import SapienBackend


def bare_step_rate(
    objects: Sequence[ArticulatedObject],
    poses: np.ndarray,
    n_steps: int,
    force: np.ndarray,
    config: SimConfig | None = None,
) -> float:
    """Control steps/s of the plain loop on the backend's own scene: each substep re-add the world `force`
    ((3,) or (N, 3), N) at each instance's first handle point with `add_force_at_point` and step; after
    each control step read every joint position and velocity and the moving link's pose (what the flexbench step
    path returns). No flexbench code runs inside the timed loop."""
    backend = SapienBackend(config)
    backend.build(objects, poses)
    try:
        n = backend.num_instances
        handles = np.array([obj.handle_points[0] if len(obj.handle_points) else np.zeros(3) for obj in objects])
        points = transform_points(backend.link_poses(), handles).astype(np.float32)
        forces = np.ascontiguousarray(np.broadcast_to(np.asarray(force, dtype=np.float32), (n, 3)))
        pushes = [(inst.link, forces[i], points[i]) for i, inst in enumerate(backend.instances)]
        articulations = [inst.articulation for inst in backend.instances]
        scene, substeps = backend.scene, backend.config.substeps
        start = time.perf_counter()
        for _ in range(n_steps):
            for _ in range(substeps):
                for link, f, p in pushes:
                    link.add_force_at_point(f, p)
                scene.step()
            for art, (link, _, _) in zip(articulations, pushes):
                art.get_qpos(), art.get_qvel(), link.entity_pose
        return n_steps / (time.perf_counter() - start)
    finally:
        backend.close()
