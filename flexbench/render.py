"""Pictures of a backend's scene, the same on every simulator: one camera convention, one set of meshes, one palette.

Each backend's renderer (named by its `Backend.renderer` class attribute, e.g. `flexbench_mujoco.render:...`)
draws one instance with its own simulator's renderer: MuJoCo offscreen through EGL (or OSMesa), PyBullet's
TinyRenderer, SAPIEN through Vulkan (Mesa's lavapipe on a CPU machine). What it draws comes from here:

- Meshes: the object's visual meshes (collision meshes where a link has none), merged into one triangle mesh for
  the static part (in the base frame) and one for the moving part (in the target link frame): the two rigid
  bodies every backend simulates, posed each frame from the backend's reads (`instance_poses`).
- Robots: in a robot scene the instance's arm is drawn too, one rigid mesh per URDF link (the exporter's URDF and
  meshes, `robot_model`), posed by forward kinematics of the backend's joint reads from the arm's base pose, so
  every simulator draws the same arm from the same numbers.
- Colours: static parts grey, moving parts orange, arm links blue, gripper links green, whatever the simulator.
- Camera: a pinhole camera (vertical field of view, width, height; square pixels, principal point at the image
  centre) with OpenGL axes (x right, y up, looking along -z). `Camera.framing` places it in the instance's base
  frame, in front of the object (the side its handle faces), 30 degrees to the left and 25 degrees up, far
  enough that the object's bounding sphere fills 60 % of the vertical field of view: every backend, every yaw,
  the same view. A robot scene's camera (`Camera.scene_framing`) sits in the arm's base frame instead (the arm
  faces +x, the object in front of it), 110 degrees round from the arm's facing and 25 degrees up, its bounding
  sphere (the arm and the object when the renderer is made) 140 % of the vertical field of view (the sphere
  is loose round the scene's box).
"""

from __future__ import annotations

import importlib
import math
import os
import struct
import tempfile
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from flexbench.geometry import quat_to_matrix, yaw_matrix
from flexbench.objects.model import ArticulatedObject
from flexbench.objects.urdf import UrdfObject

if TYPE_CHECKING:
    from flexbench.backends import Backend
    from flexbench.envs.force_space import ForceSpaceEnv

STATIC_RGBA = (0.62, 0.64, 0.68, 1.0)
MOVING_RGBA = (0.92, 0.46, 0.14, 1.0)
ARM_RGBA = (0.20, 0.38, 0.80, 1.0)
GRIPPER_RGBA = (0.18, 0.68, 0.30, 1.0)
BACKGROUND_RGB = (1.0, 1.0, 1.0)  # where a renderer lets the background be set
LIGHT_DIRECTION = (-0.3, 0.4, -1.0)  # one directional light, world frame (pointing from the light)
AMBIENT = 0.35  # ambient light intensity where a renderer has one
CAMERA_NEAR, CAMERA_FAR = 0.02, 50.0  # m
INSTALL_HINT = {
    "mujoco": "MuJoCo needs EGL or OSMesa: apt-get install libegl1 libegl-mesa0 libosmesa6 (or run `make setup`)",
    "sapien": "SAPIEN needs a Vulkan device; on a CPU machine Mesa >= 25's lavapipe: "
    "apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1 (or run `make setup`)",
}


class RenderError(RuntimeError):
    """A picture cannot be made (no renderer, no graphics library): one line saying what to install."""


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: world pose of its OpenGL frame (x right, y up, looking along -z) and its intrinsics."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    width: int = 320
    height: int = 240
    fovy_deg: float = 45.0

    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation (3, 3): columns are the camera's x (right), y (up) and z (backwards)."""
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (self.eye, self.target, self.up))
        back = eye - target
        back /= np.linalg.norm(back)
        right = np.cross(up, back)
        right /= np.linalg.norm(right)
        return np.stack([right, np.cross(back, right), back], axis=1)

    def pose(self) -> np.ndarray:
        """Camera-to-world transform (4, 4) of the OpenGL camera frame."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation(), self.eye
        return T

    def intrinsics(self) -> np.ndarray:
        """Pixel intrinsics K (3, 3): f = (height / 2) / tan(fovy / 2) on both axes, principal point at the centre."""
        f = 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2.0)
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0], [0.0, 0.0, 1.0]])

    def transformed(self, T: np.ndarray) -> Camera:
        """The same camera with its eye, target and up moved by the rigid transform T (4, 4)."""
        eye, target = (T[:3, :3] @ np.asarray(p) + T[:3, 3] for p in (self.eye, self.target))
        return Camera(_triple(eye), _triple(target), _triple(T[:3, :3] @ np.asarray(self.up)), self.width,
                      self.height, self.fovy_deg)

    @staticmethod
    def framing(obj: ArticulatedObject, width: int = 320, height: int = 240, fovy_deg: float = 45.0) -> Camera:
        """The convention's view of `obj`, in its base frame (see the module docstring)."""
        front = obj.link_transform(obj.target_link)[:3, :3] @ obj.handle_normal
        yaw = math.atan2(front[1], front[0]) if np.hypot(front[0], front[1]) > 1e-6 else 0.0
        return Camera.orbit(np.stack([obj.bbox_min, obj.bbox_max]), yaw + math.radians(30.0), 0.6, width, height,
                            fovy_deg)

    @staticmethod
    def scene_framing(points: np.ndarray, width: int = 320, height: int = 240, fovy_deg: float = 45.0) -> Camera:
        """The convention's view of a robot scene whose `points` (k, 3) are in the arm's base frame."""
        return Camera.orbit(points, math.radians(-110.0), 1.4, width, height, fovy_deg)

    @staticmethod
    def orbit(points: np.ndarray, yaw: float, fill: float, width: int, height: int, fovy_deg: float) -> Camera:
        """Looking at the centre of the points' bounding box from azimuth `yaw`, 25 degrees up, far enough that
        the box's bounding sphere fills `fill` of the vertical field of view."""
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre, radius = (lo + hi) / 2.0, float(np.linalg.norm(hi - lo)) / 2.0
        pitch = math.radians(25.0)
        distance = radius / math.sin(fill * math.radians(fovy_deg) / 2.0)
        direction = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
        return Camera(_triple(centre + distance * direction), _triple(centre), (0.0, 0.0, 1.0), width, height,
                      fovy_deg)


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


@dataclass(frozen=True)
class VisualMesh:
    """One triangle mesh of a rigid part: vertices (k, 3) in the part's frame, faces (m, 3), its RGBA colour."""

    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]

    def normals(self) -> np.ndarray:
        """Per-vertex normals (k, 3): the area-weighted mean of the adjacent faces' normals."""
        v, f = self.vertices, self.faces
        face_normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n = np.zeros_like(v)
        for k in range(3):
            np.add.at(n, f[:, k], face_normals)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def object_meshes(obj: ArticulatedObject) -> tuple[VisualMesh, VisualMesh]:
    """The static part (base frame) and the moving part (target link frame) of `obj` as two coloured meshes,
    with every non-target joint at its lower limit, as the backends hold them."""
    moving = set(obj.moving_links())
    transforms = obj.link_transforms()  # one walk of the tree, not one per link
    T_link_inv = np.linalg.inv(transforms[obj.target_link])
    parts: dict[bool, tuple[list[np.ndarray], list[np.ndarray]]] = {False: ([], []), True: ([], [])}
    for name, link in obj.links.items():
        T = transforms[name]
        if name in moving:
            T = T_link_inv @ T
        vertices, faces = parts[name in moving]
        for part in link.visuals or link.collisions:
            faces.append(np.asarray(part.faces, dtype=np.int64) + sum(len(v) for v in vertices))
            vertices.append(part.vertices @ T[:3, :3].T + T[:3, 3])

    def merged(is_moving: bool, rgba: tuple[float, float, float, float]) -> VisualMesh:
        vertices, faces = parts[is_moving]
        if not vertices:
            return VisualMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), rgba)
        return VisualMesh(np.concatenate(vertices), np.concatenate(faces), rgba)

    return merged(False, STATIC_RGBA), merged(True, MOVING_RGBA)


@dataclass(frozen=True)
class RobotModel:
    """A robot as the renderers draw it: its URDF tree (the exporter's), one coloured mesh per link that has
    geometry (in the link frame: arm links ARM_RGBA, gripper links GRIPPER_RGBA), and the joint names of a
    RobotView's reads (arm joints, then gripper joints)."""

    urdf: UrdfObject
    meshes: dict[str, VisualMesh]
    joint_names: tuple[str, ...]

    def link_frames(self, arm_q: np.ndarray, gripper_q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link's 4x4 frame in the arm's base frame at the given arm and gripper joint positions."""
        from flexbench.robots.maniskill import link_frames

        return link_frames(self.urdf, dict(zip(self.joint_names, np.concatenate([arm_q, gripper_q]).tolist())))


@cache
def robot_model(name: str) -> RobotModel:
    """The robot `name` from the exporter's URDF in the user cache (exported first if missing): its joint tree and
    the collision meshes and boxes of each link (the exporter writes no visual-only geometry), merged per link."""
    from flexbench.backends.conformance import box_part
    from flexbench.execution.recording import read_robot_urdf
    from flexbench.objects.mesh import read_mesh
    from flexbench.robots import robot

    desc = robot(name)
    path, _, urdf = read_robot_urdf(name)
    gripper = set(desc.gripper.links)
    meshes = {}
    for link_name, link in urdf.links.items():
        parts = []
        for ref in link.collisions:
            raw = read_mesh(path.parent / ref.filename, Path(ref.filename), path.parent)
            parts.append(((raw.vertices * ref.mesh_scale) @ ref.origin[:3, :3].T + ref.origin[:3, 3], raw.faces))
        for box in link.collision_boxes:  # the finger pads
            part = box_part(-box.size / 2.0, box.size / 2.0)
            parts.append((part.vertices @ box.origin[:3, :3].T + box.origin[:3, 3], part.faces))
        if parts:
            offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
            meshes[link_name] = VisualMesh(np.concatenate([v for v, _ in parts]),
                                           np.concatenate([np.asarray(f, dtype=np.int64) + o
                                                           for (_, f), o in zip(parts, offsets)]),
                                           GRIPPER_RGBA if link_name in gripper else ARM_RGBA)
    return RobotModel(urdf, meshes, (*desc.arm_joint_names, *desc.gripper.joint_names))


@dataclass(frozen=True)
class ArmOfInstance:
    """The arm a robot scene's instance carries: its model, its row in `backend.robots`, its base's world pose."""

    model: RobotModel
    row: int
    base: np.ndarray  # (4, 4)

    @staticmethod
    def find(backend: Backend, instance: int) -> ArmOfInstance | None:
        """The instance's arm, or None when the scene has no robot there."""
        view, placements = backend.robots, (backend.spec.robots if backend.spec is not None else ())
        if view is None or instance >= len(placements) or placements[instance] is None:
            return None
        x, y, z, yaw = placements[instance].pose
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = yaw_matrix(yaw), (x, y, z)
        row = int(np.flatnonzero(view.instances == instance)[0])
        return ArmOfInstance(robot_model(view.description.name), row, base)

    def link_poses(self, backend: Backend) -> list[np.ndarray]:
        """World 4x4 poses of the model's meshes (in `model.meshes` order) at the backend's joint reads."""
        view = backend.robots
        frames = self.model.link_frames(view.arm_positions()[self.row], view.gripper_positions()[self.row])
        return [self.base @ frames[name] for name in self.model.meshes]


def pose_matrix(pose: np.ndarray) -> np.ndarray:
    """4x4 transform of a pose (x, y, z, qw, qx, qy, qz)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(pose[3:7]), pose[:3]
    return T


def instance_poses(backend: Backend, instance: int) -> tuple[np.ndarray, np.ndarray]:
    """World transforms (4, 4) of an instance's base and target link, from the backend's reads only (the base
    is the link pose composed with the inverse of the link's pose in the base frame at the read joint value)."""
    obj = backend.objects[instance]
    link = pose_matrix(backend.link_poses()[instance])
    q = float(backend.joint_positions()[instance])
    return link @ np.linalg.inv(obj.link_transform(obj.target_link, q)), link


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """An (H, W, 3) uint8 image from float colours in [0, 1]."""
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


class Renderer(ABC):
    """Draws one instance of a backend's scene from the convention's camera; `render()` gives (H, W, 3) uint8.
    `parts` are the meshes drawn: the object's static and moving parts, then, in a robot scene, the arm's links
    (unless `robot` is False: the same view without the arm)."""

    def __init__(self, backend: Backend, instance: int = 0, width: int = 320, height: int = 240,
                 robot: bool = True) -> None:
        if not 0 <= instance < backend.num_instances:
            raise RenderError(f"instance {instance} out of range for {backend.num_instances} instances")
        self.backend = backend
        self.instance = instance
        self.object = backend.objects[instance]
        self.arm = ArmOfInstance.find(backend, instance)
        self.draw_arm = robot and self.arm is not None
        self.parts: list[VisualMesh] = list(object_meshes(self.object))
        if self.arm is None:
            self.camera = Camera.framing(self.object, width, height)  # in the object's base frame
            return
        to_arm = np.linalg.inv(self.arm.base)  # the camera's bounds: the object and the arm as they are now
        meshes = self.parts + list(self.arm.model.meshes.values())
        frames = [to_arm @ T for T in [*instance_poses(backend, instance), *self.arm.link_poses(backend)]]
        points = np.concatenate([m.vertices @ T[:3, :3].T + T[:3, 3] for m, T in zip(meshes, frames)])
        self.camera = Camera.scene_framing(points, width, height)  # in the arm's base frame
        if self.draw_arm:
            self.parts = meshes

    def part_poses(self) -> list[np.ndarray]:
        """World 4x4 poses of `parts` now, from the backend's reads."""
        arm = self.arm.link_poses(self.backend) if self.draw_arm else []
        return [*instance_poses(self.backend, self.instance), *arm]

    def render(self) -> np.ndarray:
        """The instance now, as the backend's reads place it."""
        poses = self.part_poses()
        anchor = poses[0] if self.arm is None else self.arm.base
        return self._draw(poses, self.camera.transformed(anchor))

    @abstractmethod
    def _draw(self, poses: list[np.ndarray], camera: Camera) -> np.ndarray:
        """Draw `parts[k]` at `poses[k]` (world, 4x4) seen by the world `camera`."""

    def close(self) -> None:
        """Free the renderer's graphics resources."""

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_renderer(backend: Backend, instance: int = 0, width: int = 320, height: int = 240,
                  robot: bool = True) -> Renderer:
    """The renderer its class attribute `renderer` ("module:Class") names for `backend` (drawing the instance's
    arm too in a robot scene, unless `robot` is False); RenderError if none or if the graphics library it needs is
    missing (the message says what to install)."""
    path = getattr(type(backend), "renderer", None)
    if not path:
        raise RenderError(f"backend {backend.name!r} declares no renderer")
    module, _, name = path.partition(":")
    cls = getattr(importlib.import_module(module), name)
    return cls(backend, instance, width, height, robot)


def save_frames(path: Path, frames: list[np.ndarray], fps: float) -> None:
    """Write the last frame as a PNG, or every frame as an H.264 MP4 (imageio with imageio-ffmpeg's own ffmpeg)."""
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".png", ".mp4"):
        raise RenderError(f"{path}: expected a .png or .mp4 file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".png":
        imageio.imwrite(path, frames[-1])
    else:
        imageio.mimwrite(path, frames, fps=fps, codec="libx264", macro_block_size=1)


def episode_frames(backend: str, obj: ArticulatedObject, policy: str | None = None, steps: int = 100,
                   seed: int = 0, initial_open: float = 0.0, width: int = 320, height: int = 240,
                   progress: Callable[[], None] = lambda: None) -> list[np.ndarray]:
    """Pictures of one episode of `obj` on `backend`: the first state, then one per control step while `policy`
    (a baseline, module:callable or a training run folder: flexbench.baselines.resolve_policy) acts; only the
    first without one. The env runs in the world frame with one slot, for all `steps` (success does not end it);
    `progress()` is called after every frame."""
    from flexbench.baselines import resolve_policy
    from flexbench.envs.force_space import EnvConfig, EnvConfigError, ForceSpaceEnv

    config = EnvConfig(joint=obj.joint_type, num_envs=1, episode_steps=steps, frame="world",
                       initial_open=initial_open, terminate_on_success=False)  # the video runs all `steps`
    env = ForceSpaceEnv([obj], config, backend, seed=seed)
    try:
        actor = None if policy is None else resolve_policy(policy).policy
        if hasattr(actor, "reseed"):  # a random policy draws from the episode's seed
            actor.reseed(seed)
        if actor is not None and actor.joint not in (None, obj.joint_type):
            raise EnvConfigError(f"policy {policy!r} controls {actor.joint} joints; {obj.folder} is {obj.joint_type}")
        env.reset(seed=seed)
        with make_renderer(env.backend, int(env.active[0]), width, height) as renderer:
            frames = [renderer.render()]
            progress()
            while actor is not None and env.running[0]:
                env.step(actor.act(env.world_state))
                frames.append(renderer.render())
                progress()
        return frames
    finally:
        env.close()


class TrialPictures:
    """Pictures of trial 0 of a robot executor's batch, taken on the executor's recorder seam (`capture(run)` after
    every control step, `end_batch` when the trials end): every `every`-th control step (steps 0, every, ...
    counted from the first), or only step `frame`, or with neither the state the trial ends in."""

    def __init__(self, width: int = 320, height: int = 240, every: int | None = None, frame: int | None = None,
                 progress: Callable[[], None] = lambda: None) -> None:
        self.size, self.every, self.frame, self.progress = (width, height), every, frame, progress
        self.frames: list[np.ndarray] = []
        self.steps = 0
        self.failure = ""
        self._backend: Backend | None = None  # the scene of the last control step
        self._renderer: Renderer | None = None

    def begin_batch(self) -> None:
        """The executor's start of a batch (nothing to picture before the first control step)."""

    def capture(self, run) -> None:
        """After control step `self.steps` of `run` (a flexbench.execution.executor.Execution)."""
        step, self.steps, self._backend = self.steps, self.steps + 1, run.backend
        if self.every is not None and step % self.every == 0 or step == self.frame:
            self.frames.append(self._picture())
        self.progress()

    def end_batch(self, obj, config, yaw, sim_version, failures: list[str], chi) -> None:
        """The trials ended (RobotRecorder's signature): keep trial 0's failure; picture the last state if asked."""
        self.failure = failures[0]
        if self.every is None and self.frame is None and self.steps:
            self.frames.append(self._picture())

    def _picture(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = make_renderer(self._backend, 0, *self.size)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()


def robot_episode_frames(backend: str, obj: ArticulatedObject, robot: str, policy: str = "analytic",
                         steps: int = 100, seed: int = 0, width: int = 320, height: int = 240,
                         every: int | None = None, frame: int | None = None,
                         progress: Callable[[], None] = lambda: None) -> tuple[list[np.ndarray], int, str]:
    """Pictures of one robot executor trial of `obj` (flexbench.execution: grasp, probe, then `policy` for up to
    `steps` control steps) on `backend` with `robot`, at the executor's yaw for `seed` (TrialPictures says which
    steps). Returns the pictures, the control steps the trial ran and its failure ("" for a success)."""
    from flexbench.baselines import resolve_policy
    from flexbench.envs.force_space import EnvConfigError
    from flexbench.execution.executor import ExecConfig, execute_object

    actor = resolve_policy(policy).policy
    if actor.joint not in (None, obj.joint_type):
        raise EnvConfigError(f"policy {policy!r} controls {actor.joint} joints; {obj.folder} is {obj.joint_type}")
    config = ExecConfig(robot=robot, backend=backend, trials=1, seed=seed, episode_steps=steps)
    pictures = TrialPictures(width, height, every, frame, progress)
    try:
        batch = execute_object(actor, obj, config, recorder=pictures)
    finally:
        pictures.close()
    if not pictures.steps:
        raise RenderError(f"the {robot} trial did not run: {batch.failures[0]}")
    if frame is not None and frame >= pictures.steps:
        raise EnvConfigError(f"--frame {frame}: the trial ran {pictures.steps} control steps (0 .. {pictures.steps - 1})")
    return pictures.frames, pictures.steps, pictures.failure


class SlotPictures:
    """Pictures of a ForceSpaceEnv's slots: one renderer per object instance, made when the instance is first drawn
    (a slot's active instance changes with its episodes)."""

    def __init__(self, env: ForceSpaceEnv, width: int = 320, height: int = 240) -> None:
        self.core = env
        self.size = (width, height)
        self._renderers: dict[int, Renderer] = {}

    def frame(self, slot: int) -> np.ndarray:
        instance = int(self.core.active[slot])
        if instance not in self._renderers:
            self._renderers[instance] = make_renderer(self.core.backend, instance, *self.size)
        return self._renderers[instance].render()

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


IMAGE_TOPIC = "/camera/image"
_SPOOLED = struct.Struct("<QQI")  # episode index, control step, PNG length


class EpisodeImages:
    """Camera pictures of recorded episodes every `every` control steps (steps 0, k, 2k, ... of each episode),
    spooled to a temporary file while the recording runs (one env after another: `begin(env)` ... `end()`), then
    put into the finished MCAP file as `foxglove.CompressedImage` (PNG) messages on /camera/image, beside its
    other topics (`write_into`). Pictures of episodes the file does not hold (never ended) are dropped."""

    def __init__(self, every: int, width: int = 320, height: int = 240) -> None:
        if every < 1:
            raise RenderError(f"images every {every} control steps: expected >= 1")
        self.every = every
        self.size = (width, height)
        self.env: ForceSpaceEnv | None = None
        self.pictures: SlotPictures | None = None
        self._spool = tempfile.TemporaryFile()
        self.count = 0

    def begin(self, env: ForceSpaceEnv) -> None:
        """Picture `env`'s slots from now on (renderers are made per instance as they are first drawn)."""
        self.end()
        self.env, self.pictures = env, SlotPictures(env, *self.size)

    def end(self) -> None:
        """Free the current env's renderers (before the env closes)."""
        if self.pictures is not None:
            self.pictures.close()
        self.env = self.pictures = None

    def capture(self, slots: np.ndarray) -> None:
        """Picture `slots` (indices) whose episode is at a multiple of `every` control steps (call after a reset
        and after every step, before finished slots restart)."""
        import imageio.v3 as iio

        env, pictures = self.env, self.pictures
        for s in np.asarray(slots, dtype=np.int64).tolist():
            step = int(env.t[s])
            if step % self.every == 0:
                png = iio.imwrite("<bytes>", pictures.frame(s), extension=".png")
                self._spool.write(_SPOOLED.pack(int(env.episode_index[s]), step, len(png)) + png)
                self.count += 1

    def write_into(self, path: Path, control_dt: float) -> int:
        """Rewrite the finished recording at `path` (atomically) with the pictures of its episodes added; each at
        its episode's start (from the episode's Metadata record) plus its simulated time. Returns how many."""
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from mcap.reader import make_reader
        from mcap.writer import Writer
        from mcap_protobuf.schema import build_file_descriptor_set

        path = Path(path)
        tmp = path.with_name(f".{path.name}.images.tmp")
        with open(path, "rb") as src, open(tmp, "wb") as dst:
            reader = make_reader(src)
            summary = reader.get_summary()
            metadata = list(reader.iter_metadata())
            starts = {int(m.metadata["index"]): int(m.metadata["start_time_ns"]) for m in metadata
                      if m.name == "flexbench.episode"}
            writer = Writer(dst)
            writer.start(reader.get_header().profile, reader.get_header().library)
            schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
            channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
                        for cid, c in summary.channels.items()}
            for _, channel, message in reader.iter_messages(log_time_order=False):
                writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                                   message.sequence)
            schema = writer.register_schema(CompressedImage.DESCRIPTOR.full_name, "protobuf",
                                            build_file_descriptor_set(CompressedImage).SerializeToString())
            channel = writer.register_channel(IMAGE_TOPIC, "protobuf", schema)
            written = 0
            self._spool.seek(0)
            while header := self._spool.read(_SPOOLED.size):
                episode, step, size = _SPOOLED.unpack(header)
                png = self._spool.read(size)
                if episode not in starts:  # an episode that never ended is not in the recording
                    continue
                log_time = starts[episode] + int(round(step * control_dt * 1e9))
                image = CompressedImage(frame_id="camera", format="png", data=png)
                image.timestamp.FromNanoseconds(log_time)
                writer.add_message(channel, log_time, image.SerializeToString(), log_time, written)
                written += 1
            for record in metadata:
                writer.add_metadata(record.name, record.metadata)
            for attachment in reader.iter_attachments():
                writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                      attachment.media_type, attachment.data)
            writer.finish()
        os.replace(tmp, path)
        return written

    def close(self) -> None:
        self.end()
        self._spool.close()
