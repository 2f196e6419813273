"""Build one MjModel holding N instances of articulated objects, programmatically through `mujoco.MjSpec`.

Layout per instance i: a root body `i{i}/root` (child of the world, no joint: welded) at the base pose; moving it
(model.body_pos and body_quat) moves the whole instance. Below it, by mode:
- reduced: `i{i}/static` (the root itself, holding the static hulls) and its child `i{i}/moving` at the joint
  frame, holding the moving hulls, on one slide/hinge joint at the moving-body origin;
- full: one body per URDF link named `i{i}/<link>` (the base link is the root), each with its own collision pieces
  and the mass properties of flexbench.backends.articulation; a welded (fixed or locked) joint is no joint, the
  child placed at the joint's lower limit; the target and free joints are slide/hinge joints at the body origin;
- native: the URDF as flexbench.backends.articulation.native_urdf writes it (scaled, visuals dropped, other joints
  fixed at their lower limits when locked) read by MuJoCo's own URDF compiler (masses and inertias from the mesh
  geometry at MuJoCo's default density, its default joint damping, friction, limits and contact parameters,
  geoms colliding with every non-parent body), attached under the root. With free other joints, every non-fixed
  joint stays a joint in full and native mode, those above the target link included (the backend then applies
  the point force as a body wrench, flexbench_mujoco.backend).

Choices (documented because they differ from MuJoCo's defaults; native mode keeps the defaults):
- Mass properties are explicit (`inertiafromgeom=false`): every body gets mass/ipos/inertia from the PhysicsSpec;
  geoms add nothing, so mesh volumes never matter.
- Collisions: object geoms have contype 0 and conaffinity bit Backend.OBJECT_COLLISION_GROUP (1, value 2). Two
  object geoms never collide (neither has a contype bit the other accepts), within an instance or across
  instances. Robot and probe geoms set contype bit 1 (they touch objects) and conaffinity bit
  Backend.ROBOT_COLLISION_GROUP (0). Object geoms have priority 1, so a contact with a robot or probe takes the
  object's friction, solref and solimp: the object's `contact_friction` is the effective pair value (MuJoCo
  would otherwise take the larger of the two coefficients). Contact detection is disabled when the spec's
  contact is off, and in reduced and full scenes without probes or robots, where no geom pair can touch (the
  same physics, without the collision pass).
- Contact softness: object geoms use solref (2 timestep, 1), MuJoCo's stiffest stable time constant.
- Joint limits: MuJoCo limits are soft, acceleration-level spring-dampers (aref = -b v - k r, per unit of the
  joint's effective inertia M; b = 2 / timeconst, k = 1 / (timeconst dampratio)^2). PhysicsSpec's force-level
  stiffness K and damping B give timeconst = max(2 M / B, 2 timestep) (b = B / M, clamped to MuJoCo's stiffest
  stable value) and dampratio = sqrt(B / (2 timeconst K)), which keeps the limit's slow creep rate k / b = K / B
  and reduces to the exact (2 M / B, B / (2 sqrt(K M))) when nothing is clamped. solimp (0.99, 0.99, ...) makes
  the impedance d constant and close to 1, so the limit acts with nearly its full reference acceleration.
  A free non-target joint in full mode gets the stiffest stable limit, solref (2 timestep, 1).
- Integrator implicitfast: joint damping is integrated implicitly, stable for any damping / inertia ratio.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from flexbench.backends.articulation import articulation_links, native_urdf
from flexbench.backends.base import Backend, BackendError, SimConfig
from flexbench.backends.robot_view import robot_placements
from flexbench.backends.scene import ProbeBody, SceneSpec
from flexbench.geometry import yaw_quat
from flexbench.objects.decomposition import convex_pieces
from flexbench.objects.model import ArticulatedObject, SimModel, joint_motion
from flexbench_mujoco.robot import arm_prefix, attach_scene_robots, weld_name
from flexbench_mujoco.robot_export import mjcf_name

OBJECT_CONAFFINITY = 1 << Backend.OBJECT_COLLISION_GROUP
ROBOT_CONAFFINITY = 1 << Backend.ROBOT_COLLISION_GROUP
OBJECT_PRIORITY = 1
LIMIT_SOLIMP = (0.99, 0.99, 0.001, 0.5, 2.0)


@dataclass
class SceneIndex:
    """Per-instance indices into the compiled model (instance axis first), and the instances' SimModels.

    In a reduced scene the layout is regular by construction, so each (N,) index array is also a slice and the
    step path reads MjData through views (no fancy-index copies). Whole-object tables are padded with -1."""

    root_body: np.ndarray  # (N,) the welded root bodies (the instance pose)
    moving_body: np.ndarray  # (N,) body ids of the target links
    joint: np.ndarray  # (N,) joint ids of the target joints
    qpos_adr: np.ndarray  # (N,) qpos address of each target joint
    dof_adr: np.ndarray  # (N,) dof address of each target joint
    sim_models: list[SimModel]
    moving_bodies: list[np.ndarray]  # per instance: every body of the target's moving subtree
    object_geoms: list[np.ndarray]  # per instance: every collision geom
    link_body: np.ndarray  # (N, L) body of each URDF link (full/native), -1 padded
    joint_qpos: np.ndarray  # (N, D) qpos address of each non-fixed URDF joint, -1 where locked or padded
    joint_dof: np.ndarray  # (N, D) its dof address, -1 where locked or padded
    joint_lock: np.ndarray  # (N, D) the value a locked joint is held at (NaN padded)
    probe_body: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    probe_qpos_adr: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def slice(self, name: str) -> slice | np.ndarray:
        """The (N,) index array `name` as an equivalent slice when evenly spaced, else the array itself."""
        idx = getattr(self, name)
        step = int(idx[1] - idx[0]) if len(idx) > 1 else 1
        if step <= 0 or not np.array_equal(idx, idx[0] + step * np.arange(len(idx))):
            return idx
        return slice(int(idx[0]), int(idx[-1]) + 1, step)


def limit_solref(sm: SimModel, timestep: float) -> tuple[float, float]:
    """MuJoCo (timeconst, dampratio) of the joint limit from PhysicsSpec's limit stiffness and damping."""
    m, k, b = sm.effective_inertia, sm.limit_stiffness, sm.limit_damping
    if k <= 0 or b <= 0:
        raise BackendError(f"limit_stiffness and limit_damping must be > 0, got {k} and {b}")
    timeconst = max(2.0 * m / b, 2.0 * timestep)
    return timeconst, float(np.sqrt(b / (2.0 * timeconst * k)))


def matrix_quat(R: np.ndarray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return quat.tolist()


class SceneBuilder:
    """Adds instances to one MjSpec; meshes are added once per distinct object and shared by its instances."""

    def __init__(self, spec: SceneSpec, config: SimConfig) -> None:
        self.scene, self.config = spec, config
        self.mj = mujoco.MjSpec()
        self.mj.modelname = "flexbench"
        self.mj.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
        self.mj.compiler.autolimits = False
        self.mj.compiler.degree = False  # joint ranges are in rad
        self.mj.option.timestep = config.timestep
        self.mj.option.gravity = list(config.gravity_vector)
        if spec.mode != "native":
            self.mj.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        if not spec.contact_enabled or (spec.mode != "native" and not spec.probes and not spec.robots):
            self.mj.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        self.contact_solref = [2.0 * config.timestep, 1.0]
        self.meshes: dict[tuple[int, str], list[str]] = {}
        self.sim_models: dict[int, SimModel] = {}

    # ---- shared pieces --------------------------------------------------------------------------------------
    def sim_model(self, obj: ArticulatedObject) -> SimModel:
        if id(obj) not in self.sim_models:
            try:
                self.sim_models[id(obj)] = obj.sim_model()
            except ValueError as exc:
                raise BackendError(str(exc)) from exc
        return self.sim_models[id(obj)]

    def mesh_names(self, obj: ArticulatedObject, part: str, hulls: list[np.ndarray]) -> list[str]:
        """Names of one convex mesh per hull vertex set of `obj`'s `part`, added on first use (the prefix names
        the object, so MuJoCo's errors do too)."""
        key = (id(obj), part)
        if key not in self.meshes:
            prefix = f"{obj.name}#{len({k[0] for k in self.meshes})}/{part}/"
            self.meshes[key] = [f"{prefix}{k}" for k in range(len(hulls))]
            for name, vertices in zip(self.meshes[key], hulls):
                self.mj.add_mesh(name=name, uservert=np.ascontiguousarray(vertices, dtype=np.float64).ravel().tolist())
        return self.meshes[key]

    def add_geoms(self, body: mujoco.MjsBody, meshes: list[str], friction: float) -> None:
        """Collision geoms of `meshes` on `body`: object collision bits and priority, the spec's friction, no mass."""
        for mesh in meshes:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh, contype=0, conaffinity=OBJECT_CONAFFINITY,
                          priority=OBJECT_PRIORITY, friction=[friction, 0.005, 0.0001], solref=self.contact_solref)

    def add_joint(self, body: mujoco.MjsBody, name: str, joint_type: str, axis: np.ndarray, lower: float, upper: float,
                  damping: float, friction: float, solref: tuple[float, float]) -> None:
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_SLIDE if joint_type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE,
            axis=np.asarray(axis, dtype=np.float64).tolist(), pos=[0.0, 0.0, 0.0],
            range=[lower, upper] if joint_type != "continuous" else [0.0, 0.0],
            limited=mujoco.mjtLimited.mjLIMITED_FALSE if joint_type == "continuous" else mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=damping, frictionloss=friction, armature=0.0,
            solref_limit=list(solref), solimp_limit=list(LIMIT_SOLIMP),
        )

    def root(self, i: int, pose: tuple[float, float, float, float]) -> mujoco.MjsBody:
        return self.mj.worldbody.add_body(name=f"i{i}/root", pos=list(pose[:3]), quat=yaw_quat(pose[3]).tolist())

    # ---- the three modes --------------------------------------------------------------------------------------
    def add_reduced(self, i: int, obj: ArticulatedObject, root: mujoco.MjsBody) -> None:
        sm = self.sim_model(obj)
        si = sm.static_inertial
        root.explicitinertial = True
        root.mass, root.ipos, root.inertia = si.mass, si.com.tolist(), si.inertia.tolist()
        self.add_geoms(root, self.mesh_names(obj, "static", sm.static_hulls), sm.contact_friction)
        frame = sm.joint_frame
        moving = root.add_body(name=f"i{i}/{obj.target_link}", pos=frame[:3, 3].tolist(), quat=matrix_quat(frame[:3, :3]))
        moving.explicitinertial = True
        moving.mass = sm.moving_inertial.mass
        moving.ipos = np.asarray(sm.moving_inertial.com, dtype=np.float64).tolist()
        moving.inertia = np.asarray(sm.moving_inertial.inertia, dtype=np.float64).tolist()
        self.add_joint(moving, f"i{i}/{obj.target_joint}", sm.joint_type, sm.axis, sm.lower, sm.upper, sm.damping,
                       sm.joint_friction, limit_solref(sm, self.config.timestep))
        self.add_geoms(moving, self.mesh_names(obj, "moving", sm.moving_hulls), sm.contact_friction)

    def add_full(self, i: int, obj: ArticulatedObject, root: mujoco.MjsBody) -> None:
        sm = self.sim_model(obj)
        links = articulation_links(obj, lambda part: convex_pieces(part, self.scene.collision))
        welded = welded_joints(obj, self.scene.other_joints)
        bodies: list[mujoco.MjsBody] = []
        stiff = (2.0 * self.config.timestep, 1.0)
        for link in links:
            if link.parent is None:
                body = root
            else:
                j = link.joint
                frame = j.origin @ joint_motion(j, j.lower) if j.name in welded else j.origin
                body = bodies[link.parent].add_body(name=f"i{i}/{link.name}", pos=frame[:3, 3].tolist(),
                                                    quat=matrix_quat(frame[:3, :3]))
                if j.name == obj.target_joint:
                    self.add_joint(body, f"i{i}/{j.name}", sm.joint_type, j.axis, j.lower, j.upper, sm.damping,
                                   sm.joint_friction, limit_solref(sm, self.config.timestep))
                elif j.name not in welded:
                    physics = obj.physics
                    damping = physics.prismatic_damping if j.type == "prismatic" else physics.revolute_damping
                    self.add_joint(body, f"i{i}/{j.name}", j.type, j.axis, j.lower, j.upper, damping,
                                   physics.joint_friction, stiff)
            body.explicitinertial = True
            body.mass, body.ipos = link.inertial.mass, np.asarray(link.inertial.com, dtype=np.float64).tolist()
            body.inertia, body.iquat = np.asarray(link.inertial.inertia, dtype=np.float64).tolist(), [1.0, 0.0, 0.0, 0.0]
            if link.hulls:
                self.add_geoms(body, self.mesh_names(obj, f"{self.scene.collision}/{link.name}", link.hulls),
                               sm.contact_friction)
            bodies.append(body)

    def add_native(self, i: int, obj: ArticulatedObject, root: mujoco.MjsBody) -> None:
        child = native_spec(obj, self.scene.other_joints == "locked")
        weld_at_lower(child, obj, welded_joints(obj, self.scene.other_joints))
        frame = root.add_frame()
        frame.attach_body(child.worldbody.first_body(), f"i{i}/", "")

    def add_probe(self, k: int, probe: ProbeBody) -> None:
        body = self.mj.worldbody.add_body(name=f"probe{k}", pos=list(probe.position))
        body.add_freejoint(name=f"probe{k}")
        sphere = probe.shape == "sphere"
        half = np.asarray(probe.size, dtype=np.float64)
        body.explicitinertial = True
        body.mass, body.ipos = probe.mass, [0.0, 0.0, 0.0]
        body.inertia = ([0.4 * probe.mass * half[0] ** 2] * 3 if sphere else
                        (probe.mass / 3.0 * (np.roll(half, 1) ** 2 + np.roll(half, 2) ** 2)).tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE if sphere else mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist(),
                      contype=OBJECT_CONAFFINITY, conaffinity=ROBOT_CONAFFINITY)

    def add_welds(self) -> None:
        """One inactive weld per arm, its TCP body to its instance's target-link body, that the robot view's
        attach switches on (MuJoCo takes equalities at compile time only); as stiff as the contacts: solref
        (2 timestep, 1), and the joint limits' solimp."""
        placed = robot_placements(self.scene.robots)
        if placed is None:
            return
        desc, instances, _ = placed
        tcp = mjcf_name(desc, desc.ee_link)
        for k, i in enumerate(instances.tolist()):
            self.mj.add_equality(name=weld_name(k), type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                 name1=arm_prefix(k) + tcp, name2=f"i{i}/{self.scene.objects[i].object.target_link}",
                                 active=0, solref=self.contact_solref, solimp=list(LIMIT_SOLIMP))

    def compile(self) -> mujoco.MjModel:
        try:
            return self.mj.compile()
        except ValueError as exc:
            raise BackendError(f"MuJoCo could not compile the scene: {' '.join(str(exc).split())}") from exc


def welded_joints(obj: ArticulatedObject, other_joints: str) -> set[str]:
    """Names of the joints a full or native scene welds: fixed joints, and every other non-target joint when
    `other_joints` is 'locked'."""
    return {j.name for j in obj.joints if j.name != obj.target_joint and (j.type == "fixed" or other_joints == "locked")}


def weld_at_lower(spec: mujoco.MjSpec, obj: ArticulatedObject, names: set[str]) -> None:
    """Remove the joints `names` from a URDF-compiled spec, each child body placed at the joint's lower limit (MuJoCo
    puts URDF joints at the child body's origin, so the motion folds into the body's pose)."""
    for joint in [j for j in spec.joints if j.name in names]:
        body, motion = joint.parent, joint_motion(obj.joint(joint.name), obj.joint(joint.name).lower)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(body.quat, dtype=np.float64))
        body.pos = (np.asarray(body.pos) + R.reshape(3, 3) @ motion[:3, 3]).tolist()
        body.quat = matrix_quat(R.reshape(3, 3) @ motion[:3, :3])
        spec.delete(joint)


def native_spec(obj: ArticulatedObject, lock_other_joints: bool) -> mujoco.MjSpec:
    """`obj`'s URDF as MuJoCo's own URDF compiler reads it (flexbench.backends.articulation.native_urdf: scaled,
    visuals dropped, other joints locked or not), compiled alone first so that a refused mesh is reported with
    the object's file."""
    urdf = Path(obj.folder) / "mobility.urdf"
    try:
        spec = mujoco.MjSpec.from_string(native_urdf(obj, lock_other_joints))
        spec.copy().compile()
    except ValueError as exc:
        raise BackendError(f"{urdf}: MuJoCo's URDF compiler refused the file: {' '.join(str(exc).split())}") from exc
    return spec


def build_model(spec: SceneSpec, config: SimConfig) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compile the scene `spec` (validated by the Backend base class)."""
    builder = SceneBuilder(spec, config)
    add = {"reduced": builder.add_reduced, "full": builder.add_full, "native": builder.add_native}[spec.mode]
    for i, placement in enumerate(spec.objects):
        add(i, placement.object, builder.root(i, placement.pose))
    for k, probe in enumerate(spec.probes):
        builder.add_probe(k, probe)
    attach_scene_robots(builder.mj, spec.robots)  # after the objects: their qpos / dof addresses stay regular
    builder.add_welds()
    model = builder.compile()
    return model, scene_index(model, spec, builder)


def subtrees(model: mujoco.MjModel, roots: np.ndarray) -> list[np.ndarray]:
    """Body ids of each root and its descendants: a contiguous range, as MuJoCo orders bodies depth-first."""
    size = np.ones(model.nbody, dtype=np.int64)
    for body in range(model.nbody - 1, 0, -1):
        size[model.body_parentid[body]] += size[body]
    return [np.arange(int(r), int(r) + size[r]) for r in roots]


def scene_index(model: mujoco.MjModel, spec: SceneSpec, builder: SceneBuilder) -> SceneIndex:
    """Look every instance's bodies, joints and geoms up by name in the compiled model."""
    objects = spec.object_list
    n = len(objects)
    joints = [model.joint(f"i{i}/{obj.target_joint}") for i, obj in enumerate(objects)]
    moving = np.array([model.body(f"i{i}/{obj.target_link}").id for i, obj in enumerate(objects)], dtype=np.int64)
    roots = np.array([model.body(f"i{i}/root").id for i in range(n)], dtype=np.int64)
    geoms = [np.flatnonzero(np.isin(model.geom_bodyid, bodies)) for bodies in subtrees(model, roots)]
    movable = [[j for j in obj.joints if j.movable] for obj in objects]
    d, links = max(map(len, movable)), max(len(obj.links) for obj in objects)
    link_body = np.full((n, links), -1, dtype=np.int64)
    joint_qpos, joint_dof = np.full((n, d), -1, dtype=np.int64), np.full((n, d), -1, dtype=np.int64)
    joint_lock = np.full((n, d), np.nan)
    if spec.mode != "reduced":
        for i, obj in enumerate(objects):
            for k, name in enumerate(obj.links):
                link_body[i, k] = model.body(f"i{i}/{name}").id if name != obj.base_link or spec.mode == "native" else roots[i]
            for k, j in enumerate(movable[i]):
                joint_lock[i, k] = j.lower
                found = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"i{i}/{j.name}")
                if found >= 0:
                    joint_qpos[i, k], joint_dof[i, k] = model.jnt_qposadr[found], model.jnt_dofadr[found]
    probes = np.array([model.body(f"probe{k}").id for k in range(len(spec.probes))], dtype=np.int64)
    return SceneIndex(
        root_body=roots,
        moving_body=moving,
        joint=np.array([j.id for j in joints], dtype=np.int64),
        qpos_adr=np.array([int(j.qposadr[0]) for j in joints], dtype=np.int64),
        dof_adr=np.array([int(j.dofadr[0]) for j in joints], dtype=np.int64),
        sim_models=[builder.sim_model(obj) for obj in objects],
        moving_bodies=subtrees(model, moving),
        object_geoms=geoms,
        link_body=link_body,
        joint_qpos=joint_qpos,
        joint_dof=joint_dof,
        joint_lock=joint_lock,
        probe_body=probes,
        probe_qpos_adr=np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in probes], dtype=np.int64),
    )
