"""Load a PartNet-Mobility folder into a validated, scaled ArticulatedObject with one FLEX target joint.

Conventions (see DESIGN.md section 4):
- Frames: the URDF root (`base`) is the Z-up object frame; PartNet's Y-up root joint `rpy="pi/2 0 -pi/2"` is
  kept as an ordinary fixed joint, so every base-frame quantity comes from forward kinematics.
- Target candidates: movable joints whose child link's semantic label is in FLEX_LABELS (a `*_helper` link
  takes its child's label). Several: the largest `travel x size` wins, where travel is the range (prismatic,
  m) or range x largest radius from the hinge (revolute, m of arc) and size the part's box diagonal, on
  unscaled geometry; ties go to the alphabetically first joint name. `target_link` picks any movable joint.
- Continuous joints: URDF limits are used when given (lower < upper); otherwise the joint has no range
  (lower = upper = 0, held at its authored pose) and cannot be a target: an endless knob has no closed state.
- Scale: DEFAULT_SCALE by the target's joint type (the FLEX paper); it multiplies mesh vertices, every origin
  translation and prismatic limits. Revolute limits are angles and stay.
- Handle region (target link frame, closed state, seed 0): HANDLE_POINTS samples on the moving part's visuals
  named "handle*"; otherwise its outer face: the surface band (5 % of the part's depth, 3-20 mm) farthest along
  the motion direction (a hinge: only points at >= 70 % of the largest hinge distance). `handle_normal` is that
  direction; only points where a pull along it drives q up are kept.
- Mesh problems (missing, empty, undecodable, zero faces) skip that part with a warning; the load fails only
  when the target's moving part is left without collision geometry. Unsafe references always fail.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Literal

import numpy as np

from flexbench.objects.mesh import (
    MESH_FILE_CAP,
    OBJECT_MESH_CAP,
    TEXT_FILE_CAP,
    MeshError,
    ObjectError,
    RawMesh,
    check_regular,
    decode_text,
    hull_vertices,
    read_capped,
    read_obj,
    resolve_inside,
    sample_surface,
)
from flexbench.objects.model import ArticulatedObject, FlexJointType, Joint, Link, MeshPart, PhysicsSpec, joint_motion
from flexbench.objects.urdf import GeometryRef, UrdfJoint, UrdfRobot, parse_urdf

DEFAULT_SCALE: dict[FlexJointType, float] = {"prismatic": 0.5, "revolute": 0.3}
FLEX_LABELS = (
    "drawer",
    "slider_drawer",
    "door",
    "rotation_door",
    "translation_door",
    "lid",
    "rotation_lid",
    "translation_lid",
    "tray",
    "translation_tray",
)
SEMANTIC_KINDS = ("hinge", "slider", "static", "free", "heavy")
HANDLE_POINTS = 256
SURFACE_SAMPLES = 20000
FAR_FROM_HINGE = 0.7  # revolute front region: points at >= 70 % of the part's largest hinge distance
SEED = 0
OBJECT_VERTEX_CAP = 5_000_000  # vertices over all mesh references: bounds hull work on a hostile URDF


def load_object(
    folder: str | os.PathLike,
    *,
    target_link: str | None = None,
    joint_type: Literal["prismatic", "revolute"] | None = None,
    scale: float | None = None,
    physics: PhysicsSpec | None = None,
) -> ArticulatedObject:
    """Parse, check and scale one object folder; raises ObjectError (one line naming the file) on bad input."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ObjectError(folder, "not a directory")
    if joint_type not in (None, "prismatic", "revolute"):
        raise ObjectError(folder, f"joint_type {joint_type!r}: expected 'prismatic' or 'revolute'")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise ObjectError(folder, f"scale {scale!r}: expected a positive number")
    robot, warnings = parse_urdf(_read_text(folder, "mobility.urdf"), folder / "mobility.urdf")
    category, anno_id = _read_meta(folder)
    labels = _read_semantics(folder, robot, warnings)
    paths, meshes = _read_meshes(folder, robot, warnings)
    referenced = sum(len(m.vertices) for link in robot.links.values() for r in link.visuals + link.collisions
                     if isinstance(m := meshes[r.filename], RawMesh))
    if referenced > OBJECT_VERTEX_CAP:
        raise ObjectError(folder / "mobility.urdf", f"references {referenced} mesh vertices in all, over the {OBJECT_VERTEX_CAP} limit per object")
    target = _choose_target(folder, robot, labels, meshes, target_link, joint_type)
    scale = scale if scale is not None else DEFAULT_SCALE["prismatic" if target.type == "prismatic" else "revolute"]
    links = _scaled_links(robot, paths, meshes, labels, scale)
    joints = [_scaled_joint(j, scale) for j in robot.joints]
    obj = ArticulatedObject(
        name=folder.resolve().name,
        folder=folder,
        category=category,
        anno_id=anno_id,
        links=links,
        joints=joints,
        base_link=robot.root,
        target_joint=target.name,
        scale=scale,
        physics=physics or PhysicsSpec(),
        handle_points=np.zeros((0, 3)),
        handle_normal=np.zeros(3),
        bbox_min=np.zeros(3),
        bbox_max=np.zeros(3),
        warnings=warnings,
    )
    _require_target_geometry(obj, robot, meshes)
    obj.handle_points, obj.handle_normal = _handle_region(obj)
    obj.bbox_min, obj.bbox_max = _bbox(obj)
    _cross_check_bounding_box(obj, robot)
    _cross_check_mobility(obj, robot)
    return obj


def handle_parts(obj: ArticulatedObject) -> list[tuple[str, MeshPart]]:
    """The moving part's visuals named like "handle*" (PartNet's visual `name`), with their link names."""
    return [
        (name, part)
        for name in obj.moving_links()
        for part in obj.links[name].visuals
        if part.name.lower().startswith("handle")
    ]


def _read_text(folder: Path, name: str) -> str:
    """A small text file of the folder (URDF, JSON, semantics); any problem is an ObjectError, never skipped."""
    shown = folder / name
    try:
        return decode_text(read_capped(resolve_inside(folder, name, shown), TEXT_FILE_CAP, shown), shown)
    except MeshError as e:
        raise ObjectError(e.path, e.problem, e.line) from None


def _read_json(folder: Path, name: str) -> object:
    shown = folder / name
    text = _read_text(folder, name)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ObjectError(shown, f"not valid JSON ({e.msg} at column {e.colno})", e.lineno) from None
    except RecursionError:
        raise ObjectError(shown, "JSON nested too deeply") from None


def _read_meta(folder: Path) -> tuple[str, str]:
    shown = folder / "meta.json"
    meta = _read_json(folder, "meta.json")
    if not isinstance(meta, dict):
        raise ObjectError(shown, f"expected a JSON object, got {type(meta).__name__}")
    category = meta.get("model_cat")
    if not isinstance(category, str) or not category.strip():
        raise ObjectError(shown, "'model_cat' (the category) is missing or not a non-empty string")
    anno_id = meta.get("anno_id", folder.resolve().name)
    if not isinstance(anno_id, (str, int)) or isinstance(anno_id, bool):
        raise ObjectError(shown, f"'anno_id' is {type(anno_id).__name__}; expected a string or integer")
    return category.strip(), str(anno_id)


def _read_semantics(folder: Path, robot: UrdfRobot, warnings: list[str]) -> dict[str, str]:
    """Link -> semantic label from `link_k <kind> <label>` lines; kinds are checked against the joint types."""
    shown = folder / "semantics.txt"
    text = _read_text(folder, "semantics.txt")
    joint_of = {j.child: j for j in robot.joints}
    expected = {"prismatic": ("slider",), "revolute": ("hinge",), "continuous": ("hinge",), "fixed": ("static", "free", "heavy")}
    labels: dict[str, str] = {}
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 3:
            raise ObjectError(shown, f"expected 'link_name kind label', got {line.strip()[:80]!r}", lineno)
        link, kind, label = fields
        if kind not in SEMANTIC_KINDS:
            raise ObjectError(shown, f"unknown kind {kind!r} for '{link}'; expected one of {', '.join(SEMANTIC_KINDS)}", lineno)
        if link not in robot.links:
            warnings.append(f"{shown}:{lineno}: link '{link}' is not in mobility.urdf; ignored")
            continue
        labels[link] = label
        joint = joint_of.get(link)
        if joint is not None and kind not in expected[joint.type]:
            warnings.append(f"{shown}:{lineno}: '{link}' is marked {kind} but joint '{joint.name}' is {joint.type}")
    for joint in robot.joints:  # a prismatic/continuous helper pair: the helper link moves its child's part
        if joint.parent.endswith("_helper") and joint.parent not in labels and joint.child in labels:
            labels[joint.parent] = labels[joint.child]
    return labels


Meshes = dict[str, "RawMesh | MeshError"]


def _read_meshes(folder: Path, robot: UrdfRobot, warnings: list[str]) -> tuple[dict[str, Path], Meshes]:
    """Resolve every mesh reference and check every size with stat, then read each distinct file once.

    Returns filename -> resolved path and filename -> parsed mesh (or the MeshError that skips it)."""
    shown_urdf = folder / "mobility.urdf"
    refs = [ref for link in robot.links.values() for ref in link.visuals + link.collisions]
    paths = {ref.filename: resolve_inside(folder, ref.filename, shown_urdf, ref.line) for ref in refs}
    sizes: dict[Path, int | MeshError] = {}
    for filename, path in paths.items():
        if path not in sizes:
            try:
                sizes[path] = check_regular(path, MESH_FILE_CAP, folder / filename)
            except MeshError as e:
                sizes[path] = e
    total = sum(s for s in sizes.values() if isinstance(s, int))
    if total > OBJECT_MESH_CAP:
        raise ObjectError(folder, f"meshes total {total} bytes, over the {OBJECT_MESH_CAP}-byte limit per object")
    parsed: dict[Path, RawMesh | MeshError] = {}
    for filename, path in paths.items():
        if path in parsed:
            continue
        size = sizes[path]
        try:
            parsed[path] = read_obj(path, folder / filename) if isinstance(size, int) else size
        except MeshError as e:
            parsed[path] = e
        if isinstance(parsed[path], MeshError):
            warnings.append(f"{parsed[path]}; that part is skipped")
    return paths, {filename: parsed[path] for filename, path in paths.items()}


def _link_vertices(ref: GeometryRef, mesh: RawMesh) -> np.ndarray:
    """Unscaled vertices of a mesh reference in its link frame (mesh scale, then the <origin>)."""
    v = mesh.vertices * ref.mesh_scale
    return v @ ref.origin[:3, :3].T + ref.origin[:3, 3]


def _unscaled_points(robot: UrdfRobot, meshes: Meshes) -> dict[str, np.ndarray]:
    """Every link's usable collision vertices (visual if it has no collision mesh) in its own frame, unscaled."""
    out = {}
    for name, link in robot.links.items():
        for refs in (link.collisions, link.visuals):
            pts = [_link_vertices(r, meshes[r.filename]) for r in refs if isinstance(meshes[r.filename], RawMesh)]
            if pts:
                out[name] = np.concatenate(pts)
                break
    return out


def _subtree_points(robot: UrdfRobot, points: dict[str, np.ndarray], link: str) -> np.ndarray:
    """Vertices of `link` and its descendants in `link`'s frame, joints at their lower limits, unscaled."""
    out, stack = [], [(link, np.eye(4))]
    while stack:
        name, T = stack.pop()
        if name in points:
            out.append(points[name] @ T[:3, :3].T + T[:3, 3])
        for j in robot.joints:
            if j.parent == name:
                stack.append((j.child, T @ j.origin @ joint_motion(_scaled_joint(j, 1.0), j.lower)))
    return np.concatenate(out) if out else np.zeros((0, 3))


def _choose_target(
    folder: Path,
    robot: UrdfRobot,
    labels: dict[str, str],
    meshes: Meshes,
    target_link: str | None,
    joint_type: FlexJointType | None,
) -> UrdfJoint:
    shown = folder / "mobility.urdf"
    movable = [j for j in robot.joints if j.type != "fixed"]
    if not movable:
        raise ObjectError(shown, "no movable joint (every joint is fixed): nothing for a FLEX task to open")

    def describe(joints: list[UrdfJoint]) -> str:
        groups: dict[str, list[str]] = {}
        for j in joints:
            groups.setdefault(f"{labels.get(j.child, 'unlabelled')} {_flex(j)}", []).append(j.child)
        shown_names = lambda names: ", ".join(names[:6]) + (f", ... ({len(names)} in all)" if len(names) > 6 else "")
        return "; ".join(f"{kind}: {shown_names(names)}" for kind, names in groups.items()) or "none"

    def usable(j: UrdfJoint) -> str | None:
        if not j.limited:
            return f"continuous joint '{j.name}' has no limits, so no closed/open range"
        if j.upper <= j.lower:
            return f"joint '{j.name}' has zero range ({j.lower}..{j.upper})"
        if joint_type is not None and _flex(j) != joint_type:
            return f"joint '{j.name}' is {_flex(j)}, not {joint_type}"
        return None

    if target_link is not None:
        by_child = {j.child: j for j in movable}
        if target_link not in by_child:
            kind = "a fixed link" if target_link in robot.links else "not a link"
            raise ObjectError(shown, f"target link '{target_link}' is {kind}; movable links: {describe(movable)}")
        joint = by_child[target_link]
        if (problem := usable(joint)) is not None:
            raise ObjectError(shown, f"target link '{target_link}': {problem}")
        return joint
    candidates = [j for j in movable if labels.get(j.child) in FLEX_LABELS and usable(j) is None]
    if not candidates:
        wanted = f"{joint_type} " if joint_type else ""
        raise ObjectError(
            shown,
            f"no FLEX target: no {wanted}movable joint with a limited range moves a part labelled "
            f"{'/'.join(FLEX_LABELS)}; movable links: {describe(movable)}; pass target_link to choose one",
        )
    points = _unscaled_points(robot, meshes)

    def score(j: UrdfJoint) -> tuple[bool, float]:
        pts = _subtree_points(robot, points, j.child)
        if len(pts) == 0:
            return False, 0.0
        if j.type == "prismatic":
            travel = j.upper - j.lower
        else:
            radial = pts - np.outer(pts @ j.axis, j.axis)
            travel = (j.upper - j.lower) * float(np.linalg.norm(radial, axis=1).max())
        return True, travel * float(np.linalg.norm(np.ptp(pts, axis=0)))

    scores = {j.name: score(j) for j in candidates}
    return min(candidates, key=lambda j: (not scores[j.name][0], -scores[j.name][1], j.name))


def _flex(j: UrdfJoint) -> str:
    return {"prismatic": "prismatic", "revolute": "revolute", "continuous": "revolute"}.get(j.type, "fixed")


def _scaled_joint(j: UrdfJoint, scale: float) -> Joint:
    origin = j.origin.copy()
    origin[:3, 3] *= scale
    limit_scale = scale if j.type == "prismatic" else 1.0
    return Joint(j.name, j.type, j.parent, j.child, origin, j.axis.copy(), j.lower * limit_scale, j.upper * limit_scale)  # type: ignore[arg-type]


def _scaled_links(robot: UrdfRobot, paths: dict[str, Path], meshes: Meshes, labels: dict[str, str], scale: float) -> dict[str, Link]:
    """Links with scaled MeshParts in the link frame; a (file, origin, mesh scale) hull is computed once."""
    hulls: dict[tuple, tuple[np.ndarray, np.ndarray, bool]] = {}
    links = {}
    for name, ulink in robot.links.items():
        link = Link(name=name, semantic_label=labels.get(name))
        for refs, out in ((ulink.visuals, link.visuals), (ulink.collisions, link.collisions)):
            for ref in refs:
                mesh = meshes[ref.filename]
                if not isinstance(mesh, RawMesh):
                    continue
                key = (ref.filename, ref.origin.tobytes(), ref.mesh_scale.tobytes())
                if key not in hulls:
                    vertices = _link_vertices(ref, mesh) * scale
                    hulls[key] = (vertices, *hull_vertices(vertices))
                vertices, hull, flat = hulls[key]
                out.append(MeshPart(paths[ref.filename], ref.name, vertices, mesh.faces, hull, flat))
        links[name] = link
    return links


def _require_target_geometry(obj: ArticulatedObject, robot: UrdfRobot, meshes: Meshes) -> None:
    """Fail when the target's moving part has no collision mesh, naming its first broken mesh file if any."""
    moving = obj.moving_links()
    if any(obj.links[name].collisions for name in moving):
        return
    problem = f"target link '{obj.target_link}' has no usable collision geometry"
    for name in moving:
        for ref in robot.links[name].collisions + robot.links[name].visuals:
            error = meshes[ref.filename]
            if isinstance(error, MeshError):
                raise ObjectError(error.path, f"{error.problem}; {problem}", error.line)
    raise ObjectError(obj.folder / "mobility.urdf", problem)


def _moving_triangles(obj: ArticulatedObject, parts_of) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of the chosen parts of the moving links, in the target link frame, closed."""
    T_inv = np.linalg.inv(obj.link_transform(obj.target_link))
    vertices, faces, offset = [], [], 0
    for name in obj.moving_links():
        T = T_inv @ obj.link_transform(name)
        for part in parts_of(name):
            vertices.append(part.vertices @ T[:3, :3].T + T[:3, 3])
            faces.append(part.faces + offset)
            offset += len(part.vertices)
    if not vertices:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.concatenate(vertices), np.concatenate(faces)


def _handle_region(obj: ArticulatedObject) -> tuple[np.ndarray, np.ndarray]:
    """Force points and the pulling direction in the target link frame: handle meshes, else the outer front face.

    Every returned point gets a positive generalized force from a pull along the returned normal."""
    joint = obj.target
    axis = joint.axis
    rng = np.random.default_rng(SEED)
    handles = {id(p) for _, p in handle_parts(obj)}
    if handles:
        v, f = _moving_triangles(obj, lambda n: [p for p in obj.links[n].visuals if id(p) in handles])
        points = sample_surface(v, f, HANDLE_POINTS, rng)
        normal = _motion_direction(joint.type, axis, points)
        if normal is not None:
            keep = _opening(joint.type, axis, normal, points)
            if keep.sum() >= HANDLE_POINTS // 4:
                return points[keep], normal
    v, f = _moving_triangles(obj, lambda n: obj.links[n].visuals or obj.links[n].collisions)
    points = sample_surface(v, f, SURFACE_SAMPLES, rng)
    if joint.type != "prismatic":
        radius = np.linalg.norm(points - np.outer(points @ axis, axis), axis=1)
        points = points[radius >= FAR_FROM_HINGE * radius.max()]
    normal = _motion_direction(joint.type, axis, points)
    shown = obj.folder / "mobility.urdf"
    if normal is None:
        raise ObjectError(shown, f"target link '{obj.target_link}' has no pulling direction (it lies on or around its hinge axis)")
    height = points @ normal
    band = float(np.clip(0.05 * np.ptp(height), 0.003, 0.02))
    front = points[(height >= height.max() - band) & _opening(joint.type, axis, normal, points)]
    if len(front) == 0:
        raise ObjectError(shown, f"target link '{obj.target_link}' has no front face that a pull along {normal.round(3).tolist()} would open")
    pick = rng.choice(len(front), size=min(HANDLE_POINTS, len(front)), replace=False)
    return front[np.sort(pick)], normal


def _motion_direction(kind: str, axis: np.ndarray, points: np.ndarray) -> np.ndarray | None:
    """Unit direction in which the points move as q increases from the closed state (mean for a hinge)."""
    if kind == "prismatic":
        return axis.copy()
    tangent = np.cross(axis, points)
    length = np.linalg.norm(tangent, axis=1)
    ok = length > 1e-6
    if not ok.any():
        return None
    mean = (tangent[ok] / length[ok, None]).mean(axis=0)
    norm = np.linalg.norm(mean)
    return mean / norm if norm > 1e-6 else None


def _opening(kind: str, axis: np.ndarray, normal: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Which points a force along `normal` pushes toward increasing q (strictly positive generalized force)."""
    if kind == "prismatic":
        return np.full(len(points), float(normal @ axis) > 0)
    return np.cross(points, normal) @ axis > 1e-9


def _bbox(obj: ArticulatedObject) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame AABB of every mesh at the closed configuration."""
    pts = []
    for name, link in obj.links.items():
        T = obj.link_transform(name)
        for part in link.visuals + link.collisions:
            pts.append(part.vertices @ T[:3, :3].T + T[:3, 3])
    allv = np.concatenate(pts)
    return allv.min(axis=0), allv.max(axis=0)


def _mesh_frame_link(robot: UrdfRobot) -> str | None:
    """The root's only child: PartNet's meshes and mobility_v2.json are written in its (Y-up) frame."""
    children = [j.child for j in robot.joints if j.parent == robot.root]
    return children[0] if len(children) == 1 else None


def _optional_json(obj: ArticulatedObject, name: str) -> object | None:
    if not (obj.folder / name).exists():
        return None
    try:
        return _read_json(obj.folder, name)
    except ObjectError as e:
        obj.warnings.append(f"{e}; not cross-checked")
        return None


def _cross_check_bounding_box(obj: ArticulatedObject, robot: UrdfRobot) -> None:
    """Warn when bounding_box.json (mesh frame, unscaled) disagrees with the meshes by over 5 % of the size."""
    shown = obj.folder / "bounding_box.json"
    box = _optional_json(obj, "bounding_box.json")
    frame = _mesh_frame_link(robot)
    if box is None or frame is None:
        return
    try:
        lo, hi = (np.array([float(x) for x in box[k]]) for k in ("min", "max"))  # type: ignore[index]
        assert lo.shape == hi.shape == (3,) and np.isfinite([lo, hi]).all()
    except (TypeError, KeyError, ValueError, AssertionError):
        obj.warnings.append(f"{shown}: expected {{'min': [x, y, z], 'max': [x, y, z]}}; not cross-checked")
        return
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) * obj.scale
    T = obj.link_transform(frame)
    c = corners @ T[:3, :3].T + T[:3, 3]
    size = float(np.linalg.norm(obj.bbox_max - obj.bbox_min))
    error = max(np.abs(c.min(axis=0) - obj.bbox_min).max(), np.abs(c.max(axis=0) - obj.bbox_max).max())
    if error > 0.05 * size:
        obj.warnings.append(f"{shown}: box differs from the meshes by {error / obj.scale:.3f} (unscaled units)")


def _cross_check_mobility(obj: ArticulatedObject, robot: UrdfRobot) -> None:
    """Warn where mobility_v2.json disagrees with the URDF on a joint's kind, range or axis direction."""
    shown = obj.folder / "mobility_v2.json"
    entries = _optional_json(obj, "mobility_v2.json")
    frame = _mesh_frame_link(robot)
    if entries is None or frame is None:
        return
    if not isinstance(entries, list):
        obj.warnings.append(f"{shown}: expected a JSON list; not cross-checked")
        return
    joint_of = {j.child: j for j in obj.joints}
    R_frame = obj.link_transform(frame)[:3, :3]
    kinds = {"slider": ("prismatic",), "hinge": ("revolute", "continuous")}
    for entry in entries:
        try:
            link, kind, data = f"link_{int(entry['id'])}", entry["joint"], entry.get("jointData") or {}
            joint = joint_of.get(link)
            if joint is None or kind not in kinds:
                continue
            if joint.type not in kinds[kind]:
                obj.warnings.append(f"{shown}: '{link}' is a {kind} but joint '{joint.name}' is {joint.type}")
                continue
            limit = data.get("limit") or {}
            if not limit.get("noLimit", False) and "a" in limit and "b" in limit:
                span = abs(float(limit["b"]) - float(limit["a"]))
                span = np.radians(span) if kind == "hinge" else span * obj.scale
                if abs(span - (joint.upper - joint.lower)) > 0.02 * max(span, 1e-9) + 1e-6:
                    obj.warnings.append(f"{shown}: '{link}' range {span:.4g} differs from joint '{joint.name}' range {joint.upper - joint.lower:.4g}")
            direction = np.array([float(x) for x in data["axis"]["direction"]])
            axis = R_frame.T @ (obj.link_transform(joint.parent) @ joint.origin)[:3, :3] @ joint.axis
            if abs(float(direction @ axis)) < 0.99 * np.linalg.norm(direction):
                obj.warnings.append(f"{shown}: '{link}' axis {direction.tolist()} is not parallel to joint '{joint.name}' axis")
        except (TypeError, KeyError, ValueError, AttributeError):
            obj.warnings.append(f"{shown}: entry {str(entry)[:60]!r} is malformed; skipped")
