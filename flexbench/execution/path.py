"""Grasps whose hold stays within the arm's reach along the opening: the grasp pose carried by the target link from
the success fraction back to the start, solved by IK (joint limits included) on one elbow branch.

A grasp that passes IK where the part is closed can still leave the arm no way to follow it: as a door swings, the
held pose turns with it and a Panda's wrist or elbow runs into its limits (benchmarks/robot_reach.py). The path is
solved from the far end back, from several seeds there, so the branch found is one that reaches the far end; the
pre-grasp configuration is then taken from that branch's start, so the arm starts on it. The link's motion comes
from the object model (as the handle geometry of the grasp proposals does), not from the probe's estimate: the path
only chooses the grasp and the arm's posture, never the policy's state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexbench.backends.base import Backend
from flexbench.estimation import set_open_fraction
from flexbench.execution.grasp import GraspCandidate, IKConfig, clear_of_objects, retreat, solve_ik, world_pose

PATH_STEPS = 5  # open fractions solved from the success fraction back to the start (each seeds the next)
FAR_SEEDS = 3  # seeds at the success fraction: the given one, then seeded random perturbations of it
SEED_SPREAD = 1.5  # rad: the perturbations' half-width about the given seed
# rad every joint keeps from its limits along a path the search stops at: IK clips at a limit, so a path passing
# there can still end with the arm stalled on it (Panda joints 4 and 7 on microwave_s2_002, MuJoCo)
PATH_MARGIN = 0.1


@dataclass
class GraspPath:
    """Per arm: the chosen candidate (-1: none passed), its pre-grasp configuration, its world grasp pose at the
    start, and the branch's configurations (N, PATH_STEPS, dof) and TCP positions (N, PATH_STEPS, 3), start first."""

    chosen: np.ndarray
    q_pre: np.ndarray
    goal: np.ndarray
    q: np.ndarray
    tcp: np.ndarray


def path_reachable(backend: Backend, candidates: list[GraspCandidate], seeds: np.ndarray, pre_grasp: float,
                   start: float, end: float, reachable: np.ndarray, config: IKConfig | None = None) -> GraspPath:
    """Per `reachable` arm (N,), the first of `candidates` whose grasp, held on the target link, passes IK at
    PATH_STEPS open fractions from `end` back to `start` with every joint PATH_MARGIN from its limits, and whose
    pre-grasp (`pre_grasp` m back) passes at `start`, both clear of the objects there; where none keeps the
    margin, the passing one that comes closest. The objects are left at `start`."""
    view, desc = backend.robots, backend.robots.description
    n, dof = view.num_arms, desc.dof
    fractions = np.linspace(end, start, PATH_STEPS)
    links = []
    for f in fractions:
        set_open_fraction(backend, float(f))
        links.append(backend.link_poses().copy())
    set_open_fraction(backend, start)
    config = config or IKConfig(restarts=1)
    chain = IKConfig(**{**config.__dict__, "restarts": 0})
    rng = np.random.default_rng(0x9A7)
    out = GraspPath(np.full(n, -1), np.array(seeds, dtype=np.float64), np.zeros((n, 7)),
                    np.zeros((n, PATH_STEPS, dof)), np.zeros((n, PATH_STEPS, 3)))
    margin = np.full(n, -np.inf)  # the chosen path's smallest distance of a joint from its limits
    for k, candidate in enumerate(candidates):
        todo = np.flatnonzero((margin < PATH_MARGIN) & reachable)
        if not len(todo):
            break
        local = np.tile(candidate.pose(), (len(todo), 1))
        target = world_pose(links[0][todo], local)
        q, ok = solve_ik(view, todo, target, seeds[todo], config)
        for _ in range(FAR_SEEDS - 1):
            retry = np.flatnonzero(~ok)
            if not len(retry):
                break
            spread = rng.uniform(-SEED_SPREAD, SEED_SPREAD, (len(retry), dof))
            q[retry], ok[retry] = solve_ik(view, todo[retry], target[retry], seeds[todo[retry]] + spread, config)
        qs, tcps = [q], [target[:, :3]]
        for link in links[1:]:
            target = world_pose(link[todo], local)
            q, reached = solve_ik(view, todo, target, q, chain)
            ok &= reached
            qs.append(q)
            tcps.append(target[:, :3])
        q_pre, reached = solve_ik(view, todo, retreat(target, pre_grasp), q, chain)
        ok &= reached & clear_of_objects(view, todo)
        view.set_joint_state(todo, q)  # the grasp at the start, clear of the objects too
        ok &= clear_of_objects(view, todo)
        path = np.stack(qs[::-1], axis=1)
        clear = np.minimum(path - desc.lower, desc.upper - path).min(axis=(1, 2))
        ok &= clear > margin[todo]
        done = todo[ok]
        margin[done], out.chosen[done], out.q_pre[done], out.goal[done] = clear[ok], k, q_pre[ok], target[ok]
        out.q[done] = path[ok]
        out.tcp[done] = np.stack(tcps[::-1], axis=1)[ok]
    return out
