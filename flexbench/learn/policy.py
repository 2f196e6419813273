"""Policies: the paper's two-headed actor, the PPO actor, the analytic baseline, and policy files.

A `Policy` maps paper-layout world states (N, 6) to world forces (N, 3); a policy trained in the axis frame rotates
states into that frame and its forces back (flexbench.envs.frames), so every caller (eval, transfer, record, the
robot executor) passes world states. Policy files are untrusted: they hold state_dicts only, are read with
`torch.load(weights_only=True)` and are checked against the run card's shapes before use.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from flexbench.envs.frames import axis_frames, rotate, rotate_back, unit
from flexbench.geometry import cross
from flexbench.objects.model import FlexJointType

POLICY_FILE = "policy.pt"
CARD_FILE = "run_card.json"


class PolicyError(ValueError):
    """A policy file or run folder that cannot be used, as one readable line."""


class Policy(Protocol):
    joint: FlexJointType | None
    max_force: float

    def act(self, states: np.ndarray) -> np.ndarray:
        """World forces (N, 3), |F| <= max_force, for paper-layout world states (N, 6)."""
        ...


class TwoHeadActor(nn.Module):
    """FLEX actor: a = normalize(tanh(dir)) * sigmoid(scale) * max_force, on a shared MLP trunk."""

    def __init__(self, state_dim: int = 6, hidden: tuple[int, ...] = (400, 300), max_force: float = 5.0) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = state_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.trunk = nn.Sequential(*layers)
        self.direction = nn.Linear(width, 3)
        self.scale = nn.Linear(width, 1)
        self.max_force = max_force

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.heads(states)[0]

    def heads(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The force and the direction head's pre-tanh output (TD3 keeps the latter out of saturation)."""
        z = self.trunk(states)
        raw = self.direction(z)
        d = torch.tanh(raw)
        d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        return d * torch.sigmoid(self.scale(z)) * self.max_force, raw


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, activation: type[nn.Module] = nn.ReLU) -> nn.Sequential:
    """A plain MLP with `activation` between layers and a linear output."""
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(in_dim, h), activation()]
        in_dim = h
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


@dataclass
class NetworkPolicy:
    """A trained network acting in `frame` ("world" or "axis"); `net(states) -> force in that frame`."""

    net: nn.Module
    joint: FlexJointType
    frame: str
    max_force: float

    def act(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        if self.frame == "axis":
            R = axis_frames(states, self.joint)
            x = np.concatenate([rotate(R, states[:, :3]), rotate(R, states[:, 3:])], axis=1)
        else:
            x = states
        with torch.no_grad():
            a = self.net(torch.as_tensor(x, dtype=torch.float32)).double().numpy()
        f = rotate_back(R, a) if self.frame == "axis" else a
        return clip_force(f, self.max_force)


@dataclass
class AnalyticPolicy:
    """The planner on the true joint (DESIGN.md's GAMMA+planning baseline): prismatic F = h_p, revolute
    F = h_r x v_hat (the opening tangent, as q increases from the lower limit), at full force. With `joint=None`
    each state's type is read from its layout: a second vector along h (or zero) is prismatic, one across h
    (the radial vector, always perpendicular) is revolute."""

    joint: FlexJointType | None = None
    max_force: float = 5.0

    def act(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64).reshape(-1, 6)
        h, v = unit(states[:, :3]), states[:, 3:]
        if self.joint is None:
            vn = np.linalg.norm(v, axis=1)
            revolute = np.abs(np.sum(h * v, axis=1)) < 0.5 * vn
        else:
            revolute = np.full(len(states), self.joint == "revolute")
        f = np.where(revolute[:, None], unit(cross(h, v)), h)
        return f * self.max_force


def clip_force(f: np.ndarray, max_force: float) -> np.ndarray:
    """Scale rows of f (N, 3) down to |F| <= max_force."""
    n = np.linalg.norm(f, axis=1, keepdims=True)
    return f * np.minimum(1.0, max_force / np.maximum(n, 1e-12))


def build_network(card: dict) -> nn.Module:
    """The deployed network a run card describes (TD3's two-headed actor or PPO's Gaussian mean)."""
    net = card["network"]
    hidden = tuple(int(h) for h in net["hidden"])
    if net["kind"] == "two-head":
        return TwoHeadActor(6, hidden, float(card["env"]["max_force"]))
    if net["kind"] == "mlp-elu":
        return ScaledMLP(mlp(6, hidden, 3, nn.ELU), float(card["env"]["max_force"]))
    raise PolicyError(f"run card: network.kind {net['kind']!r} is not 'two-head' or 'mlp-elu'")


class ScaledMLP(nn.Module):
    """PPO's deterministic actor: an MLP whose output, times max_force, is the force (clipped by the caller)."""

    def __init__(self, net: nn.Sequential, max_force: float) -> None:
        super().__init__()
        self.mlp = net
        self.max_force = max_force

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.mlp(states) * self.max_force


def save_policy(run_dir: Path, net: nn.Module) -> Path:
    """Write the network's state_dict (tensors only) atomically to RUN/policy.pt."""
    from flexbench.learn.run import atomic_torch_save

    return atomic_torch_save({k: v.detach().cpu() for k, v in net.state_dict().items()}, Path(run_dir) / POLICY_FILE)


def load_policy(source: str | Path) -> Policy:
    """A policy from a run folder (its run card and policy.pt), or "analytic" / "analytic:prismatic|revolute"."""
    text = str(source)
    if text.startswith("analytic"):
        joint = text.partition(":")[2] or None
        if joint not in (None, "prismatic", "revolute"):
            raise PolicyError(f"policy {text!r}: expected analytic, analytic:prismatic or analytic:revolute")
        return AnalyticPolicy(joint)  # type: ignore[arg-type]
    run_dir = Path(source)
    card_path, weights = run_dir / CARD_FILE, run_dir / POLICY_FILE
    if not card_path.is_file() or not weights.is_file():
        raise PolicyError(f"{run_dir}: not a training run folder (needs {CARD_FILE} and {POLICY_FILE})")
    try:
        card = json.loads(card_path.read_text())
        joint, frame, max_force = card["env"]["joint"], card["env"]["frame"], float(card["env"]["max_force"])
        net = build_network(card)
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{card_path}: unreadable run card ({exc})") from None
    try:
        state = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as exc:  # any unpickling failure of an untrusted file is reported the same way
        raise PolicyError(f"{weights}: not a flexbench policy file ({type(exc).__name__}: {exc})") from None
    check_state_dict(net, state, weights)
    net.load_state_dict(state)
    net.eval()
    return NetworkPolicy(net, joint, frame, max_force)


def check_state_dict(net: nn.Module, state: object, path: Path) -> None:
    """Raise PolicyError unless `state` holds exactly `net`'s tensors with the same shapes."""
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PolicyError(f"{path}: expected a state_dict of tensors")
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    for k, shape in expected.items():
        if k not in state:
            raise PolicyError(f"{path}: tensor {k!r} missing (the run card describes {shape})")
        if tuple(state[k].shape) != shape:
            raise PolicyError(
                f"{path}: tensor {k!r} has shape {tuple(state[k].shape)}, the run card expects {shape}"
            )
    extra = sorted(set(state) - set(expected))
    if extra:
        raise PolicyError(f"{path}: unexpected tensor(s) {', '.join(extra)} for the run card's network")
