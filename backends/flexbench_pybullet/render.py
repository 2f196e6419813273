"""PyBullet rendering of one instance with its CPU TinyRenderer (no display, no GPU): the coloured meshes (object parts, arm links) as
visual-only bodies in a DIRECT client of their own, posed each frame from the backend's reads. The physics client
is left untouched (its bodies carry collision shapes only)."""

from __future__ import annotations

import weakref

import numpy as np
from scipy.spatial.transform import Rotation

from flexbench.backends import Backend
from flexbench.render import (AMBIENT, CAMERA_FAR, CAMERA_NEAR, LIGHT_DIRECTION, Camera, Renderer, RenderError,
                              VisualMesh)
from flexbench_pybullet.quiet import pybullet, quiet_c_output


class PybulletRenderer(Renderer):
    """One instance drawn by PyBullet's TinyRenderer from the shared camera."""

    def __init__(self, backend: Backend, instance: int = 0, width: int = 320, height: int = 240,
                 robot: bool = True) -> None:
        super().__init__(backend, instance, width, height, robot)
        with quiet_c_output():
            self._client = pybullet.connect(pybullet.DIRECT)
        if self._client < 0:
            raise RenderError("PyBullet could not start a DIRECT-mode client for rendering")
        self._disconnect = weakref.finalize(self, pybullet.disconnect, physicsClientId=self._client)
        with quiet_c_output():
            self._bodies = [self._add_part(mesh) for mesh in self.parts]
        aspect = width / height
        self._projection = pybullet.computeProjectionMatrixFOV(self.camera.fovy_deg, aspect, CAMERA_NEAR, CAMERA_FAR,
                                                               physicsClientId=self._client)

    def _add_part(self, mesh: VisualMesh) -> int:
        """A massless, collision-free body showing `mesh`; -1 when the part has no triangles."""
        if len(mesh.faces) == 0:
            return -1
        shape = pybullet.createVisualShape(
            pybullet.GEOM_MESH, vertices=mesh.vertices.tolist(), indices=mesh.faces.ravel().tolist(),
            normals=mesh.normals().tolist(), rgbaColor=list(mesh.rgba), physicsClientId=self._client,
        )
        if shape < 0:
            raise RenderError(f"PyBullet could not create a visual shape of {len(mesh.faces)} triangles")
        return pybullet.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape, physicsClientId=self._client)

    def _draw(self, poses: list[np.ndarray], camera: Camera) -> np.ndarray:
        for body, T in zip(self._bodies, poses):
            if body >= 0:
                quat = Rotation.from_matrix(T[:3, :3]).as_quat().tolist()  # x, y, z, w
                pybullet.resetBasePositionAndOrientation(body, T[:3, 3].tolist(), quat, physicsClientId=self._client)
        view = np.linalg.inv(camera.pose())  # world -> camera, OpenGL axes; PyBullet reads it column-major
        _, _, rgba, _, _ = pybullet.getCameraImage(
            camera.width, camera.height, viewMatrix=view.T.ravel().tolist(), projectionMatrix=self._projection,
            renderer=pybullet.ER_TINY_RENDERER, lightDirection=(-np.asarray(LIGHT_DIRECTION)).tolist(),
            lightAmbientCoeff=AMBIENT, lightDiffuseCoeff=0.7, lightSpecularCoeff=0.1, shadow=0,
            physicsClientId=self._client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3].copy()

    def close(self) -> None:
        self._disconnect()
