"""Robots in pictures: every backend draws the arm of a robot scene where it is, in the arm's colour, from the
same camera; `flexbench render --robot` pictures one executor trial."""

from __future__ import annotations

import numpy as np
import pytest

from flexbench.execution.executor import ExecConfig, build_robot_scene
from flexbench.geometry import quat_to_matrix
from flexbench.objects.loader import load_object
from flexbench.objects.splits import load_split
from flexbench.render import Camera, make_renderer, robot_model

BACKENDS = ("mujoco", "pybullet", "sapien")
SIZE = (160, 120)


CABINET = next(e for e in load_split("default", "test") if e.id == "cabinet_s2_000")  # a drawer


@pytest.fixture(scope="module")
def cabinet():
    return load_object(CABINET.path, target_link=CABINET.link, joint_type=CABINET.joint_type, scale=CABINET.scale)


def _blue(img: np.ndarray) -> np.ndarray:
    """Pixels of the arm's colour family (blue well above red)."""
    return img[:, :, 2].astype(int) - img[:, :, 0] > 60


def _project(camera: Camera, points: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of world points (k, 3) in `camera`'s image."""
    T = np.linalg.inv(camera.pose())
    p = points @ T[:3, :3].T + T[:3, 3]
    uv = (camera.intrinsics() @ (p * [1, -1, -1]).T).T
    return np.rint(uv[:, :2] / uv[:, 2:]).astype(int)


@pytest.fixture(scope="module")
def arm_pictures(cabinet) -> dict[str, dict]:
    """Per backend: a Panda at a bent configuration in front of the cabinet, drawn with and without the arm, the
    world camera, the arm's link origins (forward kinematics of the reads) and its TCP as the simulator reads it."""
    out = {}
    for name in BACKENDS:
        backend = build_robot_scene(cabinet, ExecConfig(robot="panda", backend=name, trials=1), np.zeros(1))
        try:
            view = backend.robots
            q = np.asarray(view.description.home) + np.array([0.4, 0.3, 0.0, 0.3, 0.0, -0.3, 0.0])
            view.set_joint_state(np.array([0]), q[None])
            with make_renderer(backend, 0, *SIZE) as with_arm, make_renderer(backend, 0, *SIZE, robot=False) as bare:
                arm = with_arm.arm
                frames = arm.model.link_frames(view.arm_positions()[0], view.gripper_positions()[0])
                out[name] = {
                    "arm": with_arm.render(), "bare": bare.render(), "camera": with_arm.camera.transformed(arm.base),
                    "bare_camera": bare.camera.transformed(bare.arm.base),
                    "links": np.array([(arm.base @ frames[f"link{k}"])[:3, 3] for k in (2, 3, 4, 5)]),
                    "tcp": (arm.base @ frames["eef"]), "tcp_read": view.ee_poses()[0].copy(),
                }
        finally:
            backend.close()
    return out


def test_the_drawn_arm_sits_where_the_simulator_has_it(arm_pictures) -> None:
    """Forward kinematics of the exporter's URDF at each backend's joint reads gives that backend's TCP."""
    for name, p in arm_pictures.items():
        np.testing.assert_allclose(p["tcp"][:3, 3], p["tcp_read"][:3], atol=1e-3, err_msg=name)
        np.testing.assert_allclose(p["tcp"][:3, :3], quat_to_matrix(p["tcp_read"][3:]), atol=1e-3, err_msg=name)


def test_every_backend_draws_the_arm_in_its_colour_where_it_projects(arm_pictures) -> None:
    for name, p in arm_pictures.items():
        assert p["camera"] == p["bare_camera"], f"{name}: the arm must not move the camera"
        blue, bare_blue = _blue(p["arm"]), _blue(p["bare"])
        assert bare_blue.mean() == 0.0, f"{name}: arm colour in a picture without the arm"
        assert 0.02 < blue.mean() < 0.5, f"{name}: the arm should fill part of the frame ({blue.mean():.3f})"
        for u, v in _project(p["camera"], p["links"]):
            assert 0 <= u < SIZE[0] and 0 <= v < SIZE[1], f"{name}: link origin off the picture at {(u, v)}"
            window = blue[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3]
            assert window.any(), f"{name}: no arm colour around the projected link origin {(u, v)}"
    # the arm's silhouette: where drawing it changed the picture (PyBullet shades some facets too dark to read blue)
    masks = {name: np.abs(p["arm"].astype(int) - p["bare"]).sum(axis=2) > 40 for name, p in arm_pictures.items()}
    for name in BACKENDS[1:]:
        iou = (masks[name] & masks["mujoco"]).sum() / (masks[name] | masks["mujoco"]).sum()
        assert iou > 0.85, f"{name} and mujoco draw the arm differently (IoU {iou:.2f})"


def test_the_robot_model_colours_arm_and_gripper_links_apart() -> None:
    from flexbench.render import ARM_RGBA, GRIPPER_RGBA
    from flexbench.robots import robot

    for name in ("panda", "ur5e", "kinova3"):
        model, gripper = robot_model(name), set(robot(name).gripper.links)
        assert {"link1", "leftfinger"} <= set(model.meshes) if name == "panda" else len(model.meshes) > 8
        for link, mesh in model.meshes.items():
            assert mesh.rgba == (GRIPPER_RGBA if link in gripper else ARM_RGBA), (name, link)
            assert len(mesh.faces) >= 12 and mesh.faces.max() < len(mesh.vertices)
        assert any(link in gripper for link in model.meshes) and any(link not in gripper for link in model.meshes)


def test_render_robot_writes_a_picture_of_one_trial(tmp_path) -> None:
    import imageio.v2 as imageio
    from typer.testing import CliRunner

    from flexbench.cli.main import app

    png = tmp_path / "panda.png"
    args = ["render", "--backend", "pybullet", "--object", str(CABINET.path), "--joint", CABINET.joint_type,
            "--scale", str(CABINET.scale), "--robot", "panda", "--steps", "3", "--width", "96", "--height", "72",
            "--out", str(png)]  # the trial's last state
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    img = imageio.imread(png)
    assert img.shape == (72, 96, 3) and _blue(img).mean() > 0.01
    result = CliRunner().invoke(app, [*args[:-2], "--frame", "100000", "--out", str(png)])
    assert result.exit_code == 2 and "--frame" in result.output, result.output
    result = CliRunner().invoke(app, [*args[:-2], "--robot", "nao", "--out", str(png)])
    assert result.exit_code == 2 and "nao" in result.output, result.output


def test_a_mujoco_renderer_of_a_robot_scene_left_open_exits_cleanly() -> None:
    """The robot scene imports robosuite, whose finalizers made before the renderer's would let EGL's display be
    terminated before the renderer's context is freed (an EGLError at exit) without the renderer's atexit hook."""
    import subprocess
    import sys

    script = (
        "import numpy as np\n"
        "from flexbench.execution.executor import ExecConfig, build_robot_scene\n"
        "from flexbench.objects.loader import load_object\n"
        "from flexbench.render import make_renderer\n"
        f"obj = load_object({str(CABINET.path)!r}, scale={CABINET.scale})\n"
        "print(make_renderer(build_robot_scene(obj, ExecConfig(), np.zeros(1))).render().shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "(240, 320, 3)" and "Error" not in out.stderr, out.stderr
