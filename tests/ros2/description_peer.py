#!/usr/bin/env python3
"""robot_state_publisher's side of `/robot_description`, played by Eclipse Cyclone DDS (PyPI
`cyclonedds`): the URDF as std_msgs/String on `rt/robot_description`, reliable, transient
local, keep last 1, written BEFORE the node starts (the node joins late and must still get it).

It writes the scenario's first description, starts the node (the command after `--`), writes
each later description `after_s` seconds on (it replaces the last, as a parameter change does),
then either sends a joint state and a goal until a trajectory comes back (`"expect": "answer"`),
counting the /tf messages it hears meanwhile, or waits for the node to exit (`"expect": "exit"`).
It prints one JSON object: the trajectory's last point, the /tf count, the node's log and exit
code.

    description_peer.py SCENARIO.json -- bodyschema ros2 --tip tool0 --exact

SCENARIO: {"descriptions": [{"text": "<robot ...>", "after_s": 0}, ...], "expect": "answer",
           "joint_names": [...], "posture": [...], "target": [x, y, z]}
"""

import subprocess
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.util import duration

from ros2_peer_common import (Header, JointState, JointTrajectory, Point, PointStamped, TFMessage, any_sample,
                              command_line, finish, latched_qos, reader, reliable_qos, start_node,
                              unique_stamp, wait_for_match, writer)


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def main() -> int:
    scenario, node_cmd, domain = command_line()
    qos = reliable_qos()
    # robot_state_publisher's: reliable, transient local, keep last 1.
    latched = latched_qos()
    out = {"tf_messages": 0}
    dp = DomainParticipant(domain)
    w_desc = writer(dp, "rt/robot_description", String, latched)
    descriptions = scenario["descriptions"]
    w_desc.write(String(descriptions[0]["text"]))
    node = start_node(node_cmd)
    try:
        t0 = time.monotonic()
        for d in descriptions[1:]:
            time.sleep(d["after_s"])
            w_desc.write(String(d["text"]))
        if scenario["expect"] == "exit":
            try:
                node.wait(timeout=60)
            except subprocess.TimeoutExpired:
                out["error"] = "the node did not exit"
            return 0
        w_js = writer(dp, "rt/joint_states", JointState, qos)
        w_goal = writer(dp, "rt/bodyschema/goal", PointStamped, qos)
        r = reader(dp, "rt/bodyschema/joint_trajectory", JointTrajectory, qos)
        r_tf = reader(dp, "rt/tf", TFMessage, qos)
        if not wait_for_match(node, [w_js, w_goal, r], out, t0):
            return 0
        out["ready_s"] = time.monotonic() - t0
        ws = WaitSet(dp)
        cond = any_sample(ws, r)
        names, posture = scenario["joint_names"], scenario["posture"]
        x, y, z = scenario["target"]
        # Until the node's writer has matched our reader, a reply is lost: ask until one comes.
        while True:
            if node.poll() is not None or time.monotonic() - t0 > 60:
                out["error"] = "no trajectory from the node"
                return 0
            w_js.write(JointState(Header(unique_stamp(), ""), names, posture, [], []))
            time.sleep(0.05)
            w_goal.write(PointStamped(Header(unique_stamp(), ""), Point(x, y, z)))
            ws.wait(duration(milliseconds=500))
            got = r.take(N=10, condition=cond)
            if got:
                t = got[-1]
                out["joint_names"] = list(t.joint_names)
                out["frame_id"] = t.header.frame_id
                out["first"] = list(t.points[0].positions)
                out["last"] = list(t.points[-1].positions)
                break
        time.sleep(0.3)
        out["tf_messages"] = len(r_tf.take(N=10_000))
        return 0
    finally:
        finish(node, out)


if __name__ == "__main__":
    sys.exit(main())
