"""Procedural articulated objects written in exactly the PartNet-Mobility folder format.

`generate_object("cabinet", seed=0, index=3, out=DIR)` writes DIR/cabinet_s0_003/ with mobility.urdf, meta.json,
semantics.txt, mobility_v2.json, result.json, bounding_box.json and textured_objs/original-N.obj (+ .mtl), so
the same loader reads generated and real objects. Output is a pure function of (category, seed, index):
numbers are drawn from numpy's PCG64 seeded with all three, written with fixed formatting, JSON keys sorted.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexbench.objects.gen_designs import DESIGNS, Draws, LinkDesign, ObjectDesign
from flexbench.objects.gen_geometry import BOX_FACES

CATEGORIES = tuple(DESIGNS)
FLEX_JOINT_TYPE = {"cabinet": "prismatic", "trashcan": "prismatic", "microwave": "revolute", "dishwasher": "revolute"}
GENERATOR_VERSION = 1
ROOT_RPY = "1.570796326794897 0 -1.570796326794897"  # PartNet-Mobility's root rotation: Y-up data to Z-up base
_CATEGORY_STREAM = {"cabinet": 1, "trashcan": 2, "microwave": 3, "dishwasher": 4}
_COLOURS = {"handle": (0.15, 0.15, 0.17), "drawer": (0.78, 0.66, 0.5), "door": (0.2, 0.2, 0.22)}
_DEFAULT_COLOUR = (0.85, 0.85, 0.83)


class GenerateError(ValueError):
    """Bad generator input or an output folder that is not safe to replace (one line)."""


def object_id(category: str, seed: int, index: int) -> str:
    """The folder name and anno_id of a generated object, e.g. cabinet_s0_003."""
    return f"{category}_s{seed}_{index:03d}"


def design_object(category: str, seed: int, index: int) -> ObjectDesign:
    """The random design of one object (no files): a pure function of its three arguments."""
    if category not in DESIGNS:
        raise GenerateError(f"unknown category {category!r}; expected one of {', '.join(CATEGORIES)}")
    if seed < 0 or index < 0:
        raise GenerateError(f"seed and index must be >= 0 (got seed={seed}, index={index})")
    rng = np.random.default_rng([_CATEGORY_STREAM[category], seed, index])
    return DESIGNS[category](Draws(rng))


def generate_object(category: str, seed: int, index: int, out: Path) -> Path:
    """Write one object folder under `out` (replacing an earlier generated one) and return its path."""
    design = design_object(category, seed, index)
    name = object_id(category, seed, index)
    target = Path(out) / name
    if target.exists() and not _is_generated(target):
        raise GenerateError(f"{target}: exists and is not a flexbench-generated object folder; refusing to replace it")
    tmp = Path(out) / f".{name}.tmp{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    (tmp / "textured_objs").mkdir(parents=True)
    extra = {"category": category, "generator_version": GENERATOR_VERSION, "index": index, "seed": seed}
    for rel, text in _render(design, name, extra).items():
        (tmp / rel).write_text(text, encoding="utf-8", newline="\n")
    if target.exists():
        shutil.rmtree(target)
    os.replace(tmp, target)
    return target


def generate_objects(
    category: str, n: int, seed: int, out: Path, start_index: int = 0, progress: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write objects `start_index` .. `start_index + n - 1` of (category, seed) under `out`."""
    if n < 1:
        raise GenerateError(f"n must be >= 1 (got {n})")
    Path(out).mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(start_index, start_index + n):
        paths.append(generate_object(category, seed, index, out))
        if progress is not None:
            progress(paths[-1])
    return paths


def _is_generated(folder: Path) -> bool:
    try:
        meta = json.loads((folder / "meta.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and isinstance(meta.get("flexbench"), dict)


def _num(x: float) -> str:
    """A URDF number: at most 6 decimals, no trailing zeros, never "-0"."""
    s = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _vec(v) -> str:
    return " ".join(_num(float(x)) for x in v)


def _coord(x: float) -> str:
    s = f"{x:.6f}"
    return "0.000000" if s == "-0.000000" else s


def _render(design: ObjectDesign, name: str, extra: dict) -> dict[str, str]:
    """Every file of the object folder, as {relative path: text}."""
    links: list[LinkDesign] = [*design.moving, design.body]
    body = len(links) - 1
    files: dict[str, str] = {}
    mesh_count, part_id = 0, len(links)
    urdf = ['<?xml version="1.0" ?>', f'<robot name="{name}">', '\t<link name="base"/>']
    mobility, result_parts, semantics = [], [], []
    all_vertices = []
    for k, link in enumerate(links):
        offset = "0 0 0" if link.joint == "static" else _vec(-np.array(link.origin))
        visuals, collisions, parts_json = [], [], []
        for part in link.parts:
            part_id += 1
            objs = []
            for b in part.boxes:
                mesh_count += 1
                stem = f"original-{mesh_count}"
                objs.append(stem)
                vertices = b.vertices()
                all_vertices.append(vertices)
                files[f"textured_objs/{stem}.obj"] = _obj_text(stem, vertices)
                files[f"textured_objs/{stem}.mtl"] = _mtl_text(_COLOURS.get(part.name, _DEFAULT_COLOUR))
                geometry = ["\t\t\t<geometry>", f'\t\t\t\t<mesh filename="textured_objs/{stem}.obj"/>', "\t\t\t</geometry>"]
                visuals += [f'\t\t<visual name="{part.name}-{part_id}">', f'\t\t\t<origin xyz="{offset}"/>', *geometry, "\t\t</visual>"]
                collisions += ["\t\t<collision>", f'\t\t\t<origin xyz="{offset}"/>', *geometry, "\t\t</collision>"]
            parts_json.append({"children": [], "id": part_id, "name": part.name})
            result_parts.append({"id": part_id, "name": part.name, "objs": objs, "text": part.name.replace("_", " ").title()})
        urdf += [f'\t<link name="link_{k}">', *visuals, *collisions, "\t</link>"]
        if link.joint == "static":
            urdf += [f'\t<joint name="joint_{k}" type="fixed">', f'\t\t<origin rpy="{ROOT_RPY}" xyz="0 0 0"/>',
                     f'\t\t<child link="link_{k}"/>', '\t\t<parent link="base"/>', "\t</joint>"]
            joint_data: dict = {}
        else:
            kind = "prismatic" if link.joint == "slider" else "revolute"
            urdf += [f'\t<joint name="joint_{k}" type="{kind}">', f'\t\t<origin xyz="{_vec(link.origin)}"/>',
                     f'\t\t<axis xyz="{_vec(link.axis)}"/>', f'\t\t<child link="link_{k}"/>',
                     f'\t\t<parent link="link_{body}"/>', f'\t\t<limit lower="{_num(link.lower)}" upper="{_num(link.upper)}"/>',
                     "\t</joint>"]
            to_dataset = math.degrees if link.joint == "hinge" else float
            joint_data = {
                "axis": {"direction": [float(a) for a in link.axis], "origin": [float(o) for o in link.origin]},
                "limit": {"a": round(to_dataset(link.lower), 4), "b": round(to_dataset(link.upper), 4), "noLimit": False},
            }
        semantics.append(f"link_{k} {link.joint} {link.label}")
        mobility.append({"id": k, "joint": link.joint, "jointData": joint_data, "name": link.label,
                         "parent": -1 if k == body else body, "parts": parts_json})
    urdf.append("</robot>")
    v = np.concatenate(all_vertices)
    meta = {"anno_id": name, "flexbench": {**extra, "params": design.params, "target_link": "link_0"},
            "model_cat": design.model_cat, "model_id": hashlib.sha1(name.encode()).hexdigest()[:32],
            "original_model_cat": design.model_cat, "time_in_sec": "0", "user_id": "flexbench", "version": "2"}
    bbox = {"max": [round(float(x), 6) for x in v.max(axis=0)], "min": [round(float(x), 6) for x in v.min(axis=0)]}
    result = [{"children": result_parts, "id": 0, "name": design.model_cat.lower(), "text": design.model_cat}]
    files["mobility.urdf"] = "\n".join(urdf) + "\n"
    files["semantics.txt"] = "\n".join(semantics) + "\n"
    files["meta.json"] = json.dumps(meta, sort_keys=True)
    files["bounding_box.json"] = json.dumps(bbox, sort_keys=True)
    files["mobility_v2.json"] = json.dumps(mobility, sort_keys=True)
    files["result.json"] = json.dumps(result, sort_keys=True)
    return files


def _obj_text(stem: str, vertices: np.ndarray) -> str:
    lines = ["# flexbench procedural part (one closed box)", f"mtllib {stem}.mtl", f"o {stem}"]
    lines += [f"v {_coord(x)} {_coord(y)} {_coord(z)}" for x, y, z in vertices]
    lines.append("usemtl material_0")
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in BOX_FACES]
    return "\n".join(lines) + "\n"


def _mtl_text(colour: tuple[float, float, float]) -> str:
    return f"newmtl material_0\nKd {colour[0]} {colour[1]} {colour[2]}\n"
