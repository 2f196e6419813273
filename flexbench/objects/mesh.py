"""Untrusted-file access and the mesh layer: confined, size-capped reads; a strict OBJ reader; convex hulls.

Object folders come from the internet: every file is resolved inside the folder (no absolute paths, no `..`
or symlink escapes, regular files only) and its size is checked with fstat before a byte is read.
"""

from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MESH_FILE_CAP = 32 * 2**20  # bytes per mesh file
OBJECT_MESH_CAP = 256 * 2**20  # bytes of all distinct mesh files of one object
TEXT_FILE_CAP = 8 * 2**20  # bytes per URDF / JSON / semantics file
SLAB_HALF_THICKNESS = 0.001  # m: a flat mesh's hull becomes a 2 mm slab around it
FLAT_EXTENT = 1.0e-4  # m: a hull thinner than this along some direction counts as flat

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


class ObjectError(ValueError):
    """A problem with an object folder, as one line "PATH[:LINE]: problem"."""

    def __init__(self, path: str | os.PathLike, problem: str, line: int | None = None):
        self.path, self.problem, self.line = str(path), " ".join(str(problem).split()), line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {self.problem}")

    def __reduce__(self):
        return ObjectError, (self.path, self.problem, self.line)


class MeshError(ObjectError):
    """A broken mesh file: the loader skips that part with a warning unless the target link is left empty."""


def parse_number(text: str) -> float:
    """A strict decimal float ('1', '-0.5', '2e-3'); raises ValueError on anything else or a non-finite value."""
    s = text.strip()
    if not _NUMBER.fullmatch(s):
        raise ValueError(f"{text!r} is not a number")
    value = float(s)
    if not np.isfinite(value):
        raise ValueError(f"{text!r} is not a finite number")
    return value


def resolve_inside(folder: Path, ref: str, source: Path, line: int | None = None) -> Path:
    """The real path of `ref` (relative to `folder`), refused unless it stays inside the folder.

    Only metadata is touched (realpath follows symlinks by reading links, never file contents)."""
    if not ref or "\x00" in ref:
        raise ObjectError(source, f"file reference {ref!r} is empty or contains a NUL byte", line)
    if "://" in ref or ref.startswith(("/", "\\")) or os.path.isabs(ref) or re.match(r"^[A-Za-z]:", ref):
        raise ObjectError(source, f"file reference {ref!r} is absolute or a URL; only paths inside the object folder are allowed", line)
    root = os.path.realpath(folder)
    real = os.path.realpath(os.path.join(root, ref))
    if os.path.commonpath([root, real]) != root:
        raise ObjectError(source, f"file reference {ref!r} escapes the object folder (resolves to {real})", line)
    return Path(real)


def check_regular(path: Path, cap: int, shown: Path) -> int:
    """Size of `path` after checking it exists, is a regular file and is at most `cap` bytes (raises MeshError)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise MeshError(shown, "file is missing") from None
    except OSError as e:
        raise MeshError(shown, f"cannot stat file ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise MeshError(shown, "not a regular file")
    if st.st_size > cap:
        raise ObjectError(shown, f"file is {st.st_size} bytes, over the {cap}-byte limit")
    return st.st_size


def read_capped(path: Path, cap: int, shown: Path) -> bytes:
    """The bytes of a regular file of at most `cap` bytes, checked with fstat on the opened descriptor."""
    check_regular(path, cap, shown)
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except OSError as e:
        raise MeshError(shown, f"cannot open file ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > cap:
            raise ObjectError(shown, f"file changed while being opened or is over the {cap}-byte limit")
        chunks, total = [], 0
        while chunk := os.read(fd, min(1 << 20, cap + 1 - total)):
            chunks.append(chunk)
            total += len(chunk)
            if total > cap:
                raise ObjectError(shown, f"file grew past the {cap}-byte limit while being read")
        return b"".join(chunks)
    finally:
        os.close(fd)


def decode_text(data: bytes, shown: Path) -> str:
    """UTF-8 text (a BOM is allowed); undecodable bytes raise MeshError naming the offset."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise MeshError(shown, f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None


@dataclass(frozen=True)
class RawMesh:
    """An OBJ's vertices (n, 3) and triangles (m, 3) in its own file frame, unscaled."""

    vertices: np.ndarray
    faces: np.ndarray


def parse_obj(text: str, shown: Path) -> RawMesh:
    """Parse `v` and `f` records of an OBJ (v/vt/vn forms, negative indices, polygons fan-triangulated)."""
    vertices: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0] not in ("v", "f"):
            continue
        if fields[0] == "v":
            if len(fields) < 4:
                raise MeshError(shown, "vertex needs 3 coordinates", lineno)
            try:
                xyz = (float(fields[1]), float(fields[2]), float(fields[3]))
            except ValueError:
                xyz = (np.nan,)
            if not all(map(math.isfinite, xyz)) or "_" in line:
                raise MeshError(shown, f"bad vertex {' '.join(fields[1:4])!r}: expected 3 finite numbers", lineno)
            vertices.append(xyz)
            continue
        if len(fields) < 4:
            raise MeshError(shown, "face needs at least 3 vertices", lineno)
        corners = []
        for token in fields[1:]:
            head = token.split("/", 1)[0]
            try:
                k = int(head)
            except ValueError:
                k = 0
            if k == 0 or "_" in head:
                raise MeshError(shown, f"bad face index {token!r}", lineno)
            k = k - 1 if k > 0 else len(vertices) + k
            if not 0 <= k < len(vertices):
                raise MeshError(shown, f"face index {head} out of range (1..{len(vertices)} defined so far)", lineno)
            corners.append(k)
        faces.extend((corners[0], corners[i], corners[i + 1]) for i in range(1, len(corners) - 1))
    if not vertices:
        raise MeshError(shown, "mesh has no vertices")
    if not faces:
        raise MeshError(shown, "mesh has no faces")
    return RawMesh(np.array(vertices, dtype=np.float64), np.array(faces, dtype=np.int64))


def read_obj(path: Path, shown: Path) -> RawMesh:
    """Read and parse one OBJ file under the per-file size cap."""
    return parse_obj(decode_text(read_capped(path, MESH_FILE_CAP, shown), shown), shown)


def hull_vertices(vertices: np.ndarray) -> tuple[np.ndarray, bool]:
    """Convex-hull vertices of a point set and whether it is flat; a flat set is padded into a thin slab.

    Flat means thinner than FLAT_EXTENT along some principal direction (coplanar, colinear or a point), or
    rejected by Qhull: every backend can then still build a convex collider from the slab."""
    from scipy.spatial import ConvexHull, QhullError  # imported here: scipy.spatial costs 0.2 s at import

    centred = vertices - vertices.mean(axis=0)
    basis = np.linalg.eigh(centred.T @ centred)[1].T  # principal directions, rows
    extent = np.ptp(centred @ basis.T, axis=0)
    thin = extent < FLAT_EXTENT
    if not thin.any():
        try:
            return vertices[ConvexHull(vertices).vertices], False
        except QhullError:
            thin = extent <= extent.max() * 1e-6 + FLAT_EXTENT
    padded = vertices
    for direction in basis[thin]:
        offset = SLAB_HALF_THICKNESS * direction
        padded = np.concatenate([padded + offset, padded - offset])
    try:
        return padded[ConvexHull(padded).vertices], True
    except QhullError:
        lo, hi = padded.min(axis=0), padded.max(axis=0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        return corners, True


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` points drawn uniformly by area on a triangle mesh (area-weighted triangles, uniform barycentrics)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    weights = area / area.sum() if area.sum() > 0 else np.full(len(faces), 1.0 / len(faces))
    pick = rng.choice(len(faces), size=n, p=weights)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tri[pick]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
