"""Arm + gripper from robosuite's model classes, compiled headless, and their URDF + meshes for SAPIEN and PyBullet.

robosuite's MJCF is the single source of truth. `robot_spec` is the MjSpec every flexbench MuJoCo scene attaches;
`export_urdf` writes the same robot as URDF from the COMPILED model: MuJoCo has by then resolved default classes,
mesh scale and directories, euler angles and quaternions, and re-centred each mesh on its principal axes (the
compiled vertices are written, with the compiled geom poses). Site-only links get an explicit zero inertial
(PyBullet would otherwise give them 1 kg); unlimited hinges become `continuous`.

Passive joint parameters: robosuite's model class injects armature 5/(i+1), damping and frictionloss on every
arm joint, and its grippers bring their own. URDF cannot express armature and PyBullet has none, so flexbench
zeroes armature, damping and frictionloss on every robot joint, on every backend; robosuite's actuators are
removed (the backends apply the controller's torques and the gripper drive directly).

The Robotiq 2F-85's linkage: robosuite couples its six hinges with two soft fixed tendons (stiffness 0.4,
coefficients 1, -3, 1), which do not hold the four-bar: under gravity the inner knuckles fall to their limits.
flexbench replaces them with the four-bar's kinematic coupling (inner knuckle = +q, inner finger = -q of the
outer knuckle, `GripperDescription.mimic`) as near-hard MuJoCo joint equalities, the same linkage as PyBullet's gear
constraints and SAPIEN's closed four-bar (the `<mimic>` tags stay in the URDF; SAPIEN builds no tendons of them).

The URDF lands in a user cache directory ($XDG_CACHE_HOME or ~/.cache, then flexbench/robots), one folder per
robot keyed by robosuite's version and a hash of the compiled MJCF, written atomically; nothing is downloaded.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import tempfile
import warnings
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from flexbench.cache import user_cache_dir
from flexbench.robots import RobotDescription, RobotError

ARM_PREFIX = "robot0_"
GRIPPER_PREFIX = "gripper0_"
EXPORT_FORMAT = "2"  # bump when the URDF writer changes, so old cache entries are not reused
# The gripper linkage's joint couplings: stiff (4 ms time constant, twice the 2 ms substep), critically damped, and
# near-hard (impedance 0.99-0.999; MuJoCo's default 0.9-0.95 let a UR5e's 23 N squeeze on a handle bend each inner
# finger 0.056 rad off its coupling, the pads opened 3.2 deg toward the tips and the handle crept out of them:
# 5.9 mm in 3 s held still, out of the gripper under the probe's pull; at 0.99-0.999, 0.0014 rad and 0.6 mm).
COUPLING_SOLREF = (0.004, 1.0)
COUPLING_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)


def robosuite_version() -> str:
    from importlib.metadata import version

    return version("robosuite")


def _errors_only(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


@cache
def robosuite_xml(desc: RobotDescription) -> str:
    """The MJCF string of arm + default gripper from robosuite's model classes (no env, no renderer)."""
    # robosuite logs hints about optional extras (macros, robosuite_models, mink) at import; keep its errors only
    robosuite_log = logging.getLogger("robosuite_logs")
    if _errors_only not in robosuite_log.filters:
        robosuite_log.addFilter(_errors_only)
    from robosuite.models import MujocoWorldBase, robots
    from robosuite.models.grippers import gripper_factory

    arm = getattr(robots, desc.robosuite_model)(idn=0)
    arm.add_gripper(gripper_factory(desc.gripper.name, idn=0))
    world = MujocoWorldBase()
    world.merge(arm)
    return world.get_xml()


def robosuite_init_qpos(desc: RobotDescription) -> np.ndarray:
    """robosuite's own home configuration of the arm (its model class's `init_qpos`), to check descriptions."""
    robosuite_xml(desc)  # imports robosuite quietly
    from robosuite.models import robots

    return np.asarray(getattr(robots, desc.robosuite_model)(idn=0).init_qpos, dtype=np.float64)


def mjcf_name(desc: RobotDescription, name: str) -> str:
    """robosuite's prefixed MJCF name of a flexbench joint or link name (gripper names get the gripper prefix)."""
    gripper = name in desc.gripper.joint_names or name in desc.gripper.links
    return (GRIPPER_PREFIX if gripper else ARM_PREFIX) + name


def robot_spec(desc: RobotDescription) -> mujoco.MjSpec:
    """A fresh MjSpec of the robot as flexbench simulates it: no actuators or sensors, passive joint terms zero."""
    spec = mujoco.MjSpec.from_string(robosuite_xml(desc))
    for element in list(spec.actuators) + list(spec.sensors):
        spec.delete(element)
    for joint in spec.joints:
        joint.armature, joint.frictionloss = 0.0, 0.0
        joint.damping = np.zeros_like(joint.damping)  # MuJoCo 3.9 stores damping as a 3-vector
    if desc.gripper.mimic:
        for tendon in list(spec.tendons):
            spec.delete(tendon)
        for joint, driven, multiplier in desc.gripper.mimic:
            spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1=mjcf_name(desc, joint), name2=mjcf_name(desc, driven),
                              data=[0.0, multiplier] + [0.0] * (mujoco.mjNEQDATA - 2), solref=list(COUPLING_SOLREF),
                              solimp=list(COUPLING_SOLIMP))
    return spec


@cache
def compiled_robot(desc: RobotDescription) -> mujoco.MjModel:
    """The robot alone, compiled (the exporter's input and the check's reference)."""
    return robot_spec(desc).compile()


def cache_root() -> Path:
    """$XDG_CACHE_HOME/flexbench/robots, or ~/.cache/flexbench/robots."""
    return user_cache_dir("robots")


def _origin(pos: np.ndarray, quat_wxyz: np.ndarray) -> str:
    with warnings.catch_warnings():  # at gimbal lock scipy picks one of the equivalent angle triples: still exact
        warnings.simplefilter("ignore", UserWarning)
        rpy = Rotation.from_quat(np.roll(quat_wxyz, -1)).as_euler("xyz")  # URDF rpy: extrinsic x, y, z
    return f'<origin xyz="{" ".join(f"{v:.17g}" for v in pos)}" rpy="{" ".join(f"{v:.17g}" for v in rpy)}"/>'


def _geometry(model: mujoco.MjModel, g: int, mesh_files: dict[int, str]) -> str:
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        return f'<mesh filename="{mesh_files[int(model.geom_dataid[g])]}"/>'
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return f'<box size="{" ".join(f"{2 * v:.17g}" for v in size)}"/>'
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return f'<sphere radius="{size[0]:.17g}"/>'
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return f'<cylinder radius="{size[0]:.17g}" length="{2 * size[1]:.17g}"/>'
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return f'<capsule radius="{size[0]:.17g}" length="{2 * size[1]:.17g}"/>'
    raise RobotError(f"geom {model.geom(g).name!r}: type {kind} has no URDF equivalent")


def _write_obj(path: Path, model: mujoco.MjModel, mesh: int) -> None:
    v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in model.mesh_vert[v0 : v0 + nv]]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in model.mesh_face[f0 : f0 + nf]]
    path.write_text("\n".join(lines) + "\n")


def _strip(name: str) -> str:
    for prefix in (ARM_PREFIX, GRIPPER_PREFIX):
        if name.startswith(prefix):
            return name[len(prefix):]
    return name


def urdf_text(desc: RobotDescription, model: mujoco.MjModel, mesh_files: dict[int, str]) -> str:
    """The URDF of compiled `model`: one link per body, one joint per body (fixed when the body has none)."""
    efforts = {j.name: j.effort for j in desc.arm_joints + desc.gripper.joints}
    mimic = {joint: (source, mult) for joint, source, mult in desc.gripper.mimic}
    out = [f'<?xml version="1.0"?>', f'<robot name="{desc.name}">']
    for b in range(1, model.nbody):
        name = _strip(model.body(b).name)
        out.append(f'  <link name="{name}">')
        mass = float(model.body_mass[b])
        if mass > 0:
            inertial_frame, (ixx, iyy, izz) = _origin(model.body_ipos[b], model.body_iquat[b]), model.body_inertia[b]
        else:  # a site-only link: zero inertial at the link frame (PyBullet ignores a massless link's offset)
            inertial_frame, (ixx, iyy, izz) = _origin(np.zeros(3), np.array([1.0, 0, 0, 0])), (0.0, 0.0, 0.0)
        out.append(f"    <inertial>{inertial_frame}<mass value=\"{mass:.17g}\"/>"
                   f'<inertia ixx="{ixx:.17g}" iyy="{iyy:.17g}" izz="{izz:.17g}" ixy="0" ixz="0" iyz="0"/></inertial>')
        for g in np.flatnonzero(model.geom_bodyid == b):
            if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
                continue  # visual only
            out.append(f"    <collision>{_origin(model.geom_pos[g], model.geom_quat[g])}"
                       f"<geometry>{_geometry(model, int(g), mesh_files)}</geometry></collision>")
        out.append("  </link>")
        parent = int(model.body_parentid[b])
        if parent == 0:
            if not (np.allclose(model.body_pos[b], 0) and np.allclose(model.body_quat[b], [1, 0, 0, 0])):
                raise RobotError(f"{desc.xml}: root body {name!r} is not at the world origin")
            continue
        njnt = int(model.body_jntnum[b])
        if njnt > 1:
            raise RobotError(f"{desc.xml}: body {name!r} has {njnt} joints; URDF allows one per link")
        origin = _origin(model.body_pos[b], model.body_quat[b])
        parent_name = _strip(model.body(parent).name)
        if njnt == 0:
            out.append(f'  <joint name="{name}_fixed" type="fixed"><parent link="{parent_name}"/>'
                       f'<child link="{name}"/>{origin}</joint>')
            continue
        j = int(model.body_jntadr[b])
        if not np.allclose(model.jnt_pos[j], 0.0):
            raise RobotError(f"{desc.xml}: joint {model.joint(j).name!r} is offset from its body; not supported")
        jname = _strip(model.joint(j).name)
        kind = {int(mujoco.mjtJoint.mjJNT_HINGE): "revolute", int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic"}.get(
            int(model.jnt_type[j]))
        if kind is None:
            raise RobotError(f"{desc.xml}: joint {jname!r} is neither a hinge nor a slide")
        limited = bool(model.jnt_limited[j])
        if kind == "revolute" and not limited:
            kind = "continuous"
        effort = efforts.get(jname, np.inf)
        limit_range = f'lower="{model.jnt_range[j][0]:.17g}" upper="{model.jnt_range[j][1]:.17g}" ' if limited else ""
        mimic_tag = ""
        if jname in mimic:
            mimic_tag = f'<mimic joint="{mimic[jname][0]}" multiplier="{mimic[jname][1]:.17g}" offset="0"/>'
        out.append(
            f'  <joint name="{jname}" type="{kind}"><parent link="{parent_name}"/><child link="{name}"/>{origin}'
            f'<axis xyz="{" ".join(f"{v:.17g}" for v in model.jnt_axis[j])}"/>'
            f'<limit {limit_range}effort="{effort if np.isfinite(effort) else 1e6:.17g}" velocity="1e6"/>'
            f"{mimic_tag}<dynamics damping=\"0\" friction=\"0\"/></joint>"
        )
    out.append("</robot>")
    return "\n".join(out) + "\n"


def export_urdf(desc: RobotDescription) -> Path:
    """Path of the robot's URDF in the cache, written first if missing (atomic: a folder renamed into place)."""
    xml = robosuite_xml(desc)
    key = hashlib.sha256((EXPORT_FORMAT + xml).encode()).hexdigest()[:16]
    folder = cache_root() / f"{desc.name}-robosuite{robosuite_version()}-{key}"
    urdf = folder / "robot.urdf"
    if urdf.is_file():
        return urdf
    model = compiled_robot(desc)
    folder.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        (staging / "meshes").mkdir()
        mesh_files = {}
        for g in range(model.ngeom):
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and (model.geom_contype[g] or model.geom_conaffinity[g]):
                mesh = int(model.geom_dataid[g])
                if mesh not in mesh_files:
                    mesh_files[mesh] = f"meshes/{_strip(model.mesh(mesh).name) or 'mesh'}_{mesh}.obj"
                    _write_obj(staging / mesh_files[mesh], model, mesh)
        (staging / "robot.urdf").write_text(urdf_text(desc, model, mesh_files))
        try:
            staging.rename(folder)
        except OSError:  # another process wrote the same folder first: its content is identical
            shutil.rmtree(staging, ignore_errors=True)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return urdf
