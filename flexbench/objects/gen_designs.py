"""Random designs of the four FLEX categories, as links made of box parts in the Y-up data frame.

Every object stands on y = -H/2 with its front at +z (PartNet-Mobility's convention: after the root rotation
the front faces base -x and data y becomes base z). Moving parts sit in front of the static body, or inside
it with a clearance, so nothing touches at the closed configuration and opening moves them away from the
body. Dimensions are in the dataset's normalised units (an object is one to two units across).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from flexbench.objects.gen_geometry import Box, HandleSpec, box, handle_boxes, shell_panels, tray_panels

JointKind = Literal["slider", "hinge", "static"]
HandlePlace = Literal["centre", "top", "free_left", "free_right"]


@dataclass
class Part:
    """One named PartNet part (e.g. "drawer", "handle", "frame"); each of its boxes becomes its own OBJ file."""

    name: str
    boxes: list[Box]


@dataclass
class LinkDesign:
    """A link: its semantics label, its parts and its joint to the body (`origin`: a point on the axis)."""

    label: str
    parts: list[Part]
    joint: JointKind = "static"
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lower: float = 0.0
    upper: float = 0.0


@dataclass
class ObjectDesign:
    """A whole object: moving links (the FLEX target first), the static body, and the recorded draws."""

    model_cat: str
    moving: list[LinkDesign]
    body: LinkDesign
    params: dict[str, float | int | str] = field(default_factory=dict)


class Draws:
    """Named random draws, rounded to 1e-4 so every written number is exact, and recorded for meta.json."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.params: dict[str, float | int | str] = {}

    def uniform(self, name: str, lo: float, hi: float) -> float:
        value = round(float(self.rng.uniform(lo, hi)), 4)
        self.params[name] = value
        return value

    def integer(self, name: str, lo: int, hi: int) -> int:
        value = int(self.rng.integers(lo, hi + 1))
        self.params[name] = value
        return value

    def choice(self, name: str, options: tuple[str, ...]) -> str:
        value = options[int(self.rng.integers(len(options)))]
        self.params[name] = value
        return value


@dataclass(frozen=True)
class HandleDraw:
    """A handle's drawn shape and placement, relative to the plate it goes on (see `place_handle`)."""

    style: str
    thickness: float
    protrusion: float
    length_fraction: float
    offset_along: float
    offset_across: float
    inset: float


def draw_handle(d: Draws, styles: tuple[str, ...]) -> HandleDraw:
    """Draw a handle style and its proportions: a bar on posts, a knob-ish block, a lip or a wide grip block."""
    style = d.choice("handle_style", styles)
    if style == "bar":
        thickness = d.uniform("handle_thickness", 0.03, 0.05)
        protrusion = round(thickness + d.uniform("handle_grip_gap", 0.05, 0.1), 4)
        fraction = d.uniform("handle_length_fraction", 0.3, 0.65)
    elif style == "knob":
        thickness = d.uniform("handle_thickness", 0.06, 0.1)
        protrusion = d.uniform("handle_protrusion", 0.05, 0.1)
        fraction = 0.0
    elif style == "lip":
        thickness = d.uniform("handle_thickness", 0.025, 0.04)
        protrusion = d.uniform("handle_protrusion", 0.04, 0.08)
        fraction = d.uniform("handle_length_fraction", 0.4, 0.9)
    else:
        thickness = d.uniform("handle_thickness", 0.05, 0.09)
        protrusion = d.uniform("handle_protrusion", 0.03, 0.06)
        fraction = d.uniform("handle_length_fraction", 0.2, 0.45)
    along = d.uniform("handle_offset_along", -0.1, 0.1)
    across = d.uniform("handle_offset_across", -0.1, 0.3)
    inset = 0.0 if style == "lip" else d.uniform("handle_inset", 0.04, 0.12)
    return HandleDraw(style, thickness, protrusion, fraction, along, across, inset)


def place_handle(h: HandleDraw, plate: Box, horizontal: bool, place: HandlePlace) -> HandleSpec:
    """Put handle `h` on the front face of `plate`, its long side along x (`horizontal`) or y.

    "centre": near the middle (offsets are fractions of the plate); "top": at the top edge; "free_left" /
    "free_right": at that vertical edge (the free edge of a side-hinged door). The handle stays on the plate."""
    (fx0, fy0, _), (fx1, fy1, fz1) = plate.lo, plate.hi
    width, height = fx1 - fx0, fy1 - fy0
    long_side = width if horizontal else height
    length = h.thickness if h.style == "knob" else min(h.length_fraction * long_side, 0.8)
    half_x = (length if horizontal else h.thickness) / 2.0
    half_y = (h.thickness if horizontal else length) / 2.0
    cx, cy = (fx0 + fx1) / 2.0, (fy0 + fy1) / 2.0
    if place == "centre":
        cx += h.offset_along * width
        cy += h.offset_across * height
    elif place == "top":
        cx += h.offset_along * width
        cy = fy1 - half_y - h.inset
    else:
        cx = fx1 - half_x - h.inset if place == "free_right" else fx0 + half_x + h.inset
        cy += h.offset_along * height
    cx = float(np.clip(cx, fx0 + half_x, fx1 - half_x))
    cy = float(np.clip(cy, fy0 + half_y, fy1 - half_y))
    return HandleSpec(h.style, cx, cy, horizontal, length, h.protrusion, h.thickness, fz1)


def _base(d: Draws, x0: float, x1: float, y0: float, z0: float, z1: float) -> tuple[list[Part], float]:
    """Legs, a recessed plinth or nothing under a box-shaped body; returns the parts and the body's bottom y."""
    kind = d.choice("base", ("none", "legs", "plinth"))
    if kind == "legs":
        h, s = d.uniform("leg_height", 0.08, 0.2), d.uniform("leg_size", 0.06, 0.12)
        xs, zs = (x0 + 0.02, x1 - 0.02 - s), (z0 + 0.02, z1 - 0.02 - s)
        return [Part("leg", [box(x, x + s, y0, y0 + h, z, z + s) for x in xs for z in zs])], y0 + h
    if kind == "plinth":
        h, recess = d.uniform("plinth_height", 0.06, 0.15), d.uniform("plinth_recess", 0.03, 0.08)
        return [Part("base", [box(x0 + recess / 2, x1 - recess / 2, y0, y0 + h, z0 + recess / 2, z1 - recess)])], y0 + h
    return [], y0


def _countertop(d: Draws, x0: float, x1: float, y1: float, z0: float, z1: float, front: float) -> tuple[list[Part], float]:
    """An optional overhanging top slab, reaching at most `front` past the body's front plane (the drawer
    fronts' face, so handles stay the foremost part); returns the parts and the y at which the shell ends."""
    if d.choice("top", ("flush", "overhang")) == "flush":
        return [], y1
    t, over = d.uniform("top_thickness", 0.03, 0.06), d.uniform("top_overhang", 0.0, 0.06)
    return [Part("countertop", [box(x0 - over, x1 + over, y1 - t, y1, z0, z1 + min(over, front))])], y1 - t


@dataclass(frozen=True)
class Bay:
    """A drawer opening of a shell: interior y range, and the y range its overlay front may cover."""

    y_lo: float
    y_hi: float
    front_lo: float
    front_hi: float


@dataclass(frozen=True)
class DrawerDraw:
    """Drawn proportions shared by all drawers of an object (clearances, panel sizes, travel, handle)."""

    clearance: float
    tray_wall: float
    front_thickness: float
    front_gap: float
    reveal: float
    side_fraction: float
    depth_fraction: float
    travel_fraction: float
    handle: HandleDraw


def draw_drawer(d: Draws, styles: tuple[str, ...]) -> DrawerDraw:
    """Draw drawer proportions; the travel is 60-90 % of the tray depth."""
    return DrawerDraw(
        clearance=d.uniform("clearance", 0.01, 0.02),
        tray_wall=d.uniform("drawer_wall", 0.02, 0.035),
        front_thickness=d.uniform("front_thickness", 0.03, 0.06),
        front_gap=d.uniform("front_gap", 0.005, 0.015),
        reveal=d.uniform("front_reveal", 0.01, 0.03),
        side_fraction=d.uniform("side_height_fraction", 0.6, 0.95),
        depth_fraction=d.uniform("depth_fraction", 0.8, 0.95),
        travel_fraction=d.uniform("travel_fraction", 0.6, 0.9),
        handle=draw_handle(d, styles),
    )


def _drawers(
    dd: DrawerDraw, bays: list[Bay], x_outer: tuple[float, float], wall: float, z_back: float, z_front: float,
    place: HandlePlace,
) -> list[LinkDesign]:
    """Drawers in `bays` of a shell of outer x range `x_outer` and side walls `wall`, between the inner face
    of the back wall `z_back` and the front plane `z_front`: a four-panel tray behind an overlay front plate
    (a gap in front of the shell), sliding along +z."""
    c, half = dd.clearance, dd.reveal / 2.0
    zf = z_front + dd.front_gap
    depth = round(dd.depth_fraction * (zf - z_back - c), 4)
    travel = round(dd.travel_fraction * depth, 4)
    (ox0, ox1) = x_outer
    links = []
    for bay in bays:
        tray_top = bay.y_lo + c + dd.side_fraction * (bay.y_hi - bay.y_lo - 2 * c)
        tray = tray_panels(ox0 + wall + c, ox1 - wall - c, bay.y_lo + c, tray_top, zf - depth, zf, dd.tray_wall)
        front = box(ox0 + half, ox1 - half, bay.front_lo + half, bay.front_hi - half, zf, zf + dd.front_thickness)
        handle = handle_boxes(place_handle(dd.handle, front, True, place))
        parts = [Part("drawer", [front, *tray]), Part("handle", handle)]
        links.append(LinkDesign("drawer", parts, "slider", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, travel))
    return links


def cabinet(d: Draws) -> ObjectDesign:
    """A storage cabinet with 1-3 drawers: stacked to fill it, or at its top above a closed compartment."""
    n = d.integer("n_drawers", 1, 3)
    w, h, depth = d.uniform("width", 1.0, 1.6), d.uniform("height", 1.5, 2.2), d.uniform("depth", 0.9, 1.4)
    t = d.uniform("wall", 0.025, 0.05)
    x0, x1, y0, y1, z0, z1 = -w / 2, w / 2, -h / 2, h / 2, -depth / 2, depth / 2
    base, yb = _base(d, x0, x1, y0, z0, z1)
    dd = draw_drawer(d, ("bar", "knob", "lip", "block"))
    top, ys = _countertop(d, x0, x1, y1, z0, z1, dd.front_gap + dd.front_thickness)
    inner_lo, inner_hi = yb + t, ys - t
    layout = "top" if n == 1 else d.choice("layout", ("stack", "top"))
    if layout == "stack":
        bay_h = (inner_hi - inner_lo - (n - 1) * t) / n
    else:
        bay_h = min(d.uniform("bay_height", 0.3, 0.55), (inner_hi - inner_lo - n * t - 0.3) / n)
    bays, dividers = [], []
    for i in range(n):
        hi = inner_hi - i * (bay_h + t)
        lo = hi - bay_h
        last = i == n - 1
        front_lo = yb if (last and layout == "stack") else lo - t / 2
        bays.append(Bay(lo, hi, front_lo, ys if i == 0 else hi + t / 2))
        if not (last and layout == "stack"):
            dividers.append(box(x0 + t, x1 - t, lo - t, lo, z0 + t, z1))
    drawers = _drawers(dd, bays, (x0, x1), t, z0 + t, z1, "centre")
    body_parts = [Part("frame", shell_panels(x0, x1, yb, ys, z0, z1, t) + dividers), *base, *top]
    if layout == "top":  # the closed compartment below the drawers: a fixed overlay panel
        half, zf = dd.reveal / 2, z1 + dd.front_gap
        panel = box(x0 + half, x1 - half, yb + half, bays[-1].front_lo - half, zf, zf + dd.front_thickness)
        body_parts.append(Part("panel", [panel]))
    target = d.integer("target_drawer", 0, n - 1)
    moving = [drawers[target]] + [m for i, m in enumerate(drawers) if i != target]
    return ObjectDesign("StorageFurniture", moving, LinkDesign("furniture_body", body_parts), d.params)


def trashcan(d: Draws) -> ObjectDesign:
    """A pull-out trash can: a tall bin with an overlay front that slides out of a housing open at the front."""
    w, h, depth = d.uniform("width", 0.7, 1.1), d.uniform("height", 1.3, 1.9), d.uniform("depth", 0.9, 1.3)
    t = d.uniform("wall", 0.03, 0.05)
    x0, x1, y0, y1, z0, z1 = -w / 2, w / 2, -h / 2, h / 2, -depth / 2, depth / 2
    base, yb = _base(d, x0, x1, y0, z0, z1)
    dd = draw_drawer(d, ("bar", "lip", "block"))
    top, ys = _countertop(d, x0, x1, y1, z0, z1, dd.front_gap + dd.front_thickness)
    bins = _drawers(dd, [Bay(yb + t, ys - t, yb, ys)], (x0, x1), t, z0 + t, z1, "top")
    body = LinkDesign("trashcan_body", [Part("frame", shell_panels(x0, x1, yb, ys, z0, z1, t)), *base, *top])
    return ObjectDesign("TrashCan", bins, body, d.params)


def _feet(d: Draws, x0: float, x1: float, y0: float, z0: float, z1: float) -> tuple[list[Part], float]:
    """Four optional small feet under an appliance; returns the parts and the body's bottom y."""
    if d.choice("feet", ("none", "feet")) == "none":
        return [], y0
    h, s = d.uniform("foot_height", 0.03, 0.06), d.uniform("foot_size", 0.05, 0.1)
    xs, zs = (x0 + 0.05, x1 - 0.05 - s), (z0 + 0.05, z1 - 0.05 - s)
    return [Part("foot", [box(x, x + s, y0, y0 + h, z, z + s) for x in xs for z in zs])], y0 + h


def microwave(d: Draws) -> ObjectDesign:
    """A microwave: a cavity and a control section side by side, and a door hinged at the body's outer edge
    on the cavity side (left or right), opening outward about a vertical axis."""
    w, h, depth = d.uniform("width", 1.4, 1.8), d.uniform("height", 0.8, 1.1), d.uniform("depth", 1.0, 1.3)
    t = d.uniform("wall", 0.03, 0.05)
    x0, x1, y0, y1, z0, z1 = -w / 2, w / 2, -h / 2, h / 2, -depth / 2, depth / 2
    feet, yb = _feet(d, x0, x1, y0, z0, z1)
    hinge_side = d.choice("hinge_side", ("left", "right"))
    control = d.uniform("control_width_fraction", 0.2, 0.32) * w
    sign = 1.0 if hinge_side == "left" else -1.0  # +1: cavity on the left (-x), control section on the right
    x_div = sign * (w / 2 - control)  # centre of the divider between cavity and control section
    frame = shell_panels(x0, x1, yb, y1, z0, z1, t)
    frame.append(box(x_div - t / 2, x_div + t / 2, yb + t, y1 - t, z0 + t, z1))
    cx0, cx1 = sorted((x_div + sign * t / 2, sign * (w / 2 - t)))
    display = box(cx0, cx1, yb + t, y1 - t, z1 - t, z1)
    gap, td = d.uniform("door_gap", 0.005, 0.015), d.uniform("door_thickness", 0.04, 0.08)
    reveal = d.uniform("door_reveal", 0.005, 0.02)
    zf = z1 + gap
    hinge_x = -sign * w / 2
    dx0, dx1 = sorted((hinge_x, x_div))
    door = box(dx0 + (reveal if sign < 0 else 0.0), dx1 - (reveal if sign > 0 else 0.0), yb + reveal, y1 - reveal, zf, zf + td)
    handle = place_handle(draw_handle(d, ("bar", "lip", "block")), door, False, "free_right" if sign > 0 else "free_left")
    upper = math.radians(d.uniform("open_angle_deg", 90.0, 120.0))
    door_link = LinkDesign("door", [Part("door", [door]), Part("handle", handle_boxes(handle))], "hinge",
                           (0.0, -sign, 0.0), (hinge_x, yb, zf), 0.0, round(upper, 6))
    body = LinkDesign("microwave_body", [Part("frame", frame), Part("display_panel", [display]), *feet])
    return ObjectDesign("Microwave", [door_link], body, d.params)


def dishwasher(d: Draws) -> ObjectDesign:
    """A dishwasher: a tall body with a control strip on top and a recessed kick plate below, and a door
    hinged at its bottom edge that opens downward and outward about a horizontal axis."""
    w, h, depth = d.uniform("width", 1.1, 1.4), d.uniform("height", 1.5, 1.9), d.uniform("depth", 1.1, 1.4)
    t = d.uniform("wall", 0.03, 0.05)
    x0, x1, y0, y1, z0, z1 = -w / 2, w / 2, -h / 2, h / 2, -depth / 2, depth / 2
    kick, recess = d.uniform("kick_height", 0.1, 0.2), d.uniform("kick_recess", 0.03, 0.08)
    strip = d.uniform("control_height", 0.12, 0.25)
    gap, td = d.uniform("door_gap", 0.005, 0.015), d.uniform("door_thickness", 0.05, 0.09)
    reveal = d.uniform("door_reveal", 0.005, 0.02)
    yk = y0 + kick
    frame = shell_panels(x0, x1, yk, y1, z0, z1, t)
    frame.append(box(x0 + recess / 2, x1 - recess / 2, y0, yk, z0 + t, z1 - recess))
    zf = z1 + gap
    y_door_top = y1 - strip
    control = box(x0, x1, y_door_top + reveal, y1, zf, zf + min(td, 0.05))
    door = box(x0 + reveal, x1 - reveal, yk, y_door_top, zf, zf + td)
    handle = place_handle(draw_handle(d, ("bar", "lip", "block")), door, True, "top")
    upper = math.radians(d.uniform("open_angle_deg", 80.0, 90.0))
    door_link = LinkDesign("rotation_door", [Part("door", [door]), Part("handle", handle_boxes(handle))], "hinge",
                           (1.0, 0.0, 0.0), (0.0, yk, zf), 0.0, round(upper, 6))
    body = LinkDesign("dishwasher_body", [Part("frame", frame), Part("control_panel", [control])])
    return ObjectDesign("Dishwasher", [door_link], body, d.params)


DESIGNS = {"cabinet": cabinet, "trashcan": trashcan, "microwave": microwave, "dishwasher": dishwasher}
