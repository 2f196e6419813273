"""The procedural generator: 100 objects of each category load cleanly, have sane joints and handles, open
without hitting their body, and are byte-for-byte deterministic; the bundled dataset regenerates exactly."""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from flexbench.cli.main import app
from flexbench.objects.generate import CATEGORIES, FLEX_JOINT_TYPE, GenerateError, generate_object, generate_objects
from flexbench.objects.loader import HANDLE_POINTS, handle_parts, load_object
from flexbench.objects.model import ArticulatedObject, joint_motion

REPO = Path(__file__).resolve().parents[1]
SEEDS, PER_SEED = range(10), 10  # 100 objects per category
TARGET_LABEL = {"cabinet": "drawer", "trashcan": "drawer", "microwave": "door", "dishwasher": "rotation_door"}
BODY_LABEL = {"cabinet": "furniture_body", "trashcan": "trashcan_body", "microwave": "microwave_body", "dishwasher": "dishwasher_body"}
MODEL_CAT = {"cabinet": "StorageFurniture", "trashcan": "TrashCan", "microwave": "Microwave", "dishwasher": "Dishwasher"}
OPEN_DEG = {"microwave": (90.0, 120.0), "dishwasher": (80.0, 90.0)}
PENETRATION_TOL = 1e-6  # m


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> dict[str, list[ArticulatedObject]]:
    root = tmp_path_factory.mktemp("generated")
    out = {}
    for category in CATEGORIES:
        paths = [p for seed in SEEDS for p in generate_objects(category, PER_SEED, seed, root)]
        out[category] = [load_object(p, target_link="link_0") for p in paths]
    return out


def file_hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def body_frame(obj: ArticulatedObject) -> np.ndarray:
    return obj.link_transform(obj.target.parent)


@pytest.mark.parametrize("category", CATEGORIES)
def test_objects_load_with_the_category_joint_and_labels(generated, category):
    objs = generated[category]
    assert len(objs) == len(SEEDS) * PER_SEED
    for obj in objs:
        assert obj.warnings == [], (obj.folder, obj.warnings)
        assert obj.category == MODEL_CAT[category]
        assert obj.joint_type == FLEX_JOINT_TYPE[category]
        assert {j.flex_type for j in obj.joints if j.movable} == {FLEX_JOINT_TYPE[category]}
        assert obj.links[obj.target_link].semantic_label == TARGET_LABEL[category]
        assert obj.links[obj.target.parent].semantic_label == BODY_LABEL[category]
        root = [j for j in obj.joints if j.parent == obj.base_link]
        assert len(root) == 1 and root[0].type == "fixed"
        assert np.allclose(root[0].origin[:3, :3], [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], atol=1e-12)


@pytest.mark.parametrize("category", CATEGORIES)
def test_joint_limits_are_sane(generated, category):
    for obj in generated[category]:
        lower, upper = obj.joint_range
        assert lower == 0.0
        if category in OPEN_DEG:
            lo, hi = OPEN_DEG[category]
            assert lo - 1e-4 <= math.degrees(upper) <= hi + 1e-4, (obj.folder, math.degrees(upper))
        else:
            link = obj.links[obj.target_link]
            handles = {id(p) for _, p in handle_parts(obj)}
            body = np.concatenate([p.vertices for p in link.visuals if id(p) not in handles])
            extent = float(np.ptp(body @ obj.target.axis))  # tray depth plus the front plate
            assert 0.5 <= upper / extent <= 0.9, (obj.folder, upper, extent)


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_mesh_is_a_closed_outward_solid(generated, category):
    for obj in generated[category][:: len(SEEDS)]:
        for name, link in obj.links.items():
            if name == obj.base_link:
                continue
            assert len(link.visuals) == len(link.collisions) > 0
            for part in link.visuals:
                assert not part.coplanar
                edges = {(int(a), int(b)) for f in part.faces for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
                assert len(edges) == 3 * len(part.faces), part.path  # no directed edge repeats
                assert all((b, a) in edges for a, b in edges), part.path  # every edge shared by two faces
                tri = part.vertices[part.faces]
                volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
                assert volume > 1e-9, part.path  # outward winding encloses a positive volume


@pytest.mark.parametrize("category", CATEGORIES)
def test_handles_are_on_the_front_and_a_pull_opens(generated, category):
    for obj in generated[category]:
        parts = handle_parts(obj)
        assert parts, obj.folder
        T_target = obj.link_transform(obj.target_link)
        hv = np.concatenate([p.vertices for _, p in parts])
        pts = obj.handle_points
        assert len(pts) == HANDLE_POINTS  # every sampled handle point passed the loader's opening test
        assert (pts >= hv.min(axis=0) - 1e-9).all() and (pts <= hv.max(axis=0) + 1e-9).all()  # on the handle meshes
        p_base = pts @ T_target[:3, :3].T + T_target[:3, 3]
        pull = T_target[:3, :3] @ obj.handle_normal
        assert pull @ np.array([-1.0, 0.0, 0.0]) > 0.9, (obj.folder, pull)  # fronts face base -x
        T_body = body_frame(obj)
        body = np.concatenate([p.vertices for p in obj.links[obj.target.parent].collisions]) @ T_body[:3, :3].T + T_body[:3, 3]
        assert p_base[:, 0].max() <= body[:, 0].min() + 1e-9, obj.folder  # handles stand proud of the body
        axis, point = obj.axis_in_base()
        if obj.joint_type == "prismatic":
            assert pull @ axis > 0.99
        else:
            torque = np.cross(p_base - point, pull) @ axis
            assert (torque > 0).all(), obj.folder


def _penetrating_pairs(static_lo, static_hi, moving_lo, moving_hi, pose: np.ndarray) -> int:
    """Pairs (static AABB, moving box posed by `pose`) overlapping by more than PENETRATION_TOL (separating axes)."""
    cs, hs = (static_lo + static_hi) / 2, (static_hi - static_lo) / 2
    R = pose[:3, :3]
    cm = ((moving_lo + moving_hi) / 2) @ R.T + pose[:3, 3]
    hm = (moving_hi - moving_lo) / 2
    axes = np.concatenate([np.eye(3), R.T, np.cross(np.eye(3)[:, None, :], R.T[None, :, :]).reshape(9, 3)])
    norm = np.linalg.norm(axes, axis=1)
    keep = norm > 1e-9
    axes = axes[keep] / norm[keep, None]
    ra = hs @ np.abs(axes).T  # (S, A)
    rb = hm @ np.abs(axes @ R).T  # (M, A)
    d = np.abs((cm[None, :, :] - cs[:, None, :]) @ axes.T)  # (S, M, A)
    separated = (d >= ra[:, None, :] + rb[None, :, :] - PENETRATION_TOL).any(axis=2)
    return int((~separated).sum())


@pytest.mark.parametrize("category", CATEGORIES)
def test_the_moving_part_clears_the_body_over_its_whole_range(generated, category):
    for obj in generated[category]:
        model = obj.sim_model()
        T_body_inv = np.linalg.inv(body_frame(obj))
        static = [h @ T_body_inv[:3, :3].T + T_body_inv[:3, 3] for h in model.static_hulls]
        s_lo, s_hi = np.array([h.min(axis=0) for h in static]), np.array([h.max(axis=0) for h in static])
        m_lo, m_hi = np.array([h.min(axis=0) for h in model.moving_hulls]), np.array([h.max(axis=0) for h in model.moving_hulls])
        origin = T_body_inv @ model.joint_frame
        for q in np.linspace(model.lower, model.upper, 9):
            pose = origin @ joint_motion(obj.target, q)
            assert _penetrating_pairs(s_lo, s_hi, m_lo, m_hi, pose) == 0, (obj.folder, q)
        pushed_in = origin @ joint_motion(obj.target, model.lower - 0.1 * (model.upper - model.lower))
        assert _penetrating_pairs(s_lo, s_hi, m_lo, m_hi, pushed_in) > 0, obj.folder  # the check can see a collision


def test_same_seed_gives_identical_bytes_and_indices_are_independent(tmp_path):
    for category in CATEGORIES:
        a = generate_objects(category, 4, 3, tmp_path / "a")
        b = generate_objects(category, 2, 3, tmp_path / "b", start_index=2)
        again = generate_objects(category, 4, 3, tmp_path / "a")  # regenerating in place replaces cleanly
        assert [p.name for p in a[2:]] == [p.name for p in b] == [f"{category}_s3_002", f"{category}_s3_003"]
        for pa, pb in zip(a[2:], b):
            assert file_hashes(pa) == file_hashes(pb)
        assert all(file_hashes(p) for p in again)


def test_different_seeds_and_indices_differ(tmp_path):
    for category in CATEGORIES:
        urdfs = [(generate_object(category, s, i, tmp_path) / "mobility.urdf").read_text().split("\n", 2)[2] for s, i in ((0, 0), (1, 0), (0, 1))]
        assert len(set(urdfs)) == 3, category


def test_meta_records_the_generator_inputs(tmp_path):
    meta = json.loads((generate_object("microwave", 5, 7, tmp_path) / "meta.json").read_text())
    assert meta["anno_id"] == "microwave_s5_007" and meta["model_cat"] == "Microwave"
    assert meta["flexbench"]["seed"] == 5 and meta["flexbench"]["index"] == 7
    assert meta["flexbench"]["params"]["hinge_side"] in ("left", "right")
    assert meta["flexbench"]["target_link"] == "link_0"


def test_bad_input_and_foreign_folders_are_refused(tmp_path):
    with pytest.raises(GenerateError, match="unknown category 'oven'"):
        generate_object("oven", 0, 0, tmp_path)
    with pytest.raises(GenerateError, match="seed and index must be >= 0"):
        generate_object("cabinet", -1, 0, tmp_path)
    foreign = tmp_path / "cabinet_s0_000"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(GenerateError, match="not a flexbench-generated object folder"):
        generate_object("cabinet", 0, 0, tmp_path)
    assert (foreign / "notes.txt").read_text() == "mine"


def test_cli_generate_exit_codes(tmp_path):
    runner = CliRunner()
    ok = runner.invoke(app, ["objects", "generate", "--category", "dishwasher", "--n", "2", "--seed", "4", "--out", str(tmp_path)])
    assert ok.exit_code == 0, ok.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dishwasher_s4_000", "dishwasher_s4_001"]
    assert runner.invoke(app, ["objects", "generate", "--category", "oven", "--out", str(tmp_path)]).exit_code == 2
    assert runner.invoke(app, ["objects", "generate", "--category", "cabinet", "--n", "0", "--out", str(tmp_path)]).exit_code == 2
    (tmp_path / "cabinet_s0_000").mkdir()
    refused = runner.invoke(app, ["objects", "generate", "--category", "cabinet", "--out", str(tmp_path)])
    assert refused.exit_code == 2 and "refusing to replace" in refused.output


def test_bundled_default_dataset_regenerates_byte_for_byte(tmp_path):
    env = {**os.environ, "FLEXBENCH": str(Path(sys.executable).parent / "flexbench")}
    subprocess.run(["bash", str(REPO / "datasets" / "generate_default.sh"), str(tmp_path)], check=True, env=env, capture_output=True)
    assert file_hashes(tmp_path) == file_hashes(REPO / "datasets" / "default")
