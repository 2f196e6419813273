"""Physics profiles: named, versioned conditions under which a policy is trained and evaluated.

- `matched` (v1): every backend gets the same physics from the object's PhysicsSpec (the control condition).
- `randomized` (v1): per episode, moving-part mass, joint damping, Coulomb joint friction, handle point offset,
  state noise as an estimated axis would have (axis tilt and hinge offset), force actuation noise and a one-step
  latency, drawn from the ranges of `datasets/profiles/randomized_v1.yaml` (each with its source). The draws come
  from a numpy Generator seeded in this simulator-free core, so every backend sees the same draws for one seed;
  the physics reaches the simulator through `Backend.set_physics`.
- `native` (v1): each simulator loads the object with its own URDF loader and defaults (the scene's "native"
  build mode); only the scale, target joint, control step and force application are kept equal.

A profile id is `NAME_vVERSION` (what run cards store); a bare name means its newest version.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexbench.backends.scene import PhysicsReport, SceneSpec
from flexbench.envs.frames import unit
from flexbench.geometry import cross
from flexbench.objects.model import ArticulatedObject, PhysicsSpec

PROFILE_NAMES = ("matched", "randomized", "native")
PARAMETERS = ("moving_mass", "damping", "joint_friction", "handle_offset", "axis_tilt", "axis_offset", "force_noise",
              "latency_steps")
PER_JOINT = ("damping", "joint_friction")  # ranges given per joint type (their units differ)
PROFILE_STREAM = 0x9E3779B9  # mixed into the env seed: profile draws never shift the env's own random stream
MATCHED = PhysicsSpec()  # what a strength of 0 draws: the matched physics, no noise, no latency
REFERENCE = {("moving_mass", "prismatic"): MATCHED.movable_link_mass, ("moving_mass", "revolute"): MATCHED.movable_link_mass,
             ("damping", "prismatic"): MATCHED.prismatic_damping, ("damping", "revolute"): MATCHED.revolute_damping,
             ("joint_friction", "prismatic"): MATCHED.joint_friction, ("joint_friction", "revolute"): MATCHED.joint_friction}


class ProfileError(ValueError):
    """An unknown profile or a profile file that does not follow the format, as one line naming file and field."""


@dataclass(frozen=True)
class Range:
    """One parameter's per-episode distribution: uniform in [low, high] (floats) or over {low..high} (integers)."""

    kind: str
    low: float
    high: float
    unit: str = ""


@dataclass(frozen=True)
class Profile:
    name: str
    version: int
    ranges: dict[str, dict[str, Range]] = field(default_factory=dict)  # parameter -> joint type -> range
    source: str = ""  # the file the ranges were read from

    @property
    def id(self) -> str:
        return f"{self.name}_v{self.version}"

    @property
    def randomized(self) -> bool:
        return bool(self.ranges)

    def range(self, parameter: str, joint: str) -> Range:
        return self.ranges[parameter][joint]


def profiles_dir() -> Path:
    """Where versioned profile files live: `profiles/` in the bundled datasets folder."""
    from flexbench.objects.splits import datasets_dir

    return datasets_dir() / "profiles"


def load_profile(name: str) -> Profile:
    """The profile a name (`randomized`, newest version) or an id (`randomized_v1`) means."""
    base, _, version = name.partition("_v")
    if base not in PROFILE_NAMES or (version and not version.isdigit()):
        raise ProfileError(f"profile {name!r}: expected one of {', '.join(PROFILE_NAMES)} (optionally _vN)")
    if base != "randomized":
        if version not in ("", "1"):
            raise ProfileError(f"profile {name!r}: {base} has only version 1")
        return Profile(base, 1)
    versions = {int(m.group(1)): f for f in profiles_dir().glob("randomized_v*.yaml")
                if (m := re.fullmatch(r"randomized_v(\d+)", f.stem))}
    chosen = [versions[v] for v in sorted(versions) if not version or v == int(version)]
    if not chosen:
        raise ProfileError(f"profile {name!r}: no file {profiles_dir()}/randomized_v{version or 'N'}.yaml")
    return read_profile_file(chosen[-1])


def read_profile_file(path: Path) -> Profile:
    """Parse and check a profile YAML; ProfileError names the file and the field."""
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ProfileError(f"{path}: cannot read ({type(exc).__name__})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("parameters"), dict):
        raise ProfileError(f"{path}: field 'parameters': expected a mapping")
    version = doc.get("version")
    if not isinstance(version, int) or f"{doc.get('name')}_v{version}" != Path(path).stem:
        raise ProfileError(f"{path}: fields 'name'/'version': expected to match the file name {Path(path).stem!r}")
    params = doc["parameters"]
    missing = [p for p in PARAMETERS if p not in params]
    if missing:
        raise ProfileError(f"{path}: field 'parameters': missing {', '.join(missing)}")
    ranges = {p: _joint_ranges(path, p, params[p]) for p in PARAMETERS}
    return Profile(str(doc["name"]), version, ranges, str(path))


def _joint_ranges(path: Path, parameter: str, spec: Any) -> dict[str, Range]:
    """A parameter's range per joint type (the same one for both unless the parameter gives one each)."""
    if not isinstance(spec, dict) or spec.get("kind") not in ("uniform", "integers") or not spec.get("source"):
        raise ProfileError(f"{path}: field 'parameters.{parameter}': expected kind uniform|integers and a source")
    per_joint = {j: spec.get(j) for j in ("prismatic", "revolute")} if parameter in PER_JOINT else {j: spec for j in
                                                                                                     ("prismatic", "revolute")}
    out = {}
    for joint, r in per_joint.items():
        where = f"parameters.{parameter}" + (f".{joint}" if parameter in PER_JOINT else "")
        try:
            low, high = float(r["low"]), float(r["high"])
        except (TypeError, KeyError, ValueError):
            raise ProfileError(f"{path}: field {where!r}: expected numbers low and high") from None
        if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
            raise ProfileError(f"{path}: field {where!r}: expected 0 <= low <= high, got ({low}, {high})")
        out[joint] = Range(spec["kind"], low, high, str(r.get("unit", "")))
    return out


class EpisodePhysics:
    """A profile applied to the N slots of a force-space env: per-episode draws at reset (physics through
    `backend.set_physics`, the force point's offset, the state's axis error) and, every step, the force's latency
    and actuation noise. Under `matched` and `native` every call leaves the env untouched. `strength` in [0, 1]
    (a training curriculum's knob) moves every draw from the matched value (0) to the profile's full draw (1)."""

    def __init__(self, profile: Profile, joint: str, num_slots: int, max_force: float, seed: int = 0) -> None:
        self.profile, self.joint, self.max_force = profile, joint, max_force
        self.rng = np.random.default_rng([seed, PROFILE_STREAM])
        self.noise_std = np.zeros((num_slots, 1))
        self.latent = np.zeros(num_slots, dtype=bool)
        self.pending = np.zeros((num_slots, 3))  # forces commanded last step, applied now by latent slots
        self._commanded = np.zeros((num_slots, 3))
        self._noise = np.zeros((num_slots, 3))
        self.last_draws: dict[str, np.ndarray] = {}
        self.strength = 1.0

    def scene(self, objects: list[ArticulatedObject], poses: np.ndarray) -> SceneSpec:
        """The scene the profile builds: the simulators' own URDF loading under `native`, the reduced scene else."""
        spec = SceneSpec.reduced(objects, poses)
        return dataclasses.replace(spec, mode="native") if self.profile.name == "native" else spec

    def reseed(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, PROFILE_STREAM])

    def draw(self, n: int) -> dict[str, np.ndarray]:
        """n episodes' parameters, in a fixed order (the same draws for one seed on every backend)."""
        out = {}
        for p in PARAMETERS:
            r = self.profile.range(p, self.joint)
            if r.kind == "integers":
                out[p] = self.rng.integers(int(r.low), int(r.high) + 1, n)
                if self.strength < 1.0:  # each episode keeps its draw with probability `strength`, else 0
                    out[p] *= self.rng.random(n) < self.strength
            else:
                out[p] = self.rng.uniform(r.low, r.high, n)
                if self.strength < 1.0:
                    ref = REFERENCE.get((p, self.joint), 0.0)
                    out[p] = ref + self.strength * (out[p] - ref)
        return out

    def begin(self, slots: np.ndarray, instances: np.ndarray, backend: Any, p_local: np.ndarray, h: np.ndarray,
              c: np.ndarray) -> None:
        """New episodes in `slots` (on `instances`): set their physics; offset p_local, tilt h and shift c in place."""
        if not self.profile.randomized:
            return
        n = len(slots)
        d = self.last_draws = self.draw(n)
        set_drawn_physics(backend, instances, d)
        p_local[slots] += random_unit_vectors(self.rng, n) * d["handle_offset"][:, None]
        axis = h[slots]
        side = unit_perpendicular(axis, random_unit_vectors(self.rng, n))
        tilt = np.radians(d["axis_tilt"])[:, None]
        h[slots] = np.cos(tilt) * axis + np.sin(tilt) * side
        c[slots] += unit_perpendicular(axis, random_unit_vectors(self.rng, n)) * d["axis_offset"][:, None]
        self.start_actuation(slots, d)

    def start_actuation(self, slots: np.ndarray, draws: dict[str, np.ndarray]) -> None:
        """Episodes in `slots` act with `draws`' force noise and latency from now on (nothing commanded yet)."""
        self.noise_std[slots, 0] = draws["force_noise"] * self.max_force
        self.latent[slots] = draws["latency_steps"] > 0
        self.pending[slots] = 0.0

    def actuate(self, force: np.ndarray, running: np.ndarray) -> bool:
        """Turn commanded world forces (N, 3) into applied ones in place (latency, then noise, none on slots that
        are not running); True when forces changed, and the caller clips them to the force limit again."""
        if not self.profile.randomized:
            return False
        self._commanded[:] = force
        np.copyto(force, self.pending, where=self.latent[:, None])
        self.pending[:] = self._commanded
        self.rng.standard_normal(out=self._noise)
        self._noise *= self.noise_std
        self._noise *= running[:, None]
        force += self._noise
        return True


def set_drawn_physics(backend: Any, instances: np.ndarray, draws: dict[str, np.ndarray]) -> None:
    """Give `instances` the moving mass, damping and joint friction of `draws` (one row each) through set_physics."""
    backend.set_physics(instances, moving_mass=draws["moving_mass"], damping=draws["damping"],
                        joint_friction=draws["joint_friction"])


def random_unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """n directions uniform on the sphere."""
    return unit(rng.standard_normal((n, 3)))


def unit_perpendicular(axis: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit vectors perpendicular to unit `axis` rows, in the direction of `v` x `axis` (any v not along axis)."""
    return unit(cross(v, axis))


@dataclass(frozen=True)
class NativeReportRow:
    """What one backend made of one object when loading it natively, next to the matched profile's values
    (`refused` holds the simulator's reason when it would not load the object; the numbers are NaN then)."""

    backend: str
    object: str
    joint_type: str
    native: PhysicsReport | None
    matched: PhysicsReport | None
    refused: str = ""


def native_report(backend: str, objects: list[ArticulatedObject]) -> list[NativeReportRow]:
    """Load every object natively and in the matched reduced scene on `backend`, and read back what each holds
    for the target joint (`Backend.physics_report`); an object the simulator refuses is a row with its reason."""
    from flexbench.backends import BackendError, make_backend

    def reports(mode: str, objs: list[ArticulatedObject]) -> list[PhysicsReport]:
        sim = make_backend(backend)
        try:
            spec = SceneSpec.reduced(objs, np.c_[np.arange(len(objs)) * 3.0, np.zeros((len(objs), 3))])
            sim.build_scene(dataclasses.replace(spec, mode=mode))
            return sim.physics_report()
        finally:
            sim.close()

    rows = []
    for o in objects:
        matched = reports("reduced", [o])[0]
        try:
            rows.append(NativeReportRow(backend, o.anno_id, o.joint_type, reports("native", [o])[0], matched))
        except BackendError as exc:
            rows.append(NativeReportRow(backend, o.anno_id, o.joint_type, None, matched, " ".join(str(exc).split())))
    return rows


def native_report_markdown(rows: list[NativeReportRow]) -> str:
    """The native report as Markdown: per backend and object, native values with the matched ones beside them."""

    def num(report: PhysicsReport | None, name: str) -> str:
        return "" if report is None else f"{getattr(report, name):.4g}"

    lines = ["| backend | object | joint | effective inertia native (matched) | damping native (matched) "
             "| joint friction native (matched) | contact friction native (matched) | limit (native) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cells = [f"{num(r.native, k)} ({num(r.matched, k)})" if r.native else f"refused: {r.refused}"
                 for k in ("effective_inertia", "damping", "joint_friction", "contact_friction")]
        limit = r.native.limit if r.native else ""
        lines.append(f"| {r.backend} | {r.object} | {r.joint_type} | " + " | ".join(cells) + f" | {limit} |")
    return "\n".join(lines) + "\n"
