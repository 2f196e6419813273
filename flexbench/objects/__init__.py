"""Simulator-free articulated objects: the PartNet-Mobility format parsed, validated and scaled."""

from flexbench.objects.loader import DEFAULT_SCALE, FLEX_LABELS, load_object
from flexbench.objects.mesh import ObjectError
from flexbench.objects.model import ArticulatedObject, Joint, Link, MeshPart, PhysicsSpec, SimModel

__all__ = [
    "DEFAULT_SCALE",
    "FLEX_LABELS",
    "ArticulatedObject",
    "Joint",
    "Link",
    "MeshPart",
    "ObjectError",
    "PhysicsSpec",
    "SimModel",
    "load_object",
]
