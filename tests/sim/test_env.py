"""The gymnasium environment against simulator ground truth and geometry."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.io.actions import ACTION_NAMES
from flowahead.sim import RobotEnv, SimConfig
from flowahead.sim.env import RANGE_HEIGHTS, parse_action
from flowahead.sim.model import TABLE_TOP, WALKER_HALF
from flowahead.sim.robot import FRONT_BUMPER_X, REAR_BUMPER_X
from flowahead.sim.world import TABLE_HEIGHTS, Piece, RoomLayout, _walls

FORWARD, BACKWARD, LEFT = (ACTION_NAMES.index(n) for n in ("forward", "backward", "left"))


@pytest.fixture(scope="module")
def env():
    e = RobotEnv(SimConfig(world_seed=0, render=False))
    yield e
    e.close()


def _free_lane(room: RoomLayout, x0: float) -> float:
    """A y from which a 0.7 m wide lane along +x from x0 to the east wall is free."""
    furniture = RoomLayout(room.seed, room.width, room.depth, room.wall_height, room.furniture())
    xs = np.linspace(x0 - 0.4, room.width / 2, 60)
    for y in np.linspace(-room.depth / 2 + 0.6, room.depth / 2 - 0.6, 80):
        lane = [np.stack([xs, np.full_like(xs, y + dy)], 1) for dy in (-0.35, 0.0, 0.35)]
        if min(furniture.clearance(p).min() for p in lane) > 0.05:
            return float(y)
    raise AssertionError("no free lane to the east wall")


def _run(env, action, frames):
    return [env.step(action) for _ in range(frames)]


@pytest.mark.parametrize(
    "action,index,target", [(FORWARD, 0, 0.3), (LEFT, 1, 0.6), (np.array([0.2, -0.4]), 0, 0.2)]
)
def test_steady_state_speed_within_five_percent(env, action, index, target):
    room = env.layout
    # Start facing down a free lane so the forward run has room.
    x0 = -room.width / 2 + 0.6
    y = _free_lane(room, x0)
    env.reset(seed=0, options={"pose": (x0, y, 0.0)})
    steps = _run(env, action, 30)  # 2 s: delay 0.4 s + settling ~0.3 s
    true = np.array([s[4]["true_velocity"] for s in steps[-15:]])
    enc = np.array([s[0]["velocity"] for s in steps[-15:]])
    assert true[:, index].mean() == pytest.approx(target, rel=0.05)
    assert enc[:, index].mean() == pytest.approx(target, rel=0.05)
    assert not any(s[0]["bump"] for s in steps)


@pytest.mark.parametrize("delay", [0.4, 0.2])
def test_measured_delay_equals_configured_within_a_frame(delay):
    cfg = SimConfig(world_seed=0, render=False, actuation_delay_s=delay)
    env = RobotEnv(cfg)
    env.reset(seed=0)  # a free start pose: turning in place touches nothing
    _run(env, 0, 5)
    speeds = [abs(env.step(LEFT)[4]["true_velocity"][1]) for _ in range(30)]
    first = next(i for i, w in enumerate(speeds) if w > 1e-6)
    # speeds[i] is observed i + 1 frames after the command: the robot is still at frame
    # `first` and moving at frame `first + 1`, so the motion starts in between.
    assert first / cfg.rate_hz <= delay + 1e-9 < (first + 1) / cfg.rate_hz
    env.close()


@pytest.mark.parametrize("action,sign", [(FORWARD, 1), (BACKWARD, -1)])
def test_bump_at_the_geometric_distance(env, action, sign):
    room = env.layout
    wall = room.width / 2
    x0 = wall - 1.2
    y = _free_lane(room, x0)
    yaw = 0.0 if sign > 0 else np.pi  # backing into the east wall faces west
    obs, info = env.reset(seed=0, options={"pose": (x0, y, yaw)})
    # The ray ahead (or behind) finds the wall at the distance the geometry says.
    bearing = 0.0 if sign > 0 else np.pi
    assert env.ranges(np.array([bearing]))[0] == pytest.approx(wall - x0, abs=1e-6)
    bumper = FRONT_BUMPER_X if sign > 0 else -REAR_BUMPER_X
    for _ in range(200):
        obs, reward, _, _, info = env.step(action)
        if obs["bump"]:
            break
    assert obs["bump"] and reward == -1.0
    assert info["bump_front"] == (sign > 0) and info["bump_rear"] == (sign < 0)
    # Contact starts when the bumper face reaches the wall: within one frame of travel.
    x = info["robot_pose"][0]
    assert x == pytest.approx(wall - bumper, abs=0.3 / 15 + 0.005)
    # Pressing on, the robot is stopped by the wall instead of passing through it.
    for _ in range(15):
        obs, _, _, _, info = env.step(action)
    assert info["robot_pose"][0] < wall - bumper + 0.01
    assert abs(info["true_velocity"][0]) < 0.02


def test_parse_action_accepts_indices_and_pairs_only():
    assert parse_action(1)[0] == 1
    assert parse_action(np.int64(4))[1].tolist() == pytest.approx([0.0, -0.6])
    idx, cmd = parse_action(np.array([0.1, 0.2], np.float32))
    assert idx == -1 and cmd.tolist() == pytest.approx([0.1, 0.2])
    for bad in (5, -1, "forward", [1.0, 2.0, 3.0], [np.nan, 0.0]):
        with pytest.raises(ValueError, match="action"):
            parse_action(bad)


def test_gymnasium_api(env):
    from gymnasium.utils.env_checker import check_env

    check_env(RobotEnv(SimConfig(world_seed=2, width=48, height=32)), skip_render_check=True)
    obs, info = env.reset(seed=5)
    assert env.observation_space.contains(obs) and isinstance(obs["bump"], bool)
    assert set(info) >= {"time", "command", "robot_pose", "true_velocity"}
    obs2, _, terminated, truncated, info2 = env.step(env.action_space.sample())
    assert info2["time"] == pytest.approx(1 / 15) and not terminated and not truncated


def test_reset_seed_reproduces_start_and_noise(env):
    a = env.reset(seed=11)
    va = [env.step(1)[0]["velocity"] for _ in range(10)]
    b = env.reset(seed=11)
    vb = [env.step(1)[0]["velocity"] for _ in range(10)]
    np.testing.assert_array_equal(a[1]["robot_pose"], b[1]["robot_pose"])
    np.testing.assert_array_equal(np.array(va), np.array(vb))
    c = env.reset(seed=12)
    assert not np.array_equal(a[1]["robot_pose"], c[1]["robot_pose"])
    with pytest.raises(ValueError, match="pose"):
        env.reset(options={"pose": (0.0, np.nan, 0.0)})


def test_moving_obstacle_walks_its_path_and_bumps_a_robot_in_the_way():
    env = RobotEnv(SimConfig(world_seed=1, render=False, moving_obstacles=True))
    a, b = env.layout.walker_path
    length = float(np.hypot(*(b - a)))
    # Stand on the path, facing along it, halfway between the ends.
    heading = float(np.arctan2(*(a - b)[::-1]))
    mid = (a + b) / 2
    env.reset(seed=0, options={"pose": (*mid, heading)})
    walker = env.data.mocap_pos[0, :2].copy()
    np.testing.assert_allclose(walker, a, atol=1e-9)
    hit = None
    for n in range(int(15 * length / env.config.walker_speed) + 15):
        obs, _, _, _, info = env.step(0)
        if obs["bump"]:
            hit = n
            break
    assert hit is not None and info["bump_front"]
    # The walker meets the front bumper after walking length/2 - bumper - its half depth
    # (within one frame of its walk).
    travelled = np.hypot(*(env.data.mocap_pos[0, :2] - a))
    expected = length / 2 - FRONT_BUMPER_X - WALKER_HALF[0]
    assert travelled == pytest.approx(expected, abs=env.config.walker_speed / 15 + 0.01)
    env.close()


@pytest.mark.parametrize("height", [TABLE_HEIGHTS[0], 0.75, TABLE_HEIGHTS[1]])
def test_ranges_see_the_top_of_a_table_the_robot_would_pass_under(monkeypatch, height):
    """The chassis passes under a table but the mast hits its top: the rays find the top's
    edge at every table height, where the bumper's and the mast's heights see through
    between the legs (world 119's driver wedged its mast under one for five minutes)."""
    half = (0.6, 0.45)
    table = Piece("table", (0.0, 0.0), half, float(height), 0.0)
    room = RoomLayout(0, 8.0, 6.0, 2.5, [*_walls(8.0, 6.0, 2.5), table])  # walls and the table
    monkeypatch.setattr("flowahead.sim.env.generate_room", lambda seed: room)
    env = RobotEnv(SimConfig(world_seed=0, render=False))
    gap = 0.8
    env.reset(options={"pose": (-half[0] - gap, 0.0, 0.0)})  # facing the table's long edge
    ahead = np.array([0.0])
    assert env.ranges(ahead)[0] == pytest.approx(gap, abs=1e-6)
    low = tuple(h for h in RANGE_HEIGHTS if h < height - 2 * TABLE_TOP)  # bumper, mast
    assert low and env.ranges(ahead, heights=low)[0] > 2 * half[0] + gap  # through the legs
    env.close()
