"""A strict URDF reader for articulated objects: defused XML, line numbers in every error, a checked tree.

Geometry stays as file references here (the loader reads meshes); numbers are unscaled URDF values, each
checked against the object limits (counts, coordinates, angles, mesh scales, joint ranges) as it is read.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from defusedxml import DefusedXmlException
from defusedxml.ElementTree import DefusedXMLParser

from flexbench.objects.files import ObjectError, first_names, parse_number
from flexbench.objects.limits import (
    MAX_ANGLE_RAD,
    MAX_COORDINATE_M,
    MAX_JOINTS,
    MAX_LINKS,
    MAX_MESH_REFERENCES,
    MAX_MESH_SCALE,
    MAX_REVOLUTE_RANGE_RAD,
    MIN_MESH_SCALE,
)

JOINT_TYPES = ("fixed", "prismatic", "revolute", "continuous")


@dataclass(frozen=True)
class GeometryRef:
    """A `<visual>` or `<collision>` mesh reference; `origin` is the 4x4 link -> mesh transform (unscaled)."""

    kind: str
    name: str
    filename: str
    mesh_scale: np.ndarray
    origin: np.ndarray
    line: int


@dataclass(frozen=True)
class BoxRef:
    """A `<collision>` box (a robot's finger pads): full `size` (m) and the 4x4 link -> box-centre transform."""

    size: np.ndarray
    origin: np.ndarray
    line: int


@dataclass
class UrdfLink:
    name: str
    line: int
    visuals: list[GeometryRef]
    collisions: list[GeometryRef]
    collision_boxes: list[BoxRef] = field(default_factory=list)  # kept for robots; objects use meshes only


@dataclass(frozen=True)
class UrdfJoint:
    """A joint as written; `limited` is False for a continuous joint without usable limits."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    limited: bool
    line: int


@dataclass
class UrdfObject:
    """The parsed tree of an object's mobility.urdf: links by name, joints in file order, the root link."""

    name: str
    links: dict[str, UrdfLink]
    joints: list[UrdfJoint]
    root: str


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


class _Reader:
    """Parses one URDF file; every error names the file, the line and the attribute."""

    def __init__(self, text: str, shown: Path, revolute_range_limit: float = MAX_REVOLUTE_RANGE_RAD):
        self.shown = shown
        self.revolute_range_limit = revolute_range_limit
        self.lines: dict[int, int] = {}
        self.root = self._parse(text)

    def _parse(self, text: str) -> ET.Element:
        lines = self.lines

        class Builder(ET.TreeBuilder):
            def start(self, tag, attrs):
                element = super().start(tag, attrs)
                lines[id(element)] = parser.parser.CurrentLineNumber
                return element

        parser = DefusedXMLParser(target=Builder(), forbid_dtd=True, forbid_entities=True, forbid_external=True)
        try:
            parser.feed(text)
            return parser.close()
        except DefusedXmlException:
            raise ObjectError(self.shown, "DTD, entity or external-reference declarations are not allowed", parser.parser.CurrentLineNumber) from None
        except ET.ParseError as e:
            raise ObjectError(self.shown, f"malformed XML ({e})", e.position[0]) from None

    def line(self, element: ET.Element) -> int:
        return self.lines.get(id(element), 0)

    def fail(self, element: ET.Element, problem: str) -> ObjectError:
        return ObjectError(self.shown, problem, self.line(element))

    def required(self, element: ET.Element, attribute: str) -> str:
        value = element.get(attribute)
        if value is None or not value.strip():
            raise self.fail(element, f"<{element.tag}> is missing attribute '{attribute}'")
        return value.strip()

    def number(self, element: ET.Element, attribute: str, bound: float) -> float:
        text = self.required(element, attribute)
        try:
            value = parse_number(text)
        except ValueError:
            raise self.fail(element, f"<{element.tag} {attribute}={text[:40]!r}>: expected a finite number") from None
        if abs(value) > bound:
            raise self.fail(element, f"<{element.tag} {attribute}={text[:40]!r}>: magnitude over the {bound:.4g} limit")
        return value

    def vector(self, element: ET.Element | None, attribute: str, default: tuple[float, float, float],
               bound: float, least: float = 0.0) -> np.ndarray:
        """Three finite numbers with magnitudes in [least, bound] (the attribute's default when it is absent)."""
        if element is None or element.get(attribute) is None:
            return np.array(default, dtype=np.float64)
        text = element.get(attribute, "")
        try:
            values = [parse_number(t) for t in text.split()]
        except ValueError:
            values = []
        if len(values) != 3:
            raise self.fail(element, f"<{element.tag} {attribute}={text[:60]!r}>: expected 3 finite numbers")
        if not all(least <= abs(v) <= bound for v in values):
            raise self.fail(element, f"<{element.tag} {attribute}={text[:60]!r}>: magnitudes must lie in [{least:g}, {bound:g}]")
        return np.array(values, dtype=np.float64)

    def origin(self, parent: ET.Element) -> np.ndarray:
        element = parent.find("origin")
        T = np.eye(4)
        T[:3, :3] = rpy_matrix(*self.vector(element, "rpy", (0.0, 0.0, 0.0), MAX_ANGLE_RAD))
        T[:3, 3] = self.vector(element, "xyz", (0.0, 0.0, 0.0), MAX_COORDINATE_M)
        return T

    def geometry(self, link_name: str, element: ET.Element) -> GeometryRef | None:
        mesh = element.find("geometry/mesh")
        if mesh is None:
            return None
        return GeometryRef(
            kind=element.tag,
            name=element.get("name", "") or link_name,
            filename=self.required(mesh, "filename"),
            mesh_scale=self.vector(mesh, "scale", (1.0, 1.0, 1.0), MAX_MESH_SCALE, MIN_MESH_SCALE),
            origin=self.origin(element),
            line=self.line(mesh),
        )

    def link(self, element: ET.Element) -> tuple[UrdfLink, list[str]]:
        name = self.required(element, "name")
        refs, skipped, boxes = {"visual": [], "collision": []}, [], []
        for kind in refs:
            for part in element.findall(kind):
                ref = self.geometry(name, part)
                if ref is None:
                    skipped.append(f"{self.shown}:{self.line(part)}: <{kind}> of link '{name}' has no <mesh> geometry; skipped")
                    box = part.find("geometry/box")
                    if kind == "collision" and box is not None:
                        boxes.append(BoxRef(self.vector(box, "size", (0.0, 0.0, 0.0), MAX_COORDINATE_M),
                                            self.origin(part), self.line(box)))
                else:
                    refs[kind].append(ref)
        return UrdfLink(name, self.line(element), refs["visual"], refs["collision"], boxes), skipped

    def joint(self, element: ET.Element) -> UrdfJoint:
        name = self.required(element, "name")
        kind = self.required(element, "type")
        if kind not in JOINT_TYPES:
            raise self.fail(element, f"joint '{name}' has type {kind!r}; expected one of {', '.join(JOINT_TYPES)}")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise self.fail(element, f"joint '{name}' needs both <parent link=...> and <child link=...>")
        axis_element = element.find("axis")
        axis = self.vector(axis_element, "xyz", (1.0, 0.0, 0.0), MAX_COORDINATE_M)
        norm = float(np.linalg.norm(axis))
        if kind != "fixed" and norm < 1e-9:
            raise self.fail(axis_element, f"joint '{name}' has a zero axis")
        axis = axis / norm if norm >= 1e-9 else np.array([1.0, 0.0, 0.0])
        limit = element.find("limit")
        lower = upper = 0.0
        limited = kind != "continuous"
        bound = MAX_COORDINATE_M if kind == "prismatic" else MAX_ANGLE_RAD
        if kind in ("prismatic", "revolute"):
            if limit is None:
                raise self.fail(element, f"{kind} joint '{name}' has no <limit>")
            lower, upper = self.number(limit, "lower", bound), self.number(limit, "upper", bound)
        elif kind == "continuous" and limit is not None and limit.get("lower") and limit.get("upper"):
            lower, upper = self.number(limit, "lower", bound), self.number(limit, "upper", bound)
            limited = upper > lower
            lower, upper = (lower, upper) if limited else (0.0, 0.0)
        if lower > upper:
            raise self.fail(limit, f"joint '{name}' has lower {lower} > upper {upper}")
        if kind != "prismatic" and upper - lower > self.revolute_range_limit:
            bound_text = "2 pi" if self.revolute_range_limit == MAX_REVOLUTE_RANGE_RAD else f"{self.revolute_range_limit:.4g} rad"
            raise self.fail(limit, f"joint '{name}' has a range of {upper - lower:.4g} rad, over the {bound_text} limit")
        return UrdfJoint(
            name=name,
            type=kind,
            parent=self.required(parent, "link"),
            child=self.required(child, "link"),
            origin=self.origin(element),
            axis=axis,
            lower=lower,
            upper=upper,
            limited=limited,
            line=self.line(element),
        )


def parse_urdf(text: str, shown: Path, revolute_range_limit: float = MAX_REVOLUTE_RANGE_RAD
               ) -> tuple[UrdfObject, list[str]]:
    """Parse and check URDF text (from file `shown`): counts within the limits, unique names, every joint's links
    exist, one parent per link, one root, no cycle; linear in links and joints. Returns the tree and warnings
    (skipped non-mesh geometry). `revolute_range_limit` bounds upper - lower of a hinge (an object's: 2 pi; a robot's
    joints may turn +-2 pi)."""
    reader = _Reader(text, shown, revolute_range_limit)
    root = reader.root
    if root.tag != "robot":
        raise reader.fail(root, f"root element is <{root.tag}>; expected <robot>")
    for tag, limit in (("link", MAX_LINKS), ("joint", MAX_JOINTS)):
        if (count := len(root.findall(tag))) > limit:
            raise ObjectError(shown, f"{count} <{tag}> elements, over the {limit}-{tag} limit")
    references = len(root.findall("link/visual/geometry/mesh")) + len(root.findall("link/collision/geometry/mesh"))
    if references > MAX_MESH_REFERENCES:
        raise ObjectError(shown, f"{references} mesh references, over the {MAX_MESH_REFERENCES}-reference limit")
    links: dict[str, UrdfLink] = {}
    warnings: list[str] = []
    for element in root.findall("link"):
        link, skipped = reader.link(element)
        if link.name in links:
            raise reader.fail(element, f"duplicate link name '{link.name}'")
        links[link.name] = link
        warnings.extend(skipped)
    if not links:
        raise ObjectError(shown, "URDF has no <link>")
    joints: list[UrdfJoint] = []
    parent_of: dict[str, UrdfJoint] = {}
    names: set[str] = set()
    for element in root.findall("joint"):
        joint = reader.joint(element)
        if joint.name in names:
            raise reader.fail(element, f"duplicate joint name '{joint.name}'")
        names.add(joint.name)
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in links:
                raise reader.fail(element, f"joint '{joint.name}' names {role} link '{link}', which is not defined")
        if joint.child in parent_of:
            raise reader.fail(element, f"link '{joint.child}' has two parents (joints '{parent_of[joint.child].name}' and '{joint.name}')")
        if joint.parent == joint.child:
            raise reader.fail(element, f"joint '{joint.name}' connects link '{joint.child}' to itself")
        parent_of[joint.child] = joint
        joints.append(joint)
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        problem = "no root link (the joints form a cycle)" if not roots else f"several root links ({', '.join(roots)}); expected one tree"
        raise ObjectError(shown, problem)
    children: dict[str, list[str]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j.child)
    reached, stack = set(), [roots[0]]
    while stack:
        name = stack.pop()
        reached.add(name)
        stack.extend(children.get(name, []))
    if len(reached) != len(links):
        cut = sorted(set(links) - reached)
        raise ObjectError(shown, f"links {first_names(cut)} form a cycle unreachable from root '{roots[0]}'")
    return UrdfObject(root.get("name", ""), links, joints, roots[0]), warnings
