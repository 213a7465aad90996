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

import sys
import time

from cyclonedds.core import Policy, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.util import duration

from ros2_peer_common import (Header, JointState, TFMessage, any_sample, command_line, discover, finish,
                              reader, reliable_qos, start_node, to_ns, unique_stamp, writer)


def frames(m: TFMessage) -> dict:
    """Each child frame: its parent, translation and rotation (x, y, z, w)."""
    out = {}
    for t in m.transforms:
        tr, r = t.transform.translation, t.transform.rotation
        out[t.child_frame_id] = [t.header.frame_id, tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w]
    return out


def main() -> int:
    scenario, node_cmd, domain = command_line()
    qos = reliable_qos()
    # tf2_ros's listener keeps 100; every message is kept here, to count them all.
    tf_qos = reliable_qos(history=Policy.History.KeepAll)
    node = start_node(node_cmd)
    names = scenario["joint_names"]
    postures = scenario["postures"]
    out = {"per_posture": [[] for _ in postures], "foreign": 0}
    try:
        dp = DomainParticipant(domain)
        w = writer(dp, "rt/joint_states", JointState, qos)
        r = reader(dp, "rt/tf", TFMessage, tf_qos)
        t0 = discover(node, [w, r], out)
        if t0 is None:
            return 0
        ws = WaitSet(dp)
        cond = any_sample(ws, r)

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
                k = sent.get(to_ns(m.transforms[0].header.stamp)) if m.transforms else None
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
            sent[to_ns(stamp)] = (i, time.perf_counter_ns())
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
