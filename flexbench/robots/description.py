"""Robot descriptions (modelled on ManiSkill's agent classes): names, joints, limits, home and end-effector frame.

Joint ranges, torque limits and the end-effector frame are parsed from robosuite's own MJCF files (the single
source of truth), found through the installed package's location; robosuite itself is never imported here.
The home configurations are robosuite's `init_qpos` of each model class (a test compares them).
Joint and link names are robosuite's without its `robot0_` / `gripper0_` prefixes, the same on every backend.
"""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np


class RobotError(ValueError):
    """A robot that does not exist, or a robosuite model that cannot be read."""


@dataclass(frozen=True)
class JointLimit:
    """One joint: position range (m or rad; +-inf when unlimited) and effort limit (N or N m; inf when none)."""

    name: str
    lower: float
    upper: float
    effort: float = math.inf


@dataclass(frozen=True)
class GripperDescription:
    """A gripper: its joints, the joints its command drives (with open and closed positions), the coupled
    linkage (joint = multiplier x driven joint) where a simulator needs it stated, and its PD drive."""

    name: str  # robosuite gripper class
    xml: str  # path under robosuite/models/assets/
    root_link: str  # the gripper body the arm's hand carries
    links: tuple[str, ...]  # every gripper body, root first
    joints: tuple[JointLimit, ...]  # every gripper joint, in MJCF order
    driven: tuple[str, ...]
    open_q: tuple[float, ...]
    closed_q: tuple[float, ...]
    mimic: tuple[tuple[str, str, float], ...]
    kp: float  # drive stiffness per driven joint (N/m or N m/rad)
    kd: float  # drive damping (N s/m or N m s/rad)
    force_limit: float  # default effort bound of the drive (N or N m)
    tcp: tuple[float, ...]  # end-effector frame in root_link: x, y, z, qw, qx, qy, qz

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def positions(self, closure: float) -> np.ndarray:
        """Every gripper joint's position at `closure` (0 open, 1 closed), the linkage's couplings included."""
        q = np.zeros(len(self.joints))
        names = self.joint_names
        for joint, lo, hi in zip(self.driven, self.open_q, self.closed_q):
            q[names.index(joint)] = lo + closure * (hi - lo)
        for joint, driven, multiplier in self.mimic:
            q[names.index(joint)] = multiplier * q[names.index(driven)]
        return q

    def coupling_error(self, q: np.ndarray) -> np.ndarray:
        """Worst |q_joint - multiplier q_driven| over the linkage's couplings (rad) of gripper positions `q`
        (..., joints), shape (...); zeros for a gripper without a linkage."""
        q = np.asarray(q, dtype=np.float64)
        names = self.joint_names
        errors = [np.abs(q[..., names.index(j)] - m * q[..., names.index(d)]) for j, d, m in self.mimic]
        return np.max(errors, axis=0) if errors else np.zeros(q.shape[:-1])


@dataclass(frozen=True)
class RobotDescription:
    """An arm with its default gripper; `ee_link` is the end-effector (TCP) link, `gripper.tcp` its offset."""

    name: str
    robosuite_model: str  # robosuite model class (robosuite.models.robots)
    xml: str  # path under robosuite/models/assets/
    arm_joints: tuple[JointLimit, ...]
    home: tuple[float, ...]
    gripper: GripperDescription
    root_link: str = "base"
    hand_link: str = "right_hand"
    ee_link: str = "eef"

    @property
    def dof(self) -> int:
        return len(self.arm_joints)

    @property
    def arm_joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.arm_joints)

    @property
    def torque_limits(self) -> np.ndarray:
        return np.array([j.effort for j in self.arm_joints])

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.arm_joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.arm_joints])


def robosuite_assets() -> Path:
    """robosuite's models/assets directory, located without importing robosuite."""
    spec = importlib.util.find_spec("robosuite")
    if spec is None or not spec.submodule_search_locations:
        raise RobotError("robosuite is not installed; the robot models are read from its MJCF assets")
    return Path(list(spec.submodule_search_locations)[0]) / "models" / "assets"


def _parse(relpath: str) -> ET.Element:
    path = robosuite_assets() / relpath
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise RobotError(f"{path}: cannot read robosuite's MJCF: {exc}") from exc


def _float_list(element: ET.Element, field: str, path: str) -> list[float]:
    text = element.get(field)
    try:
        return [float(v) for v in text.split()]
    except (AttributeError, ValueError) as exc:
        raise RobotError(f"{path}: <{element.tag} name={element.get('name')!r}> {field}={text!r}: expected numbers") from exc


def _joints(root: ET.Element, relpath: str) -> tuple[JointLimit, ...]:
    """Every joint of an MJCF file in document order, with its range and its motor's control range."""
    effort = {}
    for motor in root.iter("motor"):
        lo, hi = _float_list(motor, "ctrlrange", relpath)
        effort[motor.get("joint")] = min(abs(lo), abs(hi))
    joints = []
    for joint in root.find("worldbody").iter("joint"):
        name = joint.get("name")
        limited = joint.get("limited", "true" if "range" in joint.attrib else "false") == "true"
        lo, hi = _float_list(joint, "range", relpath) if limited else (-math.inf, math.inf)
        joints.append(JointLimit(name, lo, hi, effort.get(name, math.inf)))
    return tuple(joints)


def _tcp(root: ET.Element, relpath: str, ee_body: str) -> tuple[float, ...]:
    """Pose of body `ee_body` in the gripper's root body (the TCP offset), from the MJCF file."""
    for body in root.iter("body"):
        if body.get("name") == ee_body:
            pos = _float_list(body, "pos", relpath) if "pos" in body.attrib else [0.0, 0.0, 0.0]
            quat = np.array(_float_list(body, "quat", relpath) if "quat" in body.attrib else [1.0, 0.0, 0.0, 0.0])
            return tuple(pos + (quat / np.linalg.norm(quat)).tolist())
    raise RobotError(f"{relpath}: no body named {ee_body!r} (the end-effector frame)")


@dataclass(frozen=True)
class _GripperDrive:
    """What the MJCF does not state in one place: the driven joints, their stroke, the linkage and the PD drive."""

    driven: tuple[str, ...]
    open_q: tuple[float, ...]
    closed_q: tuple[float, ...]
    mimic: tuple[tuple[str, str, float], ...]
    kp: float
    kd: float
    force_limit: float


# Panda: robosuite's position actuators (kp 1000 N/m, +-20 N); damping near critical for the 0.11 kg finger.
# Robotiq 2F-85: robosuite's two position actuators (0..0.8 rad) at kp 5 N m/rad instead of robosuite's 20: at 20
# the squeeze pushed a held knob or bar out between the pads under the probe's few-newton pull (MuJoCo: cabinet_s2_000
# lost in the first probe direction at 20 and at 100, held through all four at 5; microwave_s2_000 and
# dishwasher_s2_000 likewise); its four-bar linkage keeps the inner knuckle at +q and the inner finger at -q of the
# outer knuckle (pads stay parallel).
_GRIPPER_DRIVES = {
    "PandaGripper": _GripperDrive(
        ("finger_joint1", "finger_joint2"), (0.04, -0.04), (0.0, 0.0), (), kp=1000.0, kd=20.0, force_limit=20.0
    ),
    "Robotiq85Gripper": _GripperDrive(
        ("finger_joint", "right_outer_knuckle_joint"),
        (0.0, 0.0),
        (0.8, 0.8),
        (
            ("left_inner_knuckle_joint", "finger_joint", 1.0),
            ("left_inner_finger_joint", "finger_joint", -1.0),
            ("right_inner_knuckle_joint", "right_outer_knuckle_joint", 1.0),
            ("right_inner_finger_joint", "right_outer_knuckle_joint", -1.0),
        ),
        kp=5.0,
        kd=0.05,
        force_limit=10.0,
    ),
}
_GRIPPER_FILES = {
    "PandaGripper": ("grippers/panda_gripper.xml", "right_gripper"),
    "Robotiq85Gripper": ("grippers/robotiq_gripper_85.xml", "robotiq_85_adapter_link"),
}
# name -> (robosuite model class, MJCF path, default gripper, robosuite's init_qpos)
_ROBOTS = {
    "panda": ("Panda", "robots/panda/robot.xml", "PandaGripper",
              (0.0, math.pi / 16.0, 0.0, -math.pi / 2.0 - math.pi / 3.0, 0.0, math.pi - 0.2, math.pi / 4)),
    "ur5e": ("UR5e", "robots/ur5e/robot.xml", "Robotiq85Gripper", (-0.470, -1.735, 2.480, -2.275, -1.590, -1.991)),
    "kinova3": ("Kinova3", "robots/kinova3/robot.xml", "Robotiq85Gripper",
                (0.000, 0.650, 0.000, 1.890, 0.000, 0.600, -math.pi / 2)),
}
ROBOTS: tuple[str, ...] = tuple(_ROBOTS)


def _gripper(name: str) -> GripperDescription:
    relpath, root_link = _GRIPPER_FILES[name]
    root = _parse(relpath)
    joints = _joints(root, relpath)
    drive = _GRIPPER_DRIVES[name]
    known = {j.name for j in joints}
    for joint in drive.driven + tuple(m[0] for m in drive.mimic):
        if joint not in known:
            raise RobotError(f"{relpath}: gripper joint {joint!r} not found (joints: {sorted(known)})")
    links = tuple(body.get("name") for body in root.find("worldbody").iter("body"))
    if not links or links[0] != root_link:
        raise RobotError(f"{relpath}: expected the root body {root_link!r}, found {links[:1]}")
    return GripperDescription(
        name, relpath, root_link, links, joints, drive.driven, drive.open_q, drive.closed_q, drive.mimic,
        drive.kp, drive.kd, drive.force_limit, _tcp(root, relpath, "eef"),
    )


@cache
def robot(name: str) -> RobotDescription:
    """The description of robot `name` (one of ROBOTS, case-insensitive); RobotError lists the known ones."""
    key = name.strip().lower()
    if key not in _ROBOTS:
        raise RobotError(f"unknown robot {name!r}; known robots: {', '.join(ROBOTS)}")
    model, relpath, gripper, home = _ROBOTS[key]
    joints = _joints(_parse(relpath), relpath)
    if len(joints) != len(home):
        raise RobotError(f"{relpath}: {len(joints)} arm joints, but the home configuration has {len(home)}")
    return RobotDescription(key, model, relpath, joints, home, _gripper(gripper))
