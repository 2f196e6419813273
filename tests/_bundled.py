"""The bundled split's objects by id, loaded as the split entry says (target link, joint type, scale, category)."""

from __future__ import annotations

from flexbench.objects.loader import load_object
from flexbench.objects.model import ArticulatedObject
from flexbench.objects.splits import load_split


def bundled(object_id: str, split: str = "test") -> ArticulatedObject:
    entry = next(e for e in load_split("default", split) if e.id == object_id)
    return load_object(entry.path, target_link=entry.link, joint_type=entry.joint_type, scale=entry.scale,
                       category=entry.category)
