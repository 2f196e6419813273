"""Simulator-free articulated objects: the PartNet-Mobility format parsed, validated and scaled."""

from flexbench.objects.model import ArticulatedObject, Joint, Link, MeshPart, PhysicsSpec, SimModel

__all__ = ["ArticulatedObject", "Joint", "Link", "MeshPart", "PhysicsSpec", "SimModel"]
