"""Split manifests: which object folders form a dataset's train and test splits, with each one's FLEX settings.

A manifest is YAML: `{name, root, description?, splits: {split: [{id, category, joint_type, scale?, link?}]}}`.
`root` is the folder holding `<id>/` object folders, relative to the manifest file; `root: null` means the
objects are not bundled (real PartNet-Mobility) and `partnet_root` must be given. Bundled manifests live in
`datasets/` at the repository root, or in $FLEXBENCH_DATASETS when set.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from flexbench.objects.loader import load_object
from flexbench.objects.model import ArticulatedObject, FlexJointType, PhysicsSpec


def datasets_dir() -> Path:
    """The folder of bundled manifests: $FLEXBENCH_DATASETS, else `datasets/` next to the package."""
    override = os.environ.get("FLEXBENCH_DATASETS")
    return Path(override) if override else Path(__file__).resolve().parents[2] / "datasets"


DEFAULT_MANIFEST = datasets_dir() / "default.yaml"
JOINT_TYPES = ("prismatic", "revolute")
_ENTRY_KEYS = {"id", "category", "joint_type", "scale", "link"}
_TOP_KEYS = {"name", "root", "description", "splits"}


class SplitError(ValueError):
    """A bad manifest or a split that cannot be resolved, as one line naming the file and the field."""


@dataclass(frozen=True)
class ObjectEntry:
    """One object of a split: its folder and the settings the loader gets (None: the loader's default)."""

    id: str
    path: Path
    category: str
    joint_type: FlexJointType
    scale: float | None
    link: str | None


def resolve_manifest(manifest: Path | str) -> Path:
    """A manifest path as given, or a bundled manifest's name ("default", "partnet_mobility_flex")."""
    path = Path(manifest)
    if path.exists() or path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        return path
    return datasets_dir() / f"{path}.yaml"


def load_split(
    manifest: Path | str = DEFAULT_MANIFEST, split: str = "test", partnet_root: Path | None = None,
) -> list[ObjectEntry]:
    """The entries of one split, their folders resolved and checked to exist.

    `partnet_root`, when given, replaces the manifest's root (required when the root is null)."""
    path = resolve_manifest(manifest)
    data = _read_yaml(path)
    splits = data["splits"]
    if split not in splits:
        raise SplitError(f"{path}: no split {split!r} under 'splits'; available: {', '.join(map(str, splits))}")
    if partnet_root is not None:
        root = Path(partnet_root)
    elif data["root"] is None:
        raise SplitError(f"{path}: 'root' is null (objects not bundled); pass --partnet-root DIR holding the <id>/ folders")
    else:
        root = path.parent / data["root"]
    if not root.is_dir():
        raise SplitError(f"{path}: object root {root} is not a directory")
    entries = [_entry(path, split, i, raw, root) for i, raw in enumerate(splits[split])]
    missing = [e for e in entries if not e.path.is_dir()]
    if missing:
        shown = ", ".join(str(e.path) for e in missing[:3]) + (f" and {len(missing) - 3} more" if len(missing) > 3 else "")
        raise SplitError(f"{path}: split {split!r}: {len(missing)} object folder(s) missing: {shown}")
    return entries


def load_split_objects(
    manifest: Path | str = DEFAULT_MANIFEST, split: str = "test", partnet_root: Path | None = None,
    physics: PhysicsSpec | None = None,
) -> list[ArticulatedObject]:
    """Load every object of a split with its entry's target link, joint type and scale."""
    return [
        load_object(e.path, target_link=e.link, joint_type=e.joint_type, scale=e.scale, physics=physics, category=e.category)
        for e in load_split(manifest, split, partnet_root)
    ]


def select_split_objects(manifest: Path | str, split: str,
                         ids: list[str]) -> list[tuple[ObjectEntry, ArticulatedObject]]:
    """The entries of a split named in `ids` (all when empty), each with its loaded object; an id the split does
    not hold is a SplitError naming it."""
    entries = load_split(manifest, split)
    unknown = sorted(set(ids) - {e.id for e in entries})
    if unknown:
        raise SplitError(f"--objects: {', '.join(unknown)} not in split {split!r}")
    return [(e, load_object(e.path, target_link=e.link, joint_type=e.joint_type, scale=e.scale, category=e.category))
            for e in entries if not ids or e.id in ids]


def _read_yaml(path: Path) -> dict:
    """Parse and check the manifest's top level: a mapping with name, root and a mapping of split lists."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SplitError(f"{path}: manifest not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SplitError(f"{path}: cannot read manifest ({e})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        raise SplitError(f"{path}{where}: not valid YAML ({getattr(e, 'problem', None) or e})") from None
    if not isinstance(data, dict):
        raise SplitError(f"{path}: expected a mapping with keys name, root, splits; got {type(data).__name__}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise SplitError(f"{path}: unknown top-level key(s) {sorted(map(str, unknown))}; expected {sorted(_TOP_KEYS)}")
    for key in ("name", "root", "splits"):
        if key not in data:
            raise SplitError(f"{path}: missing top-level key {key!r}")
    if not isinstance(data["name"], str):
        raise SplitError(f"{path}: 'name' must be a string")
    if data["root"] is not None and not isinstance(data["root"], str):
        raise SplitError(f"{path}: 'root' must be a folder path relative to the manifest, or null")
    splits = data["splits"]
    if not isinstance(splits, dict) or not splits:
        raise SplitError(f"{path}: 'splits' must be a non-empty mapping of split name -> list of objects")
    for name, items in splits.items():
        if not isinstance(items, list) or not items:
            raise SplitError(f"{path}: splits.{name} must be a non-empty list of objects")
    return data


def _entry(path: Path, split: str, i: int, raw: object, root: Path) -> ObjectEntry:
    """Check one split entry; errors name the file, the split, the entry index and the field."""
    where = f"{path}: splits.{split}[{i}]"
    if not isinstance(raw, dict):
        raise SplitError(f"{where}: expected a mapping with id, category, joint_type; got {type(raw).__name__}")
    unknown = set(raw) - _ENTRY_KEYS
    if unknown:
        raise SplitError(f"{where}: unknown key(s) {sorted(map(str, unknown))}; expected {sorted(_ENTRY_KEYS)}")
    for key in ("id", "category", "joint_type"):
        if key not in raw:
            raise SplitError(f"{where}: missing {key!r}")
    object_id = raw["id"]
    if isinstance(object_id, bool) or not isinstance(object_id, (str, int)) or not str(object_id).strip():
        raise SplitError(f"{where}: 'id' must be a folder name (string or integer)")
    object_id = str(object_id)
    if Path(object_id).name != object_id or object_id in (".", ".."):
        raise SplitError(f"{where}: 'id' {object_id!r} must be a plain folder name, not a path")
    if not isinstance(raw["category"], str):
        raise SplitError(f"{where}: 'category' must be a string")
    if raw["joint_type"] not in JOINT_TYPES:
        raise SplitError(f"{where}: 'joint_type' is {raw['joint_type']!r}; expected one of {', '.join(JOINT_TYPES)}")
    scale = raw.get("scale")
    if scale is not None and (isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0):
        raise SplitError(f"{where}: 'scale' is {scale!r}; expected a positive number")
    link = raw.get("link")
    if link is not None and not isinstance(link, str):
        raise SplitError(f"{where}: 'link' must be a link name such as link_0")
    return ObjectEntry(object_id, root / object_id, raw["category"], raw["joint_type"],
                       None if scale is None else float(scale), link)
