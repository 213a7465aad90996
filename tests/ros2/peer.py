#!/usr/bin/env python3
"""The rest of a ROS 2 system, played by Eclipse Cyclone DDS (PyPI `cyclonedds`), with nothing
from ROS: the message types under ROS 2's DDS names, as a node on rmw_cyclonedds would send them.

It starts the bodyschema node (the command after `--`), waits until every endpoint matches,
sends bad messages that the node must drop, a joint state, the goals of the scenario file one at
a time and a pose goal, and collects the trajectories; then, if the scenario asks, a flood of
goals with huge frame_ids. It prints one JSON object: the replies,
the goal → trajectory latencies (µs), and the node's log and exit code.

    peer.py SCENARIO.json -- bodyschema ros2 icub --exact --pose-goals

SCENARIO: {"joint_names": [...], "posture": [...], "targets": [[x, y, z], ...],
           "pose": {"position": [x, y, z], "quaternion_xyzw": [x, y, z, w]}, "frame": "...",
           "flood": {"goals": N, "frame_bytes": B}}
"""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32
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


_last_ns = [0]


def unique_stamp() -> Time:
    """Now, and never the same stamp twice: the node echoes it, so replies match goals."""
    ns = max(time.time_ns(), _last_ns[0] + 1)
    _last_ns[0] = ns
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)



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

def main() -> int:
    scenario = json.load(open(sys.argv[1]))
    node_cmd = sys.argv[sys.argv.index("--") + 1:]
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    # ROS 2's default QoS: reliable, volatile, keep last 10 (Cyclone's default reader is
    # best effort, so it is spelt out).
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
    )
    node = subprocess.Popen(node_cmd, stderr=subprocess.PIPE, text=True)
    out = {"answers": [], "latency_us": [], "unexpected": [], "missing": 0}
    try:
        dp = DomainParticipant(domain)
        w_js = DataWriter(dp, Topic(dp, "rt/joint_states", JointState, qos=qos), qos=qos)
        w_goal = DataWriter(dp, Topic(dp, "rt/bodyschema/goal", PointStamped, qos=qos), qos=qos)
        w_pose = DataWriter(dp, Topic(dp, "rt/bodyschema/pose_goal", PoseStamped, qos=qos), qos=qos)
        r_traj = DataReader(
            dp, Topic(dp, "rt/bodyschema/joint_trajectory", JointTrajectory, qos=qos), qos=qos)
        t0 = time.monotonic()
        while True:
            counts = (w_js.get_publication_matched_status().current_count,
                      w_goal.get_publication_matched_status().current_count,
                      w_pose.get_publication_matched_status().current_count,
                      r_traj.get_subscription_matched_status().current_count)
            if all(c >= 1 for c in counts):
                break
            if node.poll() is not None or time.monotonic() - t0 > 60:
                out["error"] = f"no match with the node after {time.monotonic() - t0:.1f} s: {counts}"
                return 0
            time.sleep(0.01)
        out["discovery_s"] = time.monotonic() - t0
        ws = WaitSet(dp)
        cond = ReadCondition(r_traj, ViewState.Any | InstanceState.Any | SampleState.Any)
        ws.attach(cond)
        pending = {}

        def collect(stamp, timeout_s):
            """Takes replies until the one for `stamp` arrives (None after the timeout)."""
            deadline = time.monotonic() + timeout_s
            while True:
                for s in r_traj.take(N=16, condition=cond):
                    key = (s.header.stamp.sec, s.header.stamp.nanosec)
                    pending[key] = s
                if stamp in pending:
                    return pending.pop(stamp)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                ws.wait(duration(seconds=left))

        def key(t):
            return (t.sec, t.nanosec)

        def as_dict(tr):
            return {
                "frame_id": tr.header.frame_id,
                "joint_names": list(tr.joint_names),
                "points": len(tr.points),
                "first": list(tr.points[0].positions),
                "last": list(tr.points[-1].positions),
                "last_velocities": list(tr.points[-1].velocities),
                "last_t_ns": tr.points[-1].time_from_start.sec * 10**9
                + tr.points[-1].time_from_start.nanosec,
            }

        names, posture, frame = scenario["joint_names"], scenario["posture"], scenario["frame"]
        # Messages the node must drop, each naming its field in the node's log.
        bad = [
            JointState(Header(unique_stamp(), ""), ["no_such_joint"], [0.0], [], []),
            JointState(Header(unique_stamp(), ""), names, [float("nan")] + posture[1:], [], []),
            JointState(Header(unique_stamp(), ""), names, posture[:-1], [], []),
        ]
        for m in bad:
            w_js.write(m)
        bad_goals = [
            PointStamped(Header(unique_stamp(), "map"), Point(*scenario["targets"][0])),
            PointStamped(Header(unique_stamp(), frame), Point(float("nan"), 0.0, 0.0)),
        ]
        for g in bad_goals:
            w_goal.write(g)
        # A whole robot's state: the chain's joints and one it does not have.
        w_js.write(JointState(Header(unique_stamp(), ""), names + ["l_elbow"], posture + [0.3],
                              [], []))
        for g in bad_goals:
            if collect(key(g.header.stamp), 0.3) is not None:
                out["unexpected"].append("a reply to a bad goal")
        for t in scenario["targets"]:
            g = PointStamped(Header(unique_stamp(), frame), Point(*t))
            sent = time.perf_counter_ns()
            w_goal.write(g)
            tr = collect(key(g.header.stamp), 5.0)
            if tr is None:
                out["missing"] += 1
                out["answers"].append(None)
                continue
            out["latency_us"].append((time.perf_counter_ns() - sent) / 1e3)
            out["answers"].append(as_dict(tr))
        pose = scenario.get("pose")
        if pose:
            p = PoseStamped(Header(unique_stamp(), frame),
                            Pose(Point(*pose["position"]), Quaternion(*pose["quaternion_xyzw"])))
            w_pose.write(p)
            tr = collect(key(p.header.stamp), 5.0)
            out["pose_answer"] = as_dict(tr) if tr is not None else None
        # A flood of goals in a frame the node does not know, each frame_id of this many bytes:
        # the node must drop them all and log a few lines, not one line each.
        flood = scenario.get("flood")
        if flood:
            big = "f" * flood["frame_bytes"]
            t = time.perf_counter()
            for _ in range(flood["goals"]):
                w_goal.write(PointStamped(Header(unique_stamp(), big), Point(0.0, 0.0, 0.0)))
            out["flood_s"] = time.perf_counter() - t
            time.sleep(1.5)
        return 0
    finally:
        finish(node, out)


if __name__ == "__main__":
    sys.exit(main())
