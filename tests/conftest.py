"""Shared fixtures: a writer of a minimal valid PartNet-Mobility object folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

# A cabinet body with one drawer, in PartNet's habits: Y-up meshes under the root rotation, drawer along +z.
MINIMAL_URDF = """<?xml version="1.0" ?>
<robot name="minimal">
  <link name="base"/>
  <link name="link_0">
    <visual name="drawer-1"><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/drawer.obj"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/drawer.obj"/></geometry></collision>
  </link>
  <joint name="joint_0" type="prismatic">
    <origin xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <child link="link_0"/>
    <parent link="link_1"/>
    <limit lower="0" upper="0.4"/>
  </joint>
  <link name="link_1">
    <visual name="body-2"><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/body.obj"/></geometry></visual>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/body.obj"/></geometry></collision>
  </link>
  <joint name="joint_1" type="fixed">
    <origin rpy="1.570796326794897 0 -1.570796326794897" xyz="0 0 0"/>
    <child link="link_1"/>
    <parent link="base"/>
  </joint>
</robot>
"""


def box_obj(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> str:
    """An OBJ box (8 vertices, 6 quads) between two corners."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    quads = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    return "".join(f"v {x} {y} {z}\n" for x, y, z in corners) + "".join(f"f {a} {b} {c} {d}\n" for a, b, c, d in quads)


def write_minimal_object(folder: Path) -> Path:
    """Write the minimal valid object (body + drawer) into `folder` and return it."""
    (folder / "textured_objs").mkdir(parents=True)
    (folder / "mobility.urdf").write_text(MINIMAL_URDF)
    (folder / "meta.json").write_text(json.dumps({"model_cat": "StorageFurniture", "anno_id": "1"}))
    (folder / "semantics.txt").write_text("link_0 slider drawer\nlink_1 static cabinet_body\n")
    (folder / "textured_objs" / "body.obj").write_text(box_obj((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)))
    (folder / "textured_objs" / "drawer.obj").write_text(box_obj((-0.4, -0.4, -0.4), (0.4, 0.0, 0.5)))
    return folder


@pytest.fixture
def minimal_object(tmp_path: Path) -> Path:
    return write_minimal_object(tmp_path / "obj")
