"""SAPIEN rendering of one instance through Vulkan (Mesa's software lavapipe on a CPU machine): a render-only
scene holding the coloured meshes (object parts, arm links), posed each frame from the backend's reads.

The physics scene stays render-free (it needs no Vulkan device, and SAPIEN drops visuals without one), so the
picture comes from a second scene with a `RenderSystem` and no physics, built only when a picture is asked for;
a robot's links go into it as triangle meshes like the object's (flexbench.render.robot_model), never through
SAPIEN's URDF loader.
"""

from __future__ import annotations

import numpy as np

from flexbench.backends import Backend
from flexbench.render import (AMBIENT, BACKGROUND_RGB, CAMERA_FAR, CAMERA_NEAR, INSTALL_HINT, LIGHT_DIRECTION,
                              Camera, Renderer, RenderError, VisualMesh, to_uint8)
from flexbench_sapien.scene import sapien


def _pose(T: np.ndarray) -> sapien.Pose:
    return sapien.Pose(np.ascontiguousarray(T, dtype=np.float32))


class SapienRenderer(Renderer):
    """One instance drawn by SAPIEN's Vulkan renderer from the shared camera."""

    def __init__(self, backend: Backend, instance: int = 0, width: int = 320, height: int = 240,
                 robot: bool = True) -> None:
        super().__init__(backend, instance, width, height, robot)
        try:
            system = sapien.render.RenderSystem()
        except RuntimeError as exc:
            raise RenderError(f"SAPIEN cannot render ({' '.join(str(exc).split())}); {INSTALL_HINT['sapien']}") from exc
        self.scene = sapien.Scene([system])
        self.scene.set_ambient_light([AMBIENT] * 3)
        self.scene.add_directional_light(list(LIGHT_DIRECTION), [0.7] * 3)
        self._entities = [self._add_part(mesh) for mesh in self.parts]
        fovy = np.deg2rad(self.camera.fovy_deg)
        self._camera = self.scene.add_camera("view", width, height, fovy, CAMERA_NEAR, CAMERA_FAR)

    def _add_part(self, mesh: VisualMesh) -> sapien.Entity:
        """An entity showing `mesh` (an empty entity when the part has no triangles)."""
        entity = sapien.Entity()
        if len(mesh.faces):
            linear = [c ** 2.2 for c in mesh.rgba[:3]] + [mesh.rgba[3]]  # SAPIEN's colours are linear, ours sRGB
            material = sapien.render.RenderMaterial(base_color=linear, roughness=0.8, metallic=0.0)
            shape = sapien.render.RenderShapeTriangleMesh(
                np.ascontiguousarray(mesh.vertices, dtype=np.float32),
                np.ascontiguousarray(mesh.faces, dtype=np.uint32),
                np.ascontiguousarray(mesh.normals(), dtype=np.float32), np.zeros((0, 2), dtype=np.float32), material,
            )
            body = sapien.render.RenderBodyComponent()
            body.attach(shape)
            entity.add_component(body)
        self.scene.add_entity(entity)
        return entity

    def _draw(self, poses: list[np.ndarray], camera: Camera) -> np.ndarray:
        for entity, T in zip(self._entities, poses):
            entity.set_pose(_pose(T))
        # SAPIEN cameras look along +x with y to the left and z up: columns -z, -x, +y of the OpenGL frame.
        gl = camera.pose()
        T = np.eye(4)
        T[:3, :3] = np.stack([-gl[:3, 2], -gl[:3, 0], gl[:3, 1]], axis=1)
        T[:3, 3] = gl[:3, 3]
        self._camera.entity.set_pose(_pose(T))
        self.scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")  # alpha 0 where nothing was drawn: the shared background shows
        return to_uint8(rgba[:, :, :3] * rgba[:, :, 3:] + np.asarray(BACKGROUND_RGB) * (1.0 - rgba[:, :, 3:]))
