"""`flexbench/RobotExecution-v0`: the robot executor as a gymnasium env (grasp, probe and estimate in reset, one
executor policy step per step), registered on `import flexbench`, passing gymnasium's env checker."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import flexbench  # noqa: F401  (registers the ids)
from flexbench.envs.force_space import EnvConfigError
from flexbench.envs.robot import RobotResetError
from flexbench.learn.policy import AnalyticPolicy
from flexbench.objects.splits import load_split

ID = "flexbench:flexbench/RobotExecution-v0"
CABINET = next(e for e in load_split("default", "test") if e.id == "cabinet_s2_000")  # a drawer
# a drawer facing the arm (the yaws every backend grasps), short probes and episodes: the tests stay fast
FAST = dict(yaw_range=(-0.3, -0.1), probe_steps=15, episode_steps=6)


def _make(backend: str, **kwargs):
    return gymnasium.make(ID, backend=backend, **{**FAST, **kwargs}).unwrapped


@pytest.fixture(scope="module")
def objects():
    """The drawer at its split's scale and target link (objects= also takes folders, at the loader's choices)."""
    from flexbench.objects.loader import load_object

    return [load_object(CABINET.path, target_link=CABINET.link, joint_type=CABINET.joint_type, scale=CABINET.scale)]


def test_the_robot_env_passes_gymnasiums_env_checker(objects) -> None:
    env = gymnasium.make(ID, backend="pybullet", **{**FAST, "objects": objects}, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


@pytest.mark.parametrize("backend", ["mujoco", "pybullet", "sapien"])
def test_the_robot_env_steps_on_every_backend(backend, objects) -> None:
    """The analytic planner, fed the env's world-frame observations, opens the drawer or runs to the cap; rewards
    are finite, info carries the trial's quantities, the picture shows the arm."""
    env = _make(backend, objects=objects, frame="world", render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    assert obs.shape == (6,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert {"reset_failures", "open_fraction", "grasp_drift", "failure"} <= set(info) and info["failure"] == ""
    opened, planner = [info["open_fraction"]], AnalyticPolicy("prismatic")
    for t in range(FAST["episode_steps"]):
        obs, reward, terminated, truncated, info = env.step(planner.act(obs[None].astype(np.float64))[0])
        assert np.isfinite(reward) and 0.0 <= info["open_fraction"] <= 1.0 and info["grasp_drift"] >= 0.0
        opened.append(info["open_fraction"])
        if terminated or truncated:
            break
    assert terminated or (truncated and t == FAST["episode_steps"] - 1 and info["failure"] == "timeout")
    assert opened[-1] > opened[0], f"{backend}: pulling along the estimated axis did not open the drawer: {opened}"
    picture = env.render()
    assert picture.shape == (240, 320, 3) and (picture[:, :, 2].astype(int) - picture[:, :, 0] > 60).mean() > 0.01
    env.close()


def test_bad_settings_are_one_line_errors(objects) -> None:
    for kwargs, field in ((dict(profile="randomized"), "profile"), (dict(grasp="weld"), "grasp"),
                          (dict(robot="nao"), "nao"), (dict(shoe_size=3), "shoe_size"), (dict(max_resets=0), "max_resets")):
        with pytest.raises(EnvConfigError, match=field):
            gymnasium.make(ID, backend="pybullet", **{**FAST, "objects": objects, **kwargs})


def test_a_reset_whose_grasps_all_fail_says_why(objects) -> None:
    """Yaws that turn the handle away from the arm: no grasp passes IK in any of the redrawn scenes."""
    env = _make("pybullet", objects=objects, yaw_range=(2.9, 3.0), max_resets=2)
    with pytest.raises(RobotResetError, match="2 robot scene.*no_reachable_grasp: no grasp proposal passed IK"):
        env.reset(seed=0)
    env.close()
