"""Build one MjModel holding N instances of articulated objects, programmatically through `mujoco.MjSpec`.

Layout (depth-first body order): world, then per instance i a `static_i` body (child of the world, no joint:
welded) at the base pose, holding the static hulls, and its child `moving_i` at the joint frame, holding the
moving hulls, on one slide/hinge joint `joint_i` at the moving-body origin. Moving `static_i` (model.body_pos
and body_quat) moves the whole instance.

Choices (documented because they differ from MuJoCo's defaults):
- Mass properties are explicit (`inertiafromgeom=false`): every body gets mass/ipos/inertia from the SimModel;
  geoms add nothing, so mesh volumes never matter.
- Collisions: object geoms have contype 0 and conaffinity bit 1 (value 2). Two object geoms never collide
  (neither has a contype bit the other accepts), within an instance or across instances. Bit 0 (MuJoCo's default
  contype/conaffinity 1) stays free for a future robot; a robot geom collides with objects by setting contype
  bit 1. With no robot nothing can touch, so contact detection is disabled in `opt.disableflags`; a robot scene
  must clear mjDSBL_CONTACT.
- Joint limits: MuJoCo limits are soft, acceleration-level spring-dampers (aref = -b v - k r, per unit of the
  joint's effective inertia M; b = 2 / timeconst, k = 1 / (timeconst dampratio)^2). PhysicsSpec's force-level
  stiffness K and damping B give timeconst = max(2 M / B, 2 timestep) (b = B / M, clamped to MuJoCo's stiffest
  stable value) and dampratio = sqrt(B / (2 timeconst K)), which keeps the limit's slow creep rate k / b = K / B
  and reduces to the exact (2 M / B, B / (2 sqrt(K M))) when nothing is clamped. solimp (0.99, 0.99, ...) makes
  the impedance d constant and close to 1, so the limit acts with nearly its full reference acceleration.
- Integrator implicitfast: joint damping is integrated implicitly, stable for any damping / inertia ratio.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from flexbench.backends.base import BackendError, SimConfig
from flexbench.geometry import yaw_quat
from flexbench.objects.model import ArticulatedObject, SimModel

OBJECT_CONAFFINITY = 2  # bit 1: "articulated object"; bit 0 is left free for a robot
LIMIT_SOLIMP = (0.99, 0.99, 0.001, 0.5, 2.0)


@dataclass(frozen=True)
class SceneIndex:
    """Per-instance indices into the compiled model, and the instances' SimModels (instance axis first).

    The layout is regular by construction, so each index array is also a slice: the step path reads MjData
    through views (no fancy-index copies)."""

    static_body: np.ndarray  # (N,) body ids of the welded static bodies
    moving_body: np.ndarray  # (N,) body ids of the moving (target link) bodies
    joint: np.ndarray  # (N,) joint ids of the target joints
    qpos_adr: np.ndarray  # (N,) qpos address of each target joint
    dof_adr: np.ndarray  # (N,) dof address of each target joint
    sim_models: list[SimModel]

    def slice(self, field: str) -> slice:
        """The index array `field` as an equivalent slice (it is an arithmetic progression by construction)."""
        idx = getattr(self, field)
        step = int(idx[1] - idx[0]) if len(idx) > 1 else 1
        if step <= 0 or not np.array_equal(idx, idx[0] + step * np.arange(len(idx))):
            raise BackendError(f"internal: {field} indices {idx.tolist()} are not evenly spaced")
        return slice(int(idx[0]), int(idx[-1]) + 1, step)


def limit_solref(sm: SimModel, timestep: float) -> tuple[float, float]:
    """MuJoCo (timeconst, dampratio) of the joint limit from PhysicsSpec's limit stiffness and damping."""
    m, k, b = sm.effective_inertia, sm.limit_stiffness, sm.limit_damping
    if k <= 0 or b <= 0:
        raise BackendError(f"limit_stiffness and limit_damping must be > 0, got {k} and {b}")
    timeconst = max(2.0 * m / b, 2.0 * timestep)
    return timeconst, float(np.sqrt(b / (2.0 * timeconst * k)))


def _add_meshes(spec: mujoco.MjSpec, prefix: str, hulls: list[np.ndarray]) -> list[str]:
    """Add one convex mesh per hull vertex set; returns their names (prefixed, so errors name the object)."""
    names = [f"{prefix}{k}" for k in range(len(hulls))]
    for name, vertices in zip(names, hulls):
        spec.add_mesh(name=name, uservert=np.ascontiguousarray(vertices, dtype=np.float64).ravel().tolist())
    return names


def _add_geoms(body: mujoco.MjsBody, meshes: list[str], friction: float) -> None:
    """Collision geoms of `meshes` on `body`: object collision bits, the spec's sliding friction, no mass."""
    for mesh in meshes:
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh,
            contype=0,
            conaffinity=OBJECT_CONAFFINITY,
            friction=[friction, 0.005, 0.0001],
        )


def build_model(objects: list[ArticulatedObject], poses: np.ndarray, config: SimConfig) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compile the scene of `objects[i]` welded at `poses[i] = (x, y, z, yaw)`; meshes are shared per object."""
    spec = mujoco.MjSpec()
    spec.modelname = "flexbench"
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.autolimits = False
    spec.compiler.degree = False  # joint ranges are in rad
    spec.option.timestep = config.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = list(config.gravity_vector)
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT

    # id(object) -> its SimModel and mesh names (static, moving): meshes are added once per distinct object.
    unique: dict[int, tuple[SimModel, list[str], list[str]]] = {}
    per_instance: list[SimModel] = []
    for i, (obj, pose) in enumerate(zip(objects, poses)):
        if id(obj) not in unique:
            try:
                sm = obj.sim_model()
            except ValueError as exc:
                raise BackendError(str(exc)) from exc
            prefix = f"{obj.name}#{len(unique)}"
            unique[id(obj)] = (sm, _add_meshes(spec, f"{prefix}/static", sm.static_hulls),
                               _add_meshes(spec, f"{prefix}/moving", sm.moving_hulls))
        sm, static_meshes, moving_meshes = unique[id(obj)]
        per_instance.append(sm)

        static = spec.worldbody.add_body(name=f"static_{i}", pos=pose[:3].tolist(), quat=yaw_quat(pose[3]).tolist())
        si = sm.static_inertial
        static.explicitinertial = True
        static.mass, static.ipos, static.inertia = si.mass, si.com.tolist(), si.inertia.tolist()
        _add_geoms(static, static_meshes, sm.contact_friction)

        frame = sm.joint_frame
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(frame[:3, :3]).ravel())
        moving = static.add_body(name=f"moving_{i}", pos=frame[:3, 3].tolist(), quat=quat.tolist())
        moving.explicitinertial = True
        moving.mass = sm.moving_inertial.mass
        moving.ipos = np.asarray(sm.moving_inertial.com, dtype=np.float64).tolist()
        moving.inertia = np.asarray(sm.moving_inertial.inertia, dtype=np.float64).tolist()
        moving.iquat = [1.0, 0.0, 0.0, 0.0]
        moving.add_joint(
            name=f"joint_{i}",
            type=mujoco.mjtJoint.mjJNT_SLIDE if sm.joint_type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE,
            axis=np.asarray(sm.axis, dtype=np.float64).tolist(),
            pos=[0.0, 0.0, 0.0],
            range=[sm.lower, sm.upper],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=sm.damping,
            frictionloss=sm.joint_friction,
            armature=0.0,
            solref_limit=list(limit_solref(sm, config.timestep)),
            solimp_limit=list(LIMIT_SOLIMP),
        )
        _add_geoms(moving, moving_meshes, sm.contact_friction)

    try:
        model = spec.compile()
    except ValueError as exc:
        raise BackendError(f"MuJoCo could not compile the scene: {' '.join(str(exc).split())}") from exc
    n = len(objects)
    joints = [model.joint(f"joint_{i}") for i in range(n)]
    index = SceneIndex(
        static_body=np.array([model.body(f"static_{i}").id for i in range(n)], dtype=np.int64),
        moving_body=np.array([model.body(f"moving_{i}").id for i in range(n)], dtype=np.int64),
        joint=np.array([j.id for j in joints], dtype=np.int64),
        qpos_adr=np.array([int(j.qposadr[0]) for j in joints], dtype=np.int64),
        dof_adr=np.array([int(j.dofadr[0]) for j in joints], dtype=np.int64),
        sim_models=per_instance,
    )
    return model, index
