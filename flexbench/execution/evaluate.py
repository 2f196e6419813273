"""Robot evaluation: every object of a split executed through an arm (flexbench.execution), as an EvalRun whose
result rows (schema v2) carry the robot, the grasp mode and each failed trial's reason."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Callable

from flexbench.evaluation.eval import EvalRun, ObjectResult
from flexbench.execution.executor import ExecConfig, execute_object
from flexbench.learn.policy import Policy
from flexbench.objects.model import ArticulatedObject
from flexbench.profiles import load_profile

if TYPE_CHECKING:
    from rich.table import Table

    from flexbench.execution.recording import RobotRecorder


def evaluate_with_robot(policy: Policy, objects: list[ArticulatedObject], config: ExecConfig, seeds: int = 1,
                        categories: list[str] | None = None, progress: Callable[[int], None] | None = None,
                        recorder: RobotRecorder | None = None) -> EvalRun:
    """`seeds` x `config.trials` robot trials on every object whose joint type the policy handles, under
    `config.profile` (a randomized trial draws what the force-space evaluation of the same objects and seed draws
    for that episode). `progress(n)` after each object and seed; every trial is recorded by `recorder` if given."""
    config.check()
    run = EvalRun(objects, categories if categories is not None else [o.category for o in objects],
                  config.episode_steps, load_profile(config.profile).id, robot=config.robot,
                  grasp_mode=config.grasp + (f"+open{config.start_open:g}" if config.start_open else ""))
    handled = [i for i, o in enumerate(objects) if policy.joint in (None, o.joint_type)]
    for index in handled:
        obj = objects[index]
        same_joint = [i for i in handled if objects[i].joint_type == obj.joint_type]  # the force-space scene's objects
        layout = (same_joint.index(index), len(same_joint))
        for s in range(seeds):
            batch = execute_object(policy, obj, replace(config, seed=config.seed + s), index, recorder, layout)
            run.sim_version = batch.sim_version or run.sim_version
            run.results.append(ObjectResult(index, config.seed + s, batch.metrics, batch.failures))
            if progress is not None:
                progress(config.trials)
    return run


def failure_counts(run: EvalRun) -> dict[tuple[str, str], int]:
    """(object id, full failure reason) -> trials, over every seed: the detail behind the rows' fail_* columns."""
    counts: dict[tuple[str, str], int] = {}
    for r in run.results:
        for reason in r.failures:
            if reason:
                key = (run.objects[r.object_index].anno_id, reason)
                counts[key] = counts.get(key, 0) + 1
    return counts


def failure_table(run: EvalRun) -> Table:
    """A rich table of every failure reason per object with its count (every failed trial appears once)."""
    from rich.table import Table

    table = Table(title=f"failed trials ({run.robot}, {run.grasp_mode})")
    for col in ("object", "reason", "trials"):
        table.add_column(col, justify="right" if col == "trials" else "left")
    for (obj, reason), n in sorted(failure_counts(run).items()):
        table.add_row(obj, reason, str(n))
    return table
