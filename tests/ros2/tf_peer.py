#!/usr/bin/env python3
"""A /tf listener, played by Eclipse Cyclone DDS (PyPI `cyclonedds`): it publishes joint states
(sensor_msgs/JointState on `rt/joint_states`) and reads the node's learnt frames
(tf2_msgs/TFMessage on `rt/tf`), as RViz or a tf2 buffer would.

It starts the node (the command after `--`), waits until both endpoints match, sends the first
posture until one TFMessage comes back (a message sent before the node's writer has matched our
reader is lost; these are not counted), then each posture of the scenario file `period_s`
apart, each with a stamp of its own, which the node's transforms carry, waiting up to one
period for its TFMessage before the next. It prints one JSON object: per posture, the TFMessages that came back for it, with their transforms and the time
from the joint state's write to the message's arrival (µs); the messages for no posture of ours;
the node's log and exit code.

    tf_peer.py SCENARIO.json -- bodyschema ros2 icub

SCENARIO: {"joint_names": [...], "postures": [[...], ...], "period_s": 0.01}
"""

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import InstanceState, Policy, Qos, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import sequence
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ik_peer import Transform
from peer import Header, JointState, finish, unique_stamp


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


def stamp_ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def frames(m: TFMessage) -> dict:
    """Each child frame: its parent, translation and rotation (x, y, z, w)."""
    out = {}
    for t in m.transforms:
        tr, r = t.transform.translation, t.transform.rotation
        out[t.child_frame_id] = [t.header.frame_id, tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w]
    return out


def main() -> int:
    scenario = json.load(open(sys.argv[1]))
    node_cmd = sys.argv[sys.argv.index("--") + 1:]
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(10),
    )
    # tf2_ros's listener keeps 100; every message is kept here, to count them all.
    tf_qos = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.Durability.Volatile,
        Policy.History.KeepAll,
    )
    node = subprocess.Popen(node_cmd, stderr=subprocess.PIPE, text=True)
    names = scenario["joint_names"]
    postures = scenario["postures"]
    out = {"per_posture": [[] for _ in postures], "foreign": 0}
    try:
        dp = DomainParticipant(domain)
        w = DataWriter(dp, Topic(dp, "rt/joint_states", JointState, qos=qos), qos=qos)
        r = DataReader(dp, Topic(dp, "rt/tf", TFMessage, qos=tf_qos), qos=tf_qos)
        t0 = time.monotonic()
        while True:
            counts = (w.get_publication_matched_status().current_count,
                      r.get_subscription_matched_status().current_count)
            if all(c >= 1 for c in counts):
                break
            if node.poll() is not None or time.monotonic() - t0 > 60:
                out["error"] = f"no match with the node after {time.monotonic() - t0:.1f} s: {counts}"
                return 0
            time.sleep(0.01)
        out["discovery_s"] = time.monotonic() - t0
        ws = WaitSet(dp)
        cond = ReadCondition(r, ViewState.Any | InstanceState.Any | SampleState.Any)
        ws.attach(cond)

        def state(q, stamp):
            return JointState(Header(stamp, ""), names, q, [], [])

        # Until the node's /tf writer has matched our reader.
        t1 = time.monotonic()
        warm = None
        while warm is None:
            if node.poll() is not None or time.monotonic() - t1 > 30:
                out["error"] = f"no /tf from the node after {time.monotonic() - t1:.1f} s"
                return 0
            w.write(state(postures[0], unique_stamp()))
            ws.wait(duration(milliseconds=200))
            for m in r.take(N=100, condition=cond):
                warm = m
        out["tf_ready_s"] = time.monotonic() - t0
        # What the warm-up left in flight is not counted.
        time.sleep(0.3)
        r.take(N=10_000, condition=cond)

        sent = {}

        def take():
            """Files each TFMessage waiting under the posture its stamp names."""
            got = 0
            for m in r.take(N=100, condition=cond):
                now = time.perf_counter_ns()
                k = sent.get(stamp_ns(m.transforms[0].header.stamp)) if m.transforms else None
                if k is None:
                    out["foreign"] += 1
                    continue
                i, at = k
                out["per_posture"][i].append({"latency_us": (now - at) / 1e3, "frames": frames(m)})
                got += 1
            return got

        # One thread: each joint state's write, then a wait for its TFMessage (at most one
        # period), then the next write at its time, as a driver publishing at 1 / period_s.
        period = scenario.get("period_s", 0.01)
        t_send = time.monotonic()
        for i, q in enumerate(postures):
            stamp = unique_stamp()
            sent[stamp_ns(stamp)] = (i, time.perf_counter_ns())
            w.write(state(q, stamp))
            slot = t_send + (i + 1) * period
            while not out["per_posture"][i]:
                left = slot - time.monotonic()
                if left <= 0:
                    break
                ws.wait(duration(seconds=left))
                take()
            wait = slot - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        out["send_s"] = time.monotonic() - t_send
        # Late ones, and any second message for a posture.
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline:
            ws.wait(duration(milliseconds=100))
            take()
        return 0
    finally:
        finish(node, out)


if __name__ == "__main__":
    sys.exit(main())
