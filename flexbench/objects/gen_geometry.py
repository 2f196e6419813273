"""Box geometry for the object generator: every part is a set of axis-aligned boxes in the Y-up data frame.

Data frame (PartNet-Mobility's): x to the object's right, y up, z out of its front. A box is one closed,
outward-wound mesh (8 vertices, 12 triangles), so a backend's per-mesh convex hull is the box itself and a
hollow shell made of panel boxes stays hollow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Vec3 = tuple[float, float, float]

# Triangles of a box whose corner k has coordinates (hi if bit b of k else lo) along axis b: outward winding.
BOX_FACES = np.array(
    [[0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5], [0, 1, 5], [0, 5, 4],
     [2, 6, 7], [2, 7, 3], [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6]],
    dtype=np.int64,
)  # fmt: skip


@dataclass(frozen=True)
class Box:
    """An axis-aligned box from corner `lo` to corner `hi` (data frame, dataset units)."""

    lo: Vec3
    hi: Vec3

    def __post_init__(self) -> None:
        if not all(h > l for l, h in zip(self.lo, self.hi)):
            raise ValueError(f"degenerate box {self.lo} -> {self.hi}")

    def vertices(self) -> np.ndarray:
        """The 8 corners, corner k taking hi along axis b when bit b of k is set."""
        lo, hi = np.array(self.lo), np.array(self.hi)
        bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
        return np.where(bits == 1, hi, lo)


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> Box:
    """A box from its extents along x, y and z."""
    return Box((x0, y0, z0), (x1, y1, z1))


def shell_panels(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, t: float) -> list[Box]:
    """Five non-overlapping panels (bottom, top, left, right, back) of a box open at its front (+z)."""
    return [
        box(x0, x1, y0, y0 + t, z0, z1),
        box(x0, x1, y1 - t, y1, z0, z1),
        box(x0, x0 + t, y0 + t, y1 - t, z0, z1),
        box(x1 - t, x1, y0 + t, y1 - t, z0, z1),
        box(x0 + t, x1 - t, y0 + t, y1 - t, z0, z0 + t),
    ]


def tray_panels(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float, t: float) -> list[Box]:
    """Four panels (bottom, left, right, back) of a tray open at its top and front; its front is a separate plate."""
    return [
        box(x0, x1, y0, y0 + t, z0, z1),
        box(x0, x0 + t, y0 + t, y1, z0, z1),
        box(x1 - t, x1, y0 + t, y1, z0, z1),
        box(x0 + t, x1 - t, y0 + t, y1, z0, z0 + t),
    ]


HANDLE_STYLES = ("bar", "knob", "lip", "block")


@dataclass(frozen=True)
class HandleSpec:
    """A handle on a front face at z = `face_z`: `style`, centre (`cx`, `cy`), long side along x (`horizontal`)
    or y, `length` of the long side, `protrusion` out of the face, `thickness` of the gripped section."""

    style: str
    cx: float
    cy: float
    horizontal: bool
    length: float
    protrusion: float
    thickness: float
    face_z: float


def handle_boxes(h: HandleSpec) -> list[Box]:
    """Boxes of one handle: a bar on two posts, a knob-ish block, a lip (edge pull) or a wide grip block."""
    half_l, half_t, z0 = h.length / 2.0, h.thickness / 2.0, h.face_z

    def oriented(along: tuple[float, float], across: tuple[float, float], z: tuple[float, float]) -> Box:
        (a0, a1), (c0, c1) = along, across
        if h.horizontal:
            return box(h.cx + a0, h.cx + a1, h.cy + c0, h.cy + c1, *z)
        return box(h.cx + c0, h.cx + c1, h.cy + a0, h.cy + a1, *z)

    if h.style == "bar":
        bar_z = (z0 + h.protrusion - h.thickness, z0 + h.protrusion)
        post = min(h.thickness, h.length / 6.0)
        inset = half_l - post
        return [
            oriented((-half_l, half_l), (-half_t, half_t), bar_z),
            oriented((-inset - post, -inset), (-half_t, half_t), (z0, bar_z[0])),
            oriented((inset, inset + post), (-half_t, half_t), (z0, bar_z[0])),
        ]
    if h.style in ("knob", "lip", "block"):
        return [oriented((-half_l, half_l), (-half_t, half_t), (z0, z0 + h.protrusion))]
    raise ValueError(f"unknown handle style {h.style!r}; expected one of {HANDLE_STYLES}")
