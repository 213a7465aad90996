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

import sys
import time

from cyclonedds.core import WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.util import duration

from ros2_peer_common import (Header, JointState, JointTrajectory, Point, PointStamped, Pose, PoseStamped,
                              Quaternion, any_sample, command_line, discover, finish, reader, reliable_qos,
                              stamp_key, start_node, unique_stamp, writer)


def main() -> int:
    scenario, node_cmd, domain = command_line()
    qos = reliable_qos()
    node = start_node(node_cmd)
    out = {"answers": [], "latency_us": [], "unexpected": [], "missing": 0}
    try:
        dp = DomainParticipant(domain)
        w_js = writer(dp, "rt/joint_states", JointState, qos)
        w_goal = writer(dp, "rt/bodyschema/goal", PointStamped, qos)
        w_pose = writer(dp, "rt/bodyschema/pose_goal", PoseStamped, qos)
        r_traj = reader(dp, "rt/bodyschema/joint_trajectory", JointTrajectory, qos)
        t0 = discover(node, [w_js, w_goal, w_pose, r_traj], out)
        if t0 is None:
            return 0
        ws = WaitSet(dp)
        cond = any_sample(ws, r_traj)
        pending = {}

        def collect(stamp, timeout_s):
            """Takes replies until the one for `stamp` arrives (None after the timeout)."""
            deadline = time.monotonic() + timeout_s
            while True:
                for s in r_traj.take(N=16, condition=cond):
                    pending[stamp_key(s.header.stamp)] = s
                if stamp in pending:
                    return pending.pop(stamp)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                ws.wait(duration(seconds=left))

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
            if collect(stamp_key(g.header.stamp), 0.3) is not None:
                out["unexpected"].append("a reply to a bad goal")
        for t in scenario["targets"]:
            g = PointStamped(Header(unique_stamp(), frame), Point(*t))
            sent = time.perf_counter_ns()
            w_goal.write(g)
            tr = collect(stamp_key(g.header.stamp), 5.0)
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
            tr = collect(stamp_key(p.header.stamp), 5.0)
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
