"""A ROS 2 node that runs flowahead's live Session on a robot (an example, not a dependency).

rclpy, sensor_msgs, geometry_msgs, nav_msgs and std_msgs come from the robot's own ROS 2
installation (source /opt/ros/<distro>/setup.bash), flowahead from pip into the same Python.
Run it with ``python3 docs/ros2_node.py --ros-args -p rate_hz:=15.0 -p horizon:=7``
(``-p guard:=true`` to let it stop the robot, ``-p odometry:=false`` without odometry).

Topics (remap them to your robot's with ``--ros-args -r image:=/camera/image_raw``):

  in   image      sensor_msgs/Image      the camera (rgb8, bgr8 or mono8)
  in   cmd_vel_in geometry_msgs/Twist    what the operator or planner commands
  in   odom       nav_msgs/Odometry      measured velocity (twist.linear.x, twist.angular.z)
  in   bumper     std_msgs/Bool          any bumper pressed (adapt for kobuki/create3 events)
  out  cmd_vel    geometry_msgs/Twist    the command sent on (the guard's when guard:=true)
  out  danger     std_msgs/Float32       the main anticipator's signal in [0, 1]
  out  alarm      std_msgs/Bool          whether it reached its learnt threshold

Each camera frame is one Session.step with the latest command, velocity and bumper state;
with guard:=true a forward command becomes stop, then a turn away, when the last frame
alarmed. Everything is learnt online from the node's start.
"""

from __future__ import annotations

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Bool, Float32

from flowahead.live import Guard, Session


def image_array(msg: Image) -> np.ndarray:
    """An (H, W, 3) RGB or (H, W) grey array from a sensor_msgs/Image."""
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if msg.encoding == "mono8":
        return data.reshape(msg.height, msg.step)[:, : msg.width]
    rgb = data.reshape(msg.height, msg.step // 3, 3)[:, : msg.width]
    return rgb[..., ::-1] if msg.encoding == "bgr8" else rgb


class FlowaheadNode(Node):
    """Subscribes to the robot's topics and runs a Session per camera frame."""

    def __init__(self) -> None:
        super().__init__("flowahead")
        self.rate_hz = float(self.declare_parameter("rate_hz", 15.0).value)
        self.horizon = int(self.declare_parameter("horizon", 7).value)
        self.use_guard = bool(self.declare_parameter("guard", False).value)
        self.odometry = bool(self.declare_parameter("odometry", True).value)
        self.session: Session | None = None  # made at the first image (its size)
        self.guard = Guard(self.rate_hz)
        self.command = (0.0, 0.0)
        self.velocity = (float("nan"), float("nan"))  # unknown until odometry arrives
        self.bump = False
        self.create_subscription(Image, "image", self.on_image, 10)
        self.create_subscription(Twist, "cmd_vel_in", self.on_cmd_vel, 10)
        self.create_subscription(Odometry, "odom", self.on_odom, 10)
        self.create_subscription(Bool, "bumper", self.on_bumper, 10)
        self.cmd_pub = self.create_publisher(Twist, "cmd_vel", 10)
        self.danger_pub = self.create_publisher(Float32, "danger", 10)
        self.alarm_pub = self.create_publisher(Bool, "alarm", 10)

    def on_cmd_vel(self, msg: Twist) -> None:
        self.command = (float(msg.linear.x), float(msg.angular.z))

    def on_odom(self, msg: Odometry) -> None:
        self.velocity = (float(msg.twist.twist.linear.x), float(msg.twist.twist.angular.z))

    def on_bumper(self, msg: Bool) -> None:
        self.bump = bool(msg.data)

    def on_image(self, msg: Image) -> None:
        image = image_array(msg)
        if self.session is None:
            self.session = Session(
                rate_hz=self.rate_hz,
                width=image.shape[1],
                height=image.shape[0],
                horizon=self.horizon,
                action_encoding="command",  # teleop and planners send any (v, w)
                use_velocity=self.odometry,
            )
        command = self.command
        last = self.session.last
        if self.use_guard and last is not None:
            command = self.guard.command(command, alarm=last.alarm, flow=last.flow)
            if self.guard.triggered:
                self.session.censor()
        tick = self.session.step(image, command, self.velocity, self.bump)
        out = Twist()
        out.linear.x, out.angular.z = float(command[0]), float(command[1])
        self.cmd_pub.publish(out)
        self.danger_pub.publish(Float32(data=float(tick.danger[tick.main])))
        self.alarm_pub.publish(Bool(data=bool(tick.alarm)))


def main() -> None:
    rclpy.init()
    node = FlowaheadNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
