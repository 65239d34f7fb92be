"""The standard-message vehicle adapter: a vehicle node driving a real vehicle (or another simulator).

With ``ego_source:=odometry`` the node takes its ego state from ``nav_msgs/Odometry`` on
``odometry_topic`` instead of the world's ``ego_state``, and publishes its command as
``geometry_msgs/AccelStamped`` (``command_type:=accel_stamped``: ``accel.linear.x`` = the law's
acceleration) or ``geometry_msgs/Twist`` (``command_type:=twist``: ``linear.x`` = v + a dt, the speed
to reach one step later, v the odometry's) on ``command_topic``. What it reads of an Odometry:
``header.stamp`` (the step: round(stamp / dt)), ``header.frame_id`` (must equal
``odometry_frame``), ``pose.pose.position.x`` (the position along the path, m) and
``twist.twist.linear.x`` (the speed, m/s); its own acceleration (which an Odometry does not carry)
is taken as its last command. The broadcasts it reads stay ``platoon_msgs/VehicleState`` from the
world (the channel). An Odometry that does not decode, is in another frame or is not finite is
refused, counted and reported like a bad ego state (``vehicle_node.VehicleController.on_ego``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from platoon_ros.errors import InputError
from platoon_ros.ros import qos
from platoon_ros.ros import vehicle_intake as intake
from platoon_ros.ros.interface import position_topic
from platoon_ros.untrusted import show

EGO_SOURCES = ("world", "odometry")
# Reliable and volatile, what a ROS publisher offers by default (a transient-local reader would not
# match it); every sample kept until taken, as for the world's inputs (vehicle_intake.INPUT_EGO).
ODOMETRY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)
COMMAND_TYPES = ("accel_stamped", "twist")
# name -> (default, description); all read-only
PARAMETERS = {
    "ego_source": ("world", "where the ego state comes from: world (platoon_msgs ego_state) or odometry"),
    "odometry_topic": ("", "ego_source odometry: the nav_msgs/Odometry topic; empty: vehicle_<i>/odom"),
    "odometry_frame": ("odom", "ego_source odometry: the header.frame_id an Odometry must carry"),
    "command_type": ("accel_stamped", "ego_source odometry: the command as accel_stamped or twist"),
    "command_topic": (
        "",
        "ego_source odometry: the command topic; empty: vehicle_<i>/accel_cmd or vehicle_<i>/cmd_vel",
    ),
}


@dataclass(frozen=True)
class AdapterConfig:
    ego_source: str
    odometry_topic: str
    odometry_frame: str
    command_type: str
    command_topic: str


def declare(node) -> None:
    """Declare the adapter's parameters (read-only) on a vehicle node."""
    from rcl_interfaces.msg import ParameterDescriptor

    choices = {"ego_source": EGO_SOURCES, "command_type": COMMAND_TYPES}
    for name, (default, description) in PARAMETERS.items():
        constraints = f"one of {', '.join(choices[name])}" if name in choices else ""
        node.declare_parameter(
            name,
            default,
            ParameterDescriptor(description=description, read_only=True, additional_constraints=constraints),
        )


def config_of(node, vehicle_id: int) -> AdapterConfig | None:
    """The node's adapter settings, None for ``ego_source:=world``; InputError for a bad value."""
    got = {name: node.get_parameter(name).value for name in PARAMETERS}
    for name, value in got.items():
        if not isinstance(value, str):
            raise InputError(f"{name} {show(value)}: must be a string")
    if got["ego_source"] not in EGO_SOURCES:
        raise InputError(f"ego_source {show(got['ego_source'])}: must be one of {', '.join(EGO_SOURCES)}")
    if got["command_type"] not in COMMAND_TYPES:
        raise InputError(f"command_type {show(got['command_type'])}: must be one of {', '.join(COMMAND_TYPES)}")
    if got["ego_source"] == "world":
        return None
    if not got["odometry_topic"]:
        got["odometry_topic"] = f"vehicle_{vehicle_id}/odom"
    if not got["command_topic"]:
        got["command_topic"] = f"vehicle_{vehicle_id}/" + (
            "accel_cmd" if got["command_type"] == "accel_stamped" else "cmd_vel"
        )
    return AdapterConfig(**got)


def _noop(_msg) -> None:
    """Messages are taken by the wait loop, not by callbacks."""


class OdometryAdapter:
    """One vehicle node's Odometry intake and standard-message command output."""

    def __init__(self, node, cfg: AdapterConfig, vehicle_id: int, dt: float):
        from nav_msgs.msg import Odometry

        self.cfg = cfg
        self.node = node
        self.vehicle_id = vehicle_id
        self.dt = dt
        self.dt_ns = int(round(dt * 1e9))
        self._odometry = Odometry
        self.subscription = node.create_subscription(Odometry, cfg.odometry_topic, _noop, ODOMETRY_QOS, raw=True)
        self.topic = self.subscription.topic_name  # resolved in the node's namespace
        self.child_frame = ""
        self.publisher: Any = None  # created by the first command (its type follows the config)
        self.warned = False

    def read(self, data, own_acceleration: float):
        """(stamp_ns, vehicle_id, x, v, a, u, step, True) of an Odometry (a = u = its last command), or
        the reason it is refused (``malformed``, ``wrong_frame``, ``before_run``); finiteness and order
        are judged by the caller."""
        from rclpy.serialization import deserialize_message

        try:
            msg = deserialize_message(bytes(data), self._odometry)
        except Exception:  # any bytes from the network: whatever the decoder raises, it is refused
            return "malformed"
        if msg.header.frame_id != self.cfg.odometry_frame:
            return "wrong_frame"
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp_ns < 0:
            return "before_run"
        self.child_frame = msg.child_frame_id
        step = (stamp_ns + self.dt_ns // 2) // self.dt_ns
        return (
            stamp_ns,
            self.vehicle_id,
            msg.pose.pose.position.x,
            msg.twist.twist.linear.x,
            own_acceleration,
            own_acceleration,
            step,
            True,
        )

    def describe(self, data) -> str:
        from rclpy.serialization import deserialize_message

        try:
            m = deserialize_message(bytes(data), self._odometry)
        except Exception:  # a description of bytes that did not decode
            return f"{len(data)} bytes that are not an Odometry ({show(bytes(data[:16]))})"
        s = m.header.stamp
        return (
            f"frame_id {show(m.header.frame_id)}, stamp {s.sec + s.nanosec / 1e9:.6g} s, "
            f"x {m.pose.pose.position.x:.6g}, v {m.twist.twist.linear.x:.6g}"
        )

    def bind(self, ctrl) -> bool:
        """The broadcasts bound to the world's publisher (``vehicle_intake.bind_world``), the
        Odometry to its one publisher (any node); False while the graph cannot tell them."""
        topics = {k: position_topic(k) for k in ctrl.input_subs}
        prefix, gids = intake.bind_world(self.node, topics) if topics else (b"", {})
        if prefix is None:
            return False
        odometry = intake.endpoints(self.node, self.topic)
        if len(odometry) != 1:
            if len(odometry) > 1 and not self.warned:  # which one is the vehicle cannot be told
                self.warned = True
                names = ", ".join(sorted(name for _gid, name in odometry))
                self.node.get_logger().warning(
                    f"{len(odometry)} publishers on {self.topic} ({names}): waiting until exactly one is left"
                )
            return False
        ctrl.world_prefix, ctrl.world_gid = prefix, {**gids, 0: odometry[0][0]}
        return True

    def create_publisher(self):
        from geometry_msgs.msg import AccelStamped, Twist

        kind = AccelStamped if self.cfg.command_type == "accel_stamped" else Twist
        self.publisher = self.node.create_publisher(kind, self.cfg.command_topic, qos.STEP)
        return self.publisher

    def publish(self, step: int, acceleration: float, velocity: float) -> None:
        """The command of ``step``: AccelStamped stamped step dt in the vehicle's frame (the
        Odometry's child_frame_id), or Twist with linear.x = velocity + acceleration dt."""
        from geometry_msgs.msg import AccelStamped, Twist

        if self.cfg.command_type == "accel_stamped":
            m = AccelStamped()
            ns = step * self.dt_ns
            m.header.stamp.sec, m.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
            m.header.frame_id = self.child_frame
            m.accel.linear.x = float(acceleration)
        else:
            m = Twist()
            m.linear.x = float(velocity + acceleration * self.dt)
        self.publisher.publish(m)
