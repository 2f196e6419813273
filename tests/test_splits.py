"""Split manifests: the bundled ones resolve and load; bad manifests fail with one line naming file and field."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from flexbench.objects.splits import DEFAULT_MANIFEST, SplitError, datasets_dir, load_split, load_split_objects, resolve_manifest

REPO = Path(__file__).resolve().parents[1]
PAPER_TEST_IDS = {"7310", "7167", "7263", "7128", "12606", "12092", "12558", "103013", "12231", "102996", "44853", "45132", "45162"}
JOINT_OF = {"cabinet": "prismatic", "trashcan": "prismatic", "microwave": "revolute", "dishwasher": "revolute"}
SCALE_OF = {"cabinet": 0.4, "trashcan": 0.4, "microwave": 0.3, "dishwasher": 0.3}


def test_default_manifest_is_the_bundled_one():
    assert DEFAULT_MANIFEST == REPO / "datasets" / "default.yaml"
    assert resolve_manifest("default") == DEFAULT_MANIFEST
    assert resolve_manifest("partnet_mobility_flex") == REPO / "datasets" / "partnet_mobility_flex.yaml"


def test_default_splits_have_the_paper_shape_and_match_the_folders():
    train, test = load_split(split="train"), load_split()
    assert Counter(e.category for e in train) == {"cabinet": 1, "microwave": 1, "dishwasher": 1}
    assert Counter(e.category for e in test) == {"cabinet": 3, "trashcan": 3, "microwave": 4, "dishwasher": 3}
    assert not {e.id for e in train} & {e.id for e in test}
    for e in train + test:
        assert e.path == REPO / "datasets" / "default" / e.id and e.path.is_dir()
        assert e.joint_type == JOINT_OF[e.category] and e.scale == SCALE_OF[e.category]
        meta = json.loads((e.path / "meta.json").read_text())
        assert meta["flexbench"]["category"] == e.category and meta["flexbench"]["target_link"] == e.link


def test_every_bundled_folder_is_in_a_split():
    listed = {e.id for s in ("train", "test") for e in load_split(split=s)}
    assert listed == {p.name for p in (REPO / "datasets" / "default").iterdir() if p.is_dir()}


def test_load_split_objects_applies_each_entry():
    entries = load_split(split="train")
    objs = load_split_objects(split="train")
    for e, obj in zip(entries, objs, strict=True):
        assert obj.name == e.id and obj.scale == e.scale and obj.joint_type == e.joint_type and obj.target_link == e.link


def test_partnet_manifest_holds_the_paper_ids_and_needs_a_root(tmp_path):
    with pytest.raises(SplitError, match=r"partnet_mobility_flex\.yaml: 'root' is null .*--partnet-root"):
        load_split("partnet_mobility_flex")
    for split in ("train", "test"):
        for object_id in ("7265", "11700", "45841") if split == "train" else PAPER_TEST_IDS:
            (tmp_path / object_id).mkdir()
    test = load_split("partnet_mobility_flex", "test", partnet_root=tmp_path)
    assert {e.id for e in test} == PAPER_TEST_IDS
    assert all(e.path == tmp_path / e.id and e.joint_type == JOINT_OF[e.category] and e.scale == SCALE_OF[e.category] for e in test)
    assert {e.id for e in load_split("partnet_mobility_flex", "train", partnet_root=tmp_path)} == {"7265", "11700", "45841"}


def test_missing_folders_and_splits_are_named(tmp_path):
    (tmp_path / "7310").mkdir()
    with pytest.raises(SplitError, match=r"split 'test': 12 object folder\(s\) missing: .*44853"):
        load_split("partnet_mobility_flex", partnet_root=tmp_path)
    with pytest.raises(SplitError, match=r"default\.yaml: no split 'val' under 'splits'; available: train, test"):
        load_split(split="val")
    with pytest.raises(SplitError, match=r"nowhere\.yaml: manifest not found"):
        load_split(tmp_path / "nowhere.yaml")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("name: x\nroot: .\nsplits: {test: [{id: a, category: c}]}\n", r"splits\.test\[0\]: missing 'joint_type'"),
        ("name: x\nroot: .\nsplits: {test: [{id: a, category: c, joint_type: screw}]}\n", r"splits\.test\[0\]: 'joint_type' is 'screw'"),
        ("name: x\nroot: .\nsplits: {test: [{id: a, category: c, joint_type: revolute, scale: -1}]}\n", r"'scale' is -1; expected a positive number"),
        ("name: x\nroot: .\nsplits: {test: [{id: a, category: c, joint_type: revolute, sclae: 1}]}\n", r"unknown key\(s\) \['sclae'\]"),
        ("name: x\nroot: .\nsplits: {test: [{id: ../a, category: c, joint_type: revolute}]}\n", r"'id' '\.\./a' must be a plain folder name"),
        ("name: x\nroot: .\nsplits: {test: []}\n", r"splits\.test must be a non-empty list"),
        ("name: x\nsplits: {test: [{id: a}]}\n", r"missing top-level key 'root'"),
        ("- just a list\n", r"expected a mapping with keys name, root, splits"),
        ("name: x\nroot: [\n", r"bad\.yaml:\d+: not valid YAML"),
    ],
)
def test_bad_manifests_fail_with_the_file_and_field(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    (tmp_path / "a").mkdir()
    with pytest.raises(SplitError, match=message) as info:
        load_split(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_datasets_env_override(tmp_path, monkeypatch):
    (tmp_path / "objs" / "thing").mkdir(parents=True)
    (tmp_path / "mine.yaml").write_text("name: mine\nroot: objs\nsplits: {test: [{id: thing, category: cabinet, joint_type: prismatic}]}\n")
    monkeypatch.setenv("FLEXBENCH_DATASETS", str(tmp_path))
    assert datasets_dir() == tmp_path
    [entry] = load_split("mine")
    assert entry.path == tmp_path / "objs" / "thing" and entry.scale is None and entry.link is None
