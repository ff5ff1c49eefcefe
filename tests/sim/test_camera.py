"""Camera convention: OpenCV frame, pixel centres at integers, z-depth (not ray length)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from flowahead.camera import Intrinsics
from flowahead.sim import RobotEnv, SimConfig
from flowahead.sim.renderer import RgbdRenderer, camera_pose

W, H, FOVY = 160, 120, 50.0
MARKER_HALF, MARKER_THICK = 0.15, 0.001


def _marker_scene(marker_xyz, cam_xyaxes="1 0 0 0 0.2 0.98") -> mujoco.MjModel:
    """A white emissive square marker in front of a black wall, seen by camera 'c'."""
    x, y, z = marker_xyz
    xml = f"""
    <mujoco>
      <visual><global offwidth="{W}" offheight="{H}"/><quality offsamples="0"/>
        <headlight ambient="0 0 0" diffuse="0 0 0" specular="0 0 0"/></visual>
      <asset><material name="glow" rgba="1 1 1 1" emission="1"/></asset>
      <worldbody>
        <geom type="box" pos="0 6 0" size="20 0.01 20" rgba="0 0 0 1"/>
        <geom type="box" pos="{x} {y} {z}" material="glow"
              size="{MARKER_HALF} {MARKER_THICK} {MARKER_HALF}"/>
        <camera name="c" pos="0.1 -0.2 0.3" xyaxes="{cam_xyaxes}" fovy="{FOVY}"/>
      </worldbody>
    </mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def _project(pose: np.ndarray, point: np.ndarray, cam: Intrinsics) -> np.ndarray:
    fx, fy, cx, cy = cam.fx, cam.fy, cam.cx, cam.cy
    p = np.linalg.inv(pose) @ np.append(point, 1.0)
    return np.array([fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy]), p[2]


def _predicted_mask(pose, K, corners, shift=0.0) -> np.ndarray:
    """Pixels whose centres (integer coordinates + shift) fall inside the projected quad."""
    quad = np.array([_project(pose, c, K)[0] for c in corners])
    vs, us = np.mgrid[0:H, 0:W]
    centres = np.stack([us.ravel() + shift, vs.ravel() + shift], axis=1)
    return MplPath(quad).contains_points(centres).reshape(H, W)


@pytest.mark.parametrize("marker", [(0.9, 3.0, 0.5), (-0.7, 2.5, -0.3), (0.13, 4.0, -0.2)])
def test_known_world_point_lands_where_intrinsics_and_pose_say(marker):
    model = _marker_scene(marker)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = RgbdRenderer(model, "c", W, H)
    image, depth = renderer.render(data)
    renderer.close()
    pose = camera_pose(data, 0)
    K = Intrinsics.from_fov(W, H, fovy_deg=FOVY)
    x, y, z = marker
    front = y - MARKER_THICK
    corners = [
        (x + sx * MARKER_HALF, front, z + sz * MARKER_HALF)
        for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1))
    ]
    seen = image.astype(float).mean(axis=2) > 127  # the emissive marker is white on black
    assert seen.sum() > 50, "marker not visible"
    # OpenGL fills exactly the pixels whose centres lie inside the projected square; with
    # the right convention the masks agree up to pixels grazing an edge, while a half-pixel
    # error or a flipped axis would change whole rows and columns.
    assert (seen != _predicted_mask(pose, K, corners)).sum() <= 2
    assert (seen != _predicted_mask(pose, K, corners, shift=0.5)).sum() > 10
    # Depth at the marker is the z of its front face in the camera frame.
    z_front = np.mean([_project(pose, c, K)[1] for c in corners])
    assert depth[seen].mean() == pytest.approx(z_front, abs=0.01)


def test_depth_is_z_depth_not_ray_length():
    """A wall parallel to the image plane has constant depth across the whole image."""
    model = _marker_scene((0.0, 3.0, 0.0), cam_xyaxes="1 0 0 0 0 1")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = RgbdRenderer(model, "c", W, H)
    _, depth = renderer.render(data)
    renderer.close()
    wall = depth[np.abs(depth - 6.2) < 0.5]
    # The camera at y=-0.2 looks along +y at the wall face y = 5.99: z = 6.19 everywhere,
    # while ray lengths would reach 6.19 / cos(corner angle) ~ 7.0 at the corners.
    assert wall.size > 0.9 * depth.size
    np.testing.assert_allclose(depth[[0, 0, -1, -1], [0, -1, 0, -1]], 6.19, atol=0.01)


def test_robot_camera_backprojects_floor_to_z0_and_pose_is_opencv():
    env = RobotEnv(SimConfig(world_seed=3, width=96, height=72))
    obs, info = env.reset(seed=0)
    pose = obs["camera_pose"]
    x, y, yaw = info["robot_pose"]
    R = pose[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # z (optical axis) points ahead of the robot and down by the mount pitch; y points down.
    pitch = np.deg2rad(env.mount.pitch_deg)
    expected_z = np.array(
        [np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)]
    )
    np.testing.assert_allclose(R[:, 2], expected_z, atol=1e-9)
    assert R[2, 1] < 0  # image y has a downward world component
    np.testing.assert_allclose(R[:, 0], [np.sin(yaw), -np.cos(yaw), 0.0], atol=1e-9)  # right
    assert pose[2, 3] == pytest.approx(env.mount.height)
    # Back-project the bottom rows (floor in front of the robot) with the depth map.
    depth = obs["depth"]
    vs, us = np.mgrid[60:72, 0:96]
    z = depth[vs, us].astype(float)
    cam = env.camera
    rays = np.stack([(us - cam.cx) / cam.fx, (vs - cam.cy) / cam.fy, np.ones_like(z)], -1)
    world = (rays * z[..., None]) @ R.T + pose[:3, 3]
    floor = np.abs(world[..., 2]) < 0.05
    assert floor.mean() > 0.5  # most of the bottom rows see the floor...
    assert np.abs(world[..., 2][floor]).max() < 0.01  # ...and land on z = 0 within 1 cm
    env.close()
