"""MuJoCo offscreen rendering of one instance: a small MjModel of the coloured meshes (object parts, arm links) on
mocap bodies, posed each frame from the backend's reads, drawn through EGL (or OSMesa with MUJOCO_GL=osmesa)
without a display.

The GL context is made here (not through `mujoco.Renderer`, whose choice is fixed by MUJOCO_GL when mujoco is
first imported) and freed explicitly, in `close` or at exit while the modules and the EGL display still stand (a
weakref finalizer, also registered with atexit): an EGL context left to the interpreter's teardown prints
AttributeErrors.
"""

from __future__ import annotations

import atexit
import os
import weakref

import mujoco
import numpy as np

from flexbench.backends import Backend
from flexbench.render import (AMBIENT, BACKGROUND_RGB, INSTALL_HINT, LIGHT_DIRECTION, Camera, Renderer, RenderError,
                              VisualMesh)


def _gl_context(width: int, height: int):
    """An offscreen OpenGL context: OSMesa when MUJOCO_GL says so, EGL otherwise; RenderError if neither loads."""
    try:
        if os.environ.get("MUJOCO_GL", "").lower() == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.egl import GLContext
        return GLContext(width, height)
    except Exception as exc:  # a missing libEGL/libOSMesa surfaces as ImportError, OSError or a GL error
        reason = f"{type(exc).__name__}: {exc}"
        raise RenderError(f"MuJoCo cannot render offscreen ({reason}); {INSTALL_HINT['mujoco']}") from exc


def _free(mjr: mujoco.MjrContext, context) -> None:
    mjr.free()
    context.free()


def _add_part(spec: mujoco.MjSpec, name: str, mesh: VisualMesh) -> None:
    """A mocap body carrying `mesh` as one visual-only geom (no collisions, no mass)."""
    body = spec.worldbody.add_body(name=name, mocap=True)
    if len(mesh.faces) == 0:
        return
    spec.add_mesh(name=name, uservert=mesh.vertices.ravel().tolist(), userface=mesh.faces.ravel().tolist(),
                  inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, rgba=list(mesh.rgba), contype=0, conaffinity=0,
                  mass=0.0)


class MujocoRenderer(Renderer):
    """One instance drawn by MuJoCo's OpenGL renderer from the shared camera."""

    def __init__(self, backend: Backend, instance: int = 0, width: int = 320, height: int = 240,
                 robot: bool = True) -> None:
        super().__init__(backend, instance, width, height, robot)
        spec = mujoco.MjSpec()
        spec.visual.global_.offwidth, spec.visual.global_.offheight = width, height
        spec.visual.headlight.ambient = [AMBIENT] * 3
        spec.visual.headlight.diffuse = [0.3] * 3
        spec.add_texture(name="background", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, rgb1=list(BACKGROUND_RGB),
                         rgb2=list(BACKGROUND_RGB), width=8, height=8)
        spec.worldbody.add_light(type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, dir=list(LIGHT_DIRECTION),
                                 diffuse=[0.7] * 3, castshadow=False)
        for k, mesh in enumerate(self.parts):
            _add_part(spec, f"part{k}", mesh)
        spec.worldbody.add_camera(name="view", fovy=self.camera.fovy_deg)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._context = _gl_context(width, height)
        self._context.make_current()
        self._scene = mujoco.MjvScene(self.model, maxgeom=len(self.parts) + 8)
        self._mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._release = weakref.finalize(self, _free, self._mjr, self._context)
        # at exit, before the EGL display is terminated: atexit runs last-registered first, and the display's
        # eglTerminate was registered with the first context, after weakref's own exit hook when some library
        # (robosuite, in robot scenes) made a finalizer first
        atexit.register(self._release)
        self._view = mujoco.MjvCamera()
        self._view.type, self._view.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, 0
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.zeros((height, width, 3), dtype=np.uint8)

    def _draw(self, poses: list[np.ndarray], camera: Camera) -> np.ndarray:
        for k, T in enumerate(poses):
            self.data.mocap_pos[k] = T[:3, 3]
            mujoco.mju_mat2Quat(self.data.mocap_quat[k], np.ascontiguousarray(T[:3, :3]).ravel())
        self.model.cam_pos[0] = camera.eye
        mujoco.mju_mat2Quat(self.model.cam_quat[0], np.ascontiguousarray(camera.rotation()).ravel())
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        self._context.make_current()
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._view, mujoco.mjtCatBit.mjCAT_ALL,
                               self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr)
        return np.flipud(self._rgb).copy()  # OpenGL rows run bottom-up

    def close(self) -> None:
        self._release()
        atexit.unregister(self._release)
