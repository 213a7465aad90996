"""A ROS 2 peer on rmw_zenoh's conventions (Zenoh's own Python binding, eclipse-zenoh 1.10), for
tests/edges/ros2.rs: it joins the graph as an rmw_zenoh node would, with the liveliness tokens of
a node, two publishers and two subscriptions, finds the node under test by its tokens, sends it
a joint state and goals in CDR with rmw_zenoh's attachment, and reads back its trajectories and
goal results.

The conventions, from rmw_zenoh's design doc and source (rmw_zenoh_cpp/src/detail:
liveliness_utils.cpp, rmw_publisher_data.cpp, attachment_helpers.cpp):
  topic key   <domain>/<topic, no leading '/'>/<pkg>::msg::dds_::<Name>_/RIHS01_<sha256 hex>
  liveliness  @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/
              <node>[/<topic>/<type>/<hash>/<qos>], '/' written '%', ROS 2's default QoS
              "::,10:,:,:,," (what equals rmw_zenoh's default, depth 42 aside, left out)
  attachment  i64 sequence number, i64 source time (ns), 16-byte GID (length byte 16 first);
              rmw_zenoh's GID is the XXH3-128 of the publisher's liveliness key (low half first),
              as this peer's are
  payload     CDR with its 4-byte encapsulation header

The type hashes of the standard types are the ones ROS 2 publishes (rosidl's generated
*__description.c); the node's own GoalResult's is computed here by REP-2011's recipe.

Run as `python zenoh_peer.py SCENARIO.json -- NODE...`; the scenario names the endpoint this peer
listens on (the node is started with --zenoh-connect to it). Prints one JSON object last.
"""

import hashlib
import json
import struct
import threading
import time

import xxhash
import zenoh

from ros2_peer_common import (GoalResult, Header, JointState, JointTrajectory, Point, PointStamped,
                              command_line, finish, stamp_key, start_node, to_ns, unique_stamp)

HASHES = {
    "sensor_msgs/msg/JointState": "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "geometry_msgs/msg/PointStamped": "4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897",
    "trajectory_msgs/msg/JointTrajectory": "179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
}
# ROS 2's default QoS: only the depth (10) differs from rmw_zenoh's default (42), so it alone is written.
DEFAULT_QOS = "::,10:,:,:,,"


def goal_result_hash() -> str:
    """bodyschema_msgs/msg/GoalResult's RIHS01 hash: sha256 of its description's JSON, with the
    types it refers to (Header, Time), fields as in ros2/bodyschema_msgs/msg/GoalResult.msg."""
    def f(name, type_id, nested=""):
        return {"name": name, "type": {"type_id": type_id, "capacity": 0, "string_capacity": 0,
                                       "nested_type_name": nested}}
    string, uint8, int32, uint32, double, nested = 17, 3, 6, 7, 11, 1
    result = [f("header", nested, "std_msgs/msg/Header"), f("goal_topic", string), f("plan", uint8),
              f("field", string), f("reason", string), f("send_s", double), f("execution", uint8),
              f("action", string), f("error_code", int32), f("error_string", string),
              f("execution_reason", string), f("feedback_count", uint32), f("largest_error", double),
              f("largest_error_joint", string), f("expected_error", double),
              f("expected_error_95", double), f("tolerance", double)]
    desc = {
        "type_description": {"type_name": "bodyschema_msgs/msg/GoalResult", "fields": result},
        "referenced_type_descriptions": [
            {"type_name": "builtin_interfaces/msg/Time", "fields": [f("sec", int32), f("nanosec", uint32)]},
            {"type_name": "std_msgs/msg/Header",
             "fields": [f("stamp", nested, "builtin_interfaces/msg/Time"), f("frame_id", string)]},
        ],
    }
    return hashlib.sha256(json.dumps(desc, separators=(", ", ": ")).encode()).hexdigest()


HASHES["bodyschema_msgs/msg/GoalResult"] = goal_result_hash()


def dds_name(ros_type: str) -> str:
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def topic_key(domain: int, topic: str, ros_type: str) -> str:
    return f"{domain}/{topic.strip('/')}/{dds_name(ros_type)}/RIHS01_{HASHES[ros_type]}"


def token_key(domain, zid, nid, eid, kind, node, topic=None, ros_type=None) -> str:
    k = f"@ros2_lv/{domain}/{zid}/{nid}/{eid}/{kind}/%/%/{node}"
    if topic is not None:
        k += f"/{topic.replace('/', '%')}/{dds_name(ros_type)}/RIHS01_{HASHES[ros_type]}/{DEFAULT_QOS}"
    return k


def gid(key: str) -> bytes:
    return xxhash.xxh3_128_intdigest(key.encode()).to_bytes(16, "little")


def attachment(seq: int, g: bytes) -> bytes:
    return struct.pack("<qqB", seq, time.time_ns(), 16) + g


class Publisher:
    """A publisher as rmw_zenoh makes one: its key, its token, its attachment on each sample."""

    def __init__(self, session, domain, zid, eid, topic, ros_type):
        self.pub = session.declare_publisher(topic_key(domain, topic, ros_type))
        key = token_key(domain, zid, 0, eid, "MP", "zenoh_peer", topic, ros_type)
        self.token = session.liveliness().declare_token(key)
        self.gid = gid(key)
        self.seq = 1

    def put(self, payload: bytes):
        self.pub.put(payload, attachment=attachment(self.seq, self.gid))
        self.seq += 1


class Inbox:
    """Samples of one topic with their attachments, filled from Zenoh's threads."""

    def __init__(self):
        self.lock = threading.Lock()
        self.items = []

    def __call__(self, sample):
        a = sample.attachment
        with self.lock:
            self.items.append((sample.payload.to_bytes(), a.to_bytes() if a is not None else None,
                               time.monotonic_ns()))

    def snapshot(self):
        with self.lock:
            return list(self.items)


def wait_for(pred, timeout_s, node):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = pred()
        if v:
            return v
        if node.poll() is not None:
            return None
        time.sleep(0.002)
    return None


def node_tokens(tokens, domain):
    """The node's entity tokens, by (kind, topic): the key and its parts."""
    found = {}
    for k in tokens:
        p = k.split("/")
        if len(p) >= 9 and p[0] == "@ros2_lv" and p[1] == str(domain) and p[8] == "bodyschema":
            topic = p[9].replace("%", "/") if len(p) > 9 else None
            found[(p[5], topic)] = k
    return found


WANTED = [("NN", None), ("MS", "/joint_states"), ("MS", "/bodyschema/goal"),
          ("MP", "/bodyschema/joint_trajectory"), ("MP", "/bodyschema/goal_result")]


def check_tokens(found, domain):
    """What is wrong with the node's tokens, against rmw_zenoh's format (empty when nothing)."""
    types = {"/joint_states": "sensor_msgs/msg/JointState",
             "/bodyschema/goal": "geometry_msgs/msg/PointStamped",
             "/bodyschema/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
             "/bodyschema/goal_result": "bodyschema_msgs/msg/GoalResult"}
    wrong = []
    for (kind, topic), k in found.items():
        if (kind, topic) not in WANTED:
            continue
        p = k.split("/")
        want = token_key(domain, p[2], p[3], p[4], kind, "bodyschema", topic, types.get(topic))
        if k != want:
            wrong.append(f"{k} != {want}")
    return wrong


def decode_attachment(a):
    if a is None or len(a) != 33 or a[16] != 16:
        return None
    seq, t_ns = struct.unpack("<qq", a[:16])
    return seq, t_ns, a[17:]


def trajectory_summary(t: JointTrajectory) -> dict:
    return {
        "joint_names": list(t.joint_names),
        "frame_id": t.header.frame_id,
        "times_ns": [to_ns(p.time_from_start) for p in t.points],
        "positions": [list(p.positions) for p in t.points],
        "last_velocities": list(t.points[-1].velocities) if t.points else [],
    }


def run(sc, node_cmd, domain, out):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([sc["endpoint"]]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    zid = str(session.zid())
    tokens, tlock = set(), threading.Lock()

    def on_token(sample):
        with tlock:
            if sample.kind == zenoh.SampleKind.PUT:
                tokens.add(str(sample.key_expr))
            else:
                tokens.discard(str(sample.key_expr))

    graph = session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", on_token, history=True)
    own = [session.liveliness().declare_token(token_key(domain, zid, 0, 0, "NN", "zenoh_peer"))]
    js = Publisher(session, domain, zid, 1, "/joint_states", "sensor_msgs/msg/JointState")
    goals = Publisher(session, domain, zid, 2, "/bodyschema/goal", "geometry_msgs/msg/PointStamped")
    inbox = {}
    subs = []
    for eid, (topic, ros_type) in enumerate([("/bodyschema/joint_trajectory", "trajectory_msgs/msg/JointTrajectory"),
                                             ("/bodyschema/goal_result", "bodyschema_msgs/msg/GoalResult")], 3):
        inbox[topic] = Inbox()
        subs.append(session.declare_subscriber(topic_key(domain, topic, ros_type), inbox[topic]))
        own.append(session.liveliness().declare_token(
            token_key(domain, zid, 0, eid, "MS", "zenoh_peer", topic, ros_type)))

    node = start_node(node_cmd)
    try:
        t0 = time.monotonic()

        def all_found():
            with tlock:
                f = node_tokens(tokens, domain)
            return f if all(w in f for w in WANTED) else None

        found = wait_for(all_found, 30, node)
        if not found:
            with tlock:
                out["error"] = f"the node's tokens did not all appear: {sorted(tokens)}"
            return
        out["discovery_s"] = time.monotonic() - t0
        out["node_tokens"] = sorted(found.values())
        out["token_errors"] = check_tokens(found, domain)
        # Goals start from this posture; the node takes it before the goals (one link, in order).
        header = Header(stamp=unique_stamp(), frame_id=sc["frame"])
        js.put(JointState(header=header, name=sc["joint_names"], position=sc["posture"],
                          velocity=[], effort=[]).serialize())
        time.sleep(0.05)
        answers, latency_ms = [], []
        for t in sc["targets"]:
            stamp = unique_stamp()
            n = len(inbox["/bodyschema/joint_trajectory"].snapshot())
            sent = time.monotonic_ns()
            goals.put(PointStamped(header=Header(stamp=stamp, frame_id=sc["frame"]),
                                   point=Point(x=t[0], y=t[1], z=t[2])).serialize())
            got = wait_for(lambda: inbox["/bodyschema/joint_trajectory"].snapshot()[n:], 10, node)
            if not got:
                out["error"] = f"no trajectory for the goal {t}"
                return
            payload, att, at = got[0]
            tr = JointTrajectory.deserialize(payload)
            if stamp_key(tr.header.stamp) != stamp_key(stamp):
                out["error"] = "a trajectory for another goal"
                return
            latency_ms.append((at - sent) / 1e6)
            answers.append(trajectory_summary(tr))
        out["answers"] = answers
        out["latency_ms"] = latency_ms
        # An unreachable goal is answered with a result and no motion; a payload that is not
        # CDR is dropped and logged.
        far = unique_stamp()
        goals.put(PointStamped(header=Header(stamp=far, frame_id=sc["frame"]),
                               point=Point(x=5.0, y=5.0, z=5.0)).serialize())
        goals.put(b"\x00\x07not cdr")

        def far_result():
            for payload, _, _ in inbox["/bodyschema/goal_result"].snapshot():
                r = GoalResult.deserialize(payload)
                if stamp_key(r.header.stamp) == stamp_key(far):
                    return r
            return None

        r = wait_for(far_result, 10, node)
        if r is None:
            out["error"] = "no goal result for the unreachable goal"
            return
        out["far_result"] = {"plan": r.plan, "field": r.field, "reason": r.reason,
                             "goal_topic": r.goal_topic}
        results = [GoalResult.deserialize(p) for p, _, _ in inbox["/bodyschema/goal_result"].snapshot()]
        out["results_plans"] = [r.plan for r in results]
        out["results_send_s"] = [r.send_s for r in results]
        # The node's attachments: sequence numbers from 1, recent source times, one GID per
        # publisher.
        checks = {}
        for topic in ("/bodyschema/joint_trajectory", "/bodyschema/goal_result"):
            atts = [decode_attachment(a) for _, a, _ in inbox[topic].snapshot()]
            checks[topic] = {
                "decoded": all(a is not None for a in atts),
                "sequence": [a[0] for a in atts if a],
                "gids": sorted({a[2].hex() for a in atts if a}),
                # rmw_zenoh's GID: the XXH3-128 of the publisher's liveliness token.
                "gid_of_token": gid(found[("MP", topic)]).hex(),
                "time_within_s": max(abs(a[1] - time.time_ns()) for a in atts if a) / 1e9,
            }
        out["attachments"] = checks
        out["trajectory_count"] = len(inbox["/bodyschema/joint_trajectory"].snapshot())
    finally:
        finish(node, out)
        del subs, graph, own
        session.close()


def main():
    sc, node_cmd, domain = command_line()
    out = {"error": None}
    try:
        run(sc, node_cmd, domain, out)
    except Exception as e:  # the test shows what went wrong, with the node's log
        out["error"] = f"{type(e).__name__}: {e}"
        print(json.dumps(out))


if __name__ == "__main__":
    main()
