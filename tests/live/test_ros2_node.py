"""docs/ros2_node.py maps the ROS 2 topics onto a Session (rclpy stubbed: not a dependency)."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import numpy as np

NODE = Path(__file__).resolve().parents[2] / "docs" / "ros2_node.py"


class _Msg:
    def __init__(self, **fields):
        self.__dict__.update(fields)


class _Vec:
    x = y = z = 0.0


class Twist:
    def __init__(self):
        self.linear, self.angular = _Vec(), _Vec()


class _Node:
    """What the example uses of rclpy.node.Node: parameters, subscriptions, publishers."""

    def __init__(self, name, overrides=None):
        self.subs, self.pubs = {}, {}

    def declare_parameter(self, name, default):
        return _Msg(value=self.overrides.get(name, default))

    def create_subscription(self, kind, topic, callback, depth):
        self.subs[topic] = callback

    def create_publisher(self, kind, topic, depth):
        sent = self.pubs.setdefault(topic, [])
        return _Msg(publish=sent.append)


def _load(monkeypatch, **parameters):
    _Node.overrides = parameters
    stubs = {
        "rclpy": types.ModuleType("rclpy"),
        "rclpy.node": types.ModuleType("rclpy.node"),
        "geometry_msgs.msg": types.ModuleType("geometry_msgs.msg"),
        "nav_msgs.msg": types.ModuleType("nav_msgs.msg"),
        "sensor_msgs.msg": types.ModuleType("sensor_msgs.msg"),
        "std_msgs.msg": types.ModuleType("std_msgs.msg"),
    }
    stubs["rclpy.node"].Node = _Node
    stubs["geometry_msgs.msg"].Twist = Twist
    stubs["nav_msgs.msg"].Odometry = _Msg
    stubs["sensor_msgs.msg"].Image = _Msg
    stubs["std_msgs.msg"].Bool = stubs["std_msgs.msg"].Float32 = _Msg
    for name in ("geometry_msgs", "nav_msgs", "sensor_msgs", "std_msgs"):
        stubs[name] = types.ModuleType(name)
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("ros2_node", NODE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_each_image_is_one_session_step_with_the_latest_topics(monkeypatch):
    ros = _load(monkeypatch)
    node = ros.FlowaheadNode()
    assert set(node.subs) == {"image", "cmd_vel_in", "odom", "bumper"}
    twist = Twist()
    twist.linear.x, twist.angular.z = 0.3, 0.1
    node.subs["cmd_vel_in"](twist)
    odom = Twist()
    odom.linear.x, odom.angular.z = 0.25, 0.1
    node.subs["odom"](_Msg(twist=_Msg(twist=odom)))
    node.subs["bumper"](_Msg(data=False))
    rng = np.random.default_rng(0)
    for _ in range(3):
        bgr = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
        node.subs["image"](
            _Msg(data=bgr.tobytes(), encoding="bgr8", height=48, width=64, step=64 * 3)
        )
    assert node.session.frame == 3 and node.session.spec.width == 64
    assert len(node.pubs["danger"]) == len(node.pubs["alarm"]) == 3
    sent = node.pubs["cmd_vel"][-1]
    assert (sent.linear.x, sent.angular.z) == (0.3, 0.1)  # no alarm: passed through
    assert 0.0 <= node.pubs["danger"][-1].data <= 1.0


def test_image_messages_become_arrays(monkeypatch):
    ros = _load(monkeypatch)
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    bgr = _Msg(data=rgb[..., ::-1].tobytes(), encoding="bgr8", height=2, width=3, step=9)
    np.testing.assert_array_equal(ros.image_array(bgr), rgb)
    grey = np.array([[1, 2, 3, 0], [4, 5, 6, 0]], np.uint8)  # rows padded to 4 bytes
    mono = _Msg(data=grey.tobytes(), encoding="mono8", height=2, width=3, step=4)
    np.testing.assert_array_equal(ros.image_array(mono), grey[:, :3])
