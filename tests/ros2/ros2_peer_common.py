"""What the ROS 2 test peers share: the message types under ROS 2's DDS names, the QoS profiles,
the command line, starting and stopping the node under test, waiting for discovery and the JSON
the peer prints last.

Each peer is run as a script (`python tests/ros2/<peer>.py SCENARIO.json -- NODE...`), so this
directory is on its `sys.path` and `from ros2_peer_common import ...` finds this module.
"""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class PointStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PointStamped_"):
    header: Header
    point: Point


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64]
    velocities: sequence[float64]
    accelerations: sequence[float64]
    effort: sequence[float64]
    time_from_start: Duration


@dataclass
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header
    joint_names: sequence[str]
    points: sequence[JointTrajectoryPoint]


@dataclass
class GoalResult(IdlStruct, typename="bodyschema_msgs::msg::dds_::GoalResult_"):
    header: Header
    goal_topic: str
    plan: uint8
    field: str
    reason: str
    send_s: float64
    execution: uint8
    action: str
    error_code: int32
    error_string: str
    execution_reason: str
    feedback_count: uint32
    largest_error: float64
    largest_error_joint: str
    expected_error: float64
    expected_error_95: float64
    tolerance: float64


def stamp_key(t) -> tuple:
    """A stamp (Time) as a dictionary key."""
    return (t.sec, t.nanosec)


def to_ns(t) -> int:
    """A Time or Duration in nanoseconds."""
    return t.sec * 1_000_000_000 + t.nanosec


def nan_for_null(values) -> list:
    """JSON has no NaN: null stands for one."""
    return [float("nan") if v is None else v for v in values]


_last_ns = [0]


def unique_stamp() -> Time:
    """Now, and never the same stamp twice: the node echoes it, so replies match goals."""
    ns = max(time.time_ns(), _last_ns[0] + 1)
    _last_ns[0] = ns
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def reliable_qos(durability=Policy.Durability.Volatile, history=Policy.History.KeepLast(10)) -> Qos:
    """Reliable, with this durability and history. The defaults are ROS 2's default QoS for
    topics and services (rmw_qos_profile_default, rmw_qos_profile_services_default): reliable,
    volatile, keep last 10. Cyclone's default reader is best effort, so it is spelt out."""
    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        durability,
        history,
    )


def latched_qos() -> Qos:
    """A latched topic's QoS (robot_state_publisher's, an action's status): reliable, transient
    local, keep last 1."""
    return reliable_qos(Policy.Durability.TransientLocal, Policy.History.KeepLast(1))


def command_line():
    """The scenario (the JSON file named first), the node's command (all after `--`) and the
    DDS domain (ROS_DOMAIN_ID)."""
    scenario = json.load(open(sys.argv[1]))
    node_cmd = sys.argv[sys.argv.index("--") + 1:]
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    return scenario, node_cmd, domain


def start_node(node_cmd):
    """Starts the node under test, its log (stderr) collected for `finish`."""
    return subprocess.Popen(node_cmd, stderr=subprocess.PIPE, text=True)


def finish(node, out):
    """Stops the node as Ctrl-C would, and prints `out` with its log and exit status."""
    if node.poll() is None:
        node.send_signal(signal.SIGINT)
    try:
        _, err = node.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        node.kill()
        _, err = node.communicate()
    out["node_log"] = err
    out["node_rc"] = node.returncode
    print(json.dumps(out))


def writer(dp, name, ty, qos) -> DataWriter:
    """A writer on topic `name`, with the same QoS for topic and writer."""
    return DataWriter(dp, Topic(dp, name, ty, qos=qos), qos=qos)


def reader(dp, name, ty, qos) -> DataReader:
    """A reader on topic `name`, with the same QoS for topic and reader."""
    return DataReader(dp, Topic(dp, name, ty, qos=qos), qos=qos)


def matched(e) -> int:
    """How many of the other side's endpoints a writer or reader has matched."""
    if isinstance(e, DataWriter):
        return e.get_publication_matched_status().current_count
    return e.get_subscription_matched_status().current_count


def wait_for_match(node, endpoints, out, t0, timeout_s=60) -> bool:
    """Waits until every endpoint has matched one of the node's. False, with out["error"] set,
    if the node exits first or `timeout_s` passes from `t0` (monotonic s)."""
    while True:
        counts = tuple(matched(e) for e in endpoints)
        if all(c >= 1 for c in counts):
            return True
        if node.poll() is not None or time.monotonic() - t0 > timeout_s:
            out["error"] = f"no match with the node after {time.monotonic() - t0:.1f} s: {counts}"
            return False
        time.sleep(0.01)


def discover(node, endpoints, out):
    """Waits for every endpoint to match (see `wait_for_match`) and records how long it took as
    out["discovery_s"]. The start (monotonic s), or None if they did not match."""
    t0 = time.monotonic()
    if not wait_for_match(node, endpoints, out, t0):
        return None
    out["discovery_s"] = time.monotonic() - t0
    return t0


def any_sample(ws, r) -> ReadCondition:
    """A condition on every sample of `r`, attached to the wait set `ws`."""
    cond = ReadCondition(r, ViewState.Any | InstanceState.Any | SampleState.Any)
    ws.attach(cond)
    return cond
