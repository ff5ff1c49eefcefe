"""The simulated robot as a gymnasium environment.

One ``step`` is one camera frame (1 / rate_hz seconds of physics). Observations are what
the robot's sensors give: camera RGB, metric depth and pose, wheel-encoder (v, w) and the
bumpers; ``info`` carries simulator ground truth.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from flowahead.camera import Intrinsics
from flowahead.errors import InvalidParameterError
from flowahead.io.actions import ACTION_COMMANDS
from flowahead.sim.actuation import ActuationModel, WheelEncoders
from flowahead.sim.config import SimConfig
from flowahead.sim.model import TABLE_TOP, build_model
from flowahead.sim.renderer import RgbdRenderer, camera_pose
from flowahead.sim.robot import COLLISION_GROUP, CameraMount
from flowahead.sim.world import TABLE_HEIGHTS, RoomLayout, generate_room

MAX_LINEAR = 1.0  # m/s, bounds of the continuous action space
MAX_ANGULAR = 2.0  # rad/s
#: Heights (m) of the range rays: the bumper, the mast, and table tops, which the chassis
#: passes under but the mast hits. A top spans [h - 2 TABLE_TOP, h] for a table height h
#: in TABLE_HEIGHTS; rays TABLE_TOP apart along the tops' centres put one at least
#: TABLE_TOP / 2 inside every top (a ray along a face's edge may miss it).
RANGE_HEIGHTS = (0.1, 0.55) + tuple(
    round(float(h), 4)
    for h in np.arange(TABLE_HEIGHTS[0] - TABLE_TOP, TABLE_HEIGHTS[1] - TABLE_TOP + 1e-9, TABLE_TOP)
)


def parse_action(action: Any) -> tuple[int, np.ndarray]:
    """(action index or -1, (v, w) command) from an index 0..4 or a (v, w) pair.

    Raises
    ------
    InvalidParameterError
        For anything else, naming what was given.
    """
    arr = np.asarray(action)
    if arr.ndim == 0 and arr.dtype.kind in "iub":
        idx = int(arr)
        if not 0 <= idx < len(ACTION_COMMANDS):
            raise InvalidParameterError(
                f"action index must be 0..{len(ACTION_COMMANDS) - 1}, got {idx}"
            )
        return idx, ACTION_COMMANDS[idx].astype(np.float64)
    if arr.shape == (2,) and arr.dtype.kind in "iuf" and np.all(np.isfinite(arr)):
        return -1, arr.astype(np.float64)
    raise InvalidParameterError(
        f"action must be an index 0..4 or a finite (v, w) pair, got {action!r}"
    )


class RobotEnv(gym.Env):
    """Pioneer-like robot in a seeded MuJoCo room.

    Parameters
    ----------
    config : SimConfig, optional
        Run settings (default: ``SimConfig()``).
    render_mode : {"rgb_array", None}
        Gymnasium render mode; ``render()`` returns the last camera image.

    Notes
    -----
    ``step(action)`` accepts an action index (``ACTION_NAMES`` order) or a (v, w) array,
    whatever ``action_space`` advertises. ``reset(seed=s)`` reseeds the start pose and the
    encoder noise; the room is fixed by ``config.world_seed``. ``options={"pose": (x, y,
    yaw)}`` starts at a given pose. Observation keys: "image" (H, W, 3) uint8 and "depth"
    (H, W) float32 z-depth (only when ``config.render``), "camera_pose" (4, 4) camera-to-world
    in the OpenCV camera frame, "velocity" (2,) float32 encoder (v, w), "bump" bool. Info
    keys: "time", "command" (the last (v, w) commanded), "robot_pose" (x, y, yaw),
    "true_velocity" (v, w), "bump_front", "bump_rear". The reward is -1 on a bump, else 0.

    Examples
    --------
    >>> env = RobotEnv(SimConfig(width=32, height=24))  # a tiny camera keeps it quick
    >>> obs, info = env.reset(seed=0)
    >>> sorted(obs), obs["image"].shape, obs["depth"].shape
    (['bump', 'camera_pose', 'depth', 'image', 'velocity'], (24, 32, 3), (24, 32))
    >>> obs, reward, terminated, truncated, info = env.step(1)  # "forward" for one frame
    >>> info["command"].round(2).tolist(), round(info["time"], 3), reward
    ([0.3, 0.0], 0.067, 0.0)
    >>> env.close()
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15}

    def __init__(self, config: SimConfig | None = None, *, render_mode: str | None = None):
        self.config = config or SimConfig()
        if render_mode not in (None, "rgb_array"):
            raise InvalidParameterError(
                f"render_mode must be None or 'rgb_array', got {render_mode!r}"
            )
        self.render_mode = render_mode
        cfg = self.config
        self.metadata = {**self.metadata, "render_fps": cfg.rate_hz}
        self.layout: RoomLayout = generate_room(cfg.world_seed)
        self.mount = CameraMount(
            height=cfg.camera_height, pitch_deg=cfg.camera_pitch_deg, fovy_deg=cfg.fovy_deg
        )
        self.model = build_model(
            self.layout,
            mount=self.mount,
            width=cfg.width,
            height=cfg.height,
            timestep=cfg.physics_dt,
            walker=cfg.moving_obstacles,
            shadows=cfg.shadows,
        )
        self.data = mujoco.MjData(self.model)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
        self._robot_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        self._robot_geoms = self.model.geom_bodyid == self._robot_body
        walker = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "walker")
        self._walker_mocap = int(self.model.body_mocapid[walker]) if walker >= 0 else -1
        self.camera = Intrinsics.from_fov(cfg.width, cfg.height, fovy_deg=cfg.fovy_deg)
        self._actuation = ActuationModel(
            cfg.actuation_delay_s, cfg.response_time_s, cfg.max_linear_accel, cfg.max_angular_accel
        )
        self._encoders = WheelEncoders(cfg.rate_hz, relative_noise=cfg.encoder_noise)
        self._renderer = (
            RgbdRenderer(self.model, "front", cfg.width, cfg.height) if cfg.render else None
        )
        self.action_space = (
            spaces.Box(
                np.array([-MAX_LINEAR, -MAX_ANGULAR], np.float32),
                np.array([MAX_LINEAR, MAX_ANGULAR], np.float32),
                dtype=np.float32,
            )
            if cfg.continuous_actions
            else spaces.Discrete(len(ACTION_COMMANDS))
        )
        obs: dict[str, spaces.Space] = {
            "camera_pose": spaces.Box(-100.0, 100.0, (4, 4), np.float64),
            "velocity": spaces.Box(-10.0, 10.0, (2,), np.float32),
            "bump": spaces.Discrete(2),  # a Python bool is an int 0 or 1
        }
        if cfg.render:
            obs["image"] = spaces.Box(0, 255, (cfg.height, cfg.width, 3), np.uint8)
            far = float(self.model.vis.map.zfar * self.model.stat.extent)
            obs["depth"] = spaces.Box(0.0, far, (cfg.height, cfg.width), np.float32)
        self.observation_space = spaces.Dict(obs)
        self._frame = 0
        self._command = np.zeros(2)
        self._last_image: np.ndarray | None = None

    # ------------------------------------------------------------------ geometry
    @property
    def time(self) -> float:
        """Seconds since reset (frame index / rate)."""
        return self._frame / self.config.rate_hz

    def robot_pose(self) -> np.ndarray:
        """(x, y, yaw) of the axle midpoint."""
        return self.data.qpos[:3].copy()

    def true_velocity(self) -> np.ndarray:
        """True (v, w) of the axle midpoint in the robot frame."""
        yaw = self.data.qpos[2]
        vx, vy, w = self.data.qvel[:3]
        return np.array([vx * np.cos(yaw) + vy * np.sin(yaw), w])

    def ranges(self, angles: np.ndarray, heights=RANGE_HEIGHTS) -> np.ndarray:
        """Distance from the axle midpoint to the nearest obstacle along each bearing.

        Rays are cast horizontally at several heights (bumper, mast, table tops:
        RANGE_HEIGHTS) against the collision geometry; the minimum over heights is
        returned (inf if none hit).
        """
        x, y, yaw = self.robot_pose()
        group = np.zeros(6, np.uint8)
        group[COLLISION_GROUP] = 1
        geomid = np.zeros(1, np.int32)
        out = np.full(len(angles), np.inf)
        for i, a in enumerate(angles):
            vec = np.array([np.cos(yaw + a), np.sin(yaw + a), 0.0])
            for h in heights:
                d = mujoco.mj_ray(
                    self.model,
                    self.data,
                    np.array([x, y, h]),
                    vec,
                    group,
                    1,
                    self._robot_body,
                    geomid,
                )
                if d >= 0:
                    out[i] = min(out[i], d)
        return out

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start at a free pose (or ``options["pose"]``), standing still."""
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        pose = (options or {}).get("pose")
        if pose is None:
            pose = self.layout.free_pose(self.np_random)
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise InvalidParameterError(
                f"options['pose'] must be a finite (x, y, yaw), got {pose!r}"
            )
        self.data.qpos[:3] = pose
        self._actuation.reset()
        self._frame = 0
        self._command = np.zeros(2)
        self._place_walker(0.0)
        mujoco.mj_forward(self.model, self.data)
        bump = self._contacts()
        return self._observe(bump), self._info(bump)

    def step(self, action: Any):
        """Apply ``action`` for one frame; return (obs, reward, terminated, truncated, info)."""
        _, command = parse_action(action)
        cfg = self.config
        dt = cfg.physics_dt
        t0 = self.time
        self._command = command
        self._actuation.command(t0, *command)
        bump = np.zeros(2, dtype=bool)
        for k in range(cfg.substeps):
            t = t0 + k * dt
            v, w = self._actuation.advance(t, dt)
            yaw = self.data.qpos[2]
            self.data.ctrl[:3] = (v * np.cos(yaw), v * np.sin(yaw), w)
            self._place_walker(t + dt)
            mujoco.mj_step(self.model, self.data)
            bump |= self._contacts()
        self._frame += 1
        # mj_step leaves kinematics at the pre-step state; bring them up to date to render.
        mujoco.mj_forward(self.model, self.data)
        bump |= self._contacts()
        obs = self._observe(bump)
        return obs, -1.0 if bump.any() else 0.0, False, False, self._info(bump)

    def render(self) -> np.ndarray | None:
        """The last camera image (render_mode "rgb_array")."""
        return self._last_image

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ internals
    def _place_walker(self, t: float) -> None:
        if self._walker_mocap < 0:
            return
        a, b = self.layout.walker_path
        length = float(np.hypot(*(b - a)))
        s = (t * self.config.walker_speed) % (2 * length)
        forward = s < length
        frac = s / length if forward else 2.0 - s / length
        heading = np.arctan2(*(b - a)[::-1]) + (0.0 if forward else np.pi)
        self.data.mocap_pos[self._walker_mocap, :2] = a + frac * (b - a)
        self.data.mocap_quat[self._walker_mocap] = (np.cos(heading / 2), 0, 0, np.sin(heading / 2))

    def _contacts(self) -> np.ndarray:
        """(front, rear) contact of the robot with anything, by contact position."""
        out = np.zeros(2, dtype=bool)
        n = self.data.ncon
        if n == 0:
            return out
        geoms = self.data.contact.geom[:n]
        mine = self._robot_geoms[geoms[:, 0]] | self._robot_geoms[geoms[:, 1]]
        if not mine.any():
            return out
        x, y, yaw = self.data.qpos[:3]
        pos = self.data.contact.pos[:n][mine]
        ahead = (pos[:, 0] - x) * np.cos(yaw) + (pos[:, 1] - y) * np.sin(yaw)
        out[0] = bool((ahead >= 0).any())
        out[1] = bool((ahead < 0).any())
        return out

    def _observe(self, bump: np.ndarray) -> dict[str, Any]:
        obs: dict[str, Any] = {
            "camera_pose": camera_pose(self.data, self.camera_id),
            "velocity": self._encoders.measure(self.true_velocity(), self.np_random),
            "bump": bool(bump.any()),
        }
        if self._renderer is not None:
            obs["image"], obs["depth"] = self._renderer.render(self.data)
            self._last_image = obs["image"]
        return obs

    def _info(self, bump: np.ndarray) -> dict[str, Any]:
        return {
            "time": self.time,
            "command": self._command.copy(),
            "robot_pose": self.robot_pose(),
            "true_velocity": self.true_velocity(),
            "bump_front": bool(bump[0]),
            "bump_rear": bool(bump[1]),
        }
