#!/usr/bin/env python3
"""A ros2_control joint_trajectory_controller's FollowJointTrajectory action server, and the client
of the bodyschema node that sends it goals, played by Eclipse Cyclone DDS (PyPI `cyclonedds`):
control_msgs/action/FollowJointTrajectory under ROS 2's DDS names (`rq/<action>/_action/send_goalRequest`,
`rt/<action>/_action/feedback`, ...), each service payload led by rmw_cyclonedds's request header.

It starts the node (the command after `--`), waits until every endpoint matches, runs the
scenario's steps (joint states, goals, cancel requests) one at a time and collects each goal's
bodyschema_msgs/msg/GoalResult. The server checks every goal the node sends it (joint names,
times increasing, positions within the limits, the start at the heard posture, a zero stamp),
then behaves as the step says: `succeed` (feedback, then SUCCEEDED), `abort` (feedback, then
ABORTED with the step's error_code and error_string), `reject`, `hang` (accepts, never ends), or
`fast` (SUCCEEDED at once, for the latency). With "server": false there is no server at all.
It prints one JSON object: each step's result and what the server saw, the latencies (µs) from
the goal's write to the server's take of the action goal, the node's log and exit code.

    action_peer.py SCENARIO.json -- bodyschema ros2 icub --exact --follow-joint-trajectory /arm/follow_joint_trajectory

SCENARIO: {"joint_names": [...], "limits": [[lo, hi], ...], "frame": "...", "action": "...",
           "server": true, "warmup": {"posture": [...], "target": [x, y, z]}, "steps": [{"name": ..., "kind": "joint_state" |
           "goal" | "pose_goal" | "cancel", ...}, ...], "latency": {"targets": [...]}}
"""

import math
import signal
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int8, int32, int64, sequence, uint8, uint16, uint32, uint64
from cyclonedds.util import duration

from ros2_peer_common import (Duration, GoalResult, Header, JointState, JointTrajectory, JointTrajectoryPoint, Point,
                              PointStamped, Pose, PoseStamped, Quaternion, Time, Transform, Twist, any_sample,
                              command_line, discover, finish, latched_qos, nan_for_null, reader, reliable_qos,
                              stamp_key, start_node, to_ns, unique_stamp, writer)


@dataclass
class Empty(IdlStruct, typename="std_msgs::msg::dds_::Empty_"):
    structure_needs_at_least_one_member: uint8


@dataclass
class UUID(IdlStruct, typename="unique_identifier_msgs::msg::dds_::UUID_"):
    uuid: array[uint8, 16]


@dataclass
class JointTolerance(IdlStruct, typename="control_msgs::msg::dds_::JointTolerance_"):
    name: str
    position: float64
    velocity: float64
    acceleration: float64


@dataclass
class JointComponentTolerance(IdlStruct, typename="control_msgs::msg::dds_::JointComponentTolerance_"):
    joint_name: str
    component: uint16
    position: float64
    velocity: float64
    acceleration: float64


@dataclass
class MultiDOFJointTrajectoryPoint(IdlStruct,
                                   typename="trajectory_msgs::msg::dds_::MultiDOFJointTrajectoryPoint_"):
    transforms: sequence[Transform]
    velocities: sequence[Twist]
    accelerations: sequence[Twist]
    time_from_start: Duration


@dataclass
class MultiDOFJointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::MultiDOFJointTrajectory_"):
    header: Header
    joint_names: sequence[str]
    points: sequence[MultiDOFJointTrajectoryPoint]


@dataclass
class FJTGoal(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_Goal_"):
    trajectory: JointTrajectory
    multi_dof_trajectory: MultiDOFJointTrajectory
    path_tolerance: sequence[JointTolerance]
    component_path_tolerance: sequence[JointComponentTolerance]
    goal_tolerance: sequence[JointTolerance]
    component_goal_tolerance: sequence[JointComponentTolerance]
    goal_time_tolerance: Duration


@dataclass
class FJTResult(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_Result_"):
    error_code: int32
    error_string: str


@dataclass
class FJTFeedback(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_Feedback_"):
    header: Header
    joint_names: sequence[str]
    desired: JointTrajectoryPoint
    actual: JointTrajectoryPoint
    error: JointTrajectoryPoint
    multi_dof_joint_names: sequence[str]
    multi_dof_desired: MultiDOFJointTrajectoryPoint
    multi_dof_actual: MultiDOFJointTrajectoryPoint
    multi_dof_error: MultiDOFJointTrajectoryPoint


# rmw_cyclonedds's request header (the client's 64-bit id, the request's sequence number) leads
# each service payload; the reply echoes it.
@dataclass
class SendGoalRequest(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_SendGoal_Request_"):
    client_guid: uint64
    sequence_number: int64
    goal_id: UUID
    goal: FJTGoal


@dataclass
class SendGoalResponse(IdlStruct,
                       typename="control_msgs::action::dds_::FollowJointTrajectory_SendGoal_Response_"):
    client_guid: uint64
    sequence_number: int64
    accepted: bool
    stamp: Time


@dataclass
class GetResultRequest(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_GetResult_Request_"):
    client_guid: uint64
    sequence_number: int64
    goal_id: UUID


@dataclass
class GetResultResponse(IdlStruct,
                        typename="control_msgs::action::dds_::FollowJointTrajectory_GetResult_Response_"):
    client_guid: uint64
    sequence_number: int64
    status: int8
    result: FJTResult


@dataclass
class FeedbackMessage(IdlStruct, typename="control_msgs::action::dds_::FollowJointTrajectory_FeedbackMessage_"):
    goal_id: UUID
    feedback: FJTFeedback


@dataclass
class GoalInfo(IdlStruct, typename="action_msgs::msg::dds_::GoalInfo_"):
    goal_id: UUID
    stamp: Time


@dataclass
class GoalStatus(IdlStruct, typename="action_msgs::msg::dds_::GoalStatus_"):
    goal_info: GoalInfo
    status: int8


@dataclass
class GoalStatusArray(IdlStruct, typename="action_msgs::msg::dds_::GoalStatusArray_"):
    status_list: sequence[GoalStatus]


@dataclass
class CancelGoalRequest(IdlStruct, typename="action_msgs::srv::dds_::CancelGoal_Request_"):
    client_guid: uint64
    sequence_number: int64
    goal_info: GoalInfo


@dataclass
class CancelGoalResponse(IdlStruct, typename="action_msgs::srv::dds_::CancelGoal_Response_"):
    client_guid: uint64
    sequence_number: int64
    return_code: int8
    goals_canceling: sequence[GoalInfo]


# action_msgs/msg/GoalStatus's values.
ACCEPTED, EXECUTING, SUCCEEDED, CANCELED, ABORTED = 1, 2, 4, 5, 6
# How many feedback messages a `succeed` or `abort` goal gets, and the position error (rad) the
# third joint shows in them.
FEEDBACK = 3
FEEDBACK_ERROR = 0.02


def empty_point() -> JointTrajectoryPoint:
    return JointTrajectoryPoint([], [], [], [], Duration(0, 0))


def empty_multi_point() -> MultiDOFJointTrajectoryPoint:
    return MultiDOFJointTrajectoryPoint([], [], [], Duration(0, 0))


class Server:
    """The action's server side: checks each goal, answers it as its step asks."""

    def __init__(self, dp, action, qos, status_qos, scenario):
        base = action.rstrip("/")

        def name(prefix, suffix):
            return f"{prefix}{base}/_action/{suffix}"

        self.r_goal = reader(dp, name("rq", "send_goalRequest"), SendGoalRequest, qos)
        self.w_goal = writer(dp, name("rr", "send_goalReply"), SendGoalResponse, qos)
        self.r_result = reader(dp, name("rq", "get_resultRequest"), GetResultRequest, qos)
        self.w_result = writer(dp, name("rr", "get_resultReply"), GetResultResponse, qos)
        self.r_cancel = reader(dp, name("rq", "cancel_goalRequest"), CancelGoalRequest, qos)
        self.w_cancel = writer(dp, name("rr", "cancel_goalReply"), CancelGoalResponse, qos)
        self.w_feedback = writer(dp, name("rt", "feedback"), FeedbackMessage, qos)
        self.w_status = writer(dp, name("rt", "status"), GoalStatusArray, status_qos)
        self.names = scenario["joint_names"]
        self.limits = scenario["limits"]
        self.posture = None
        self.behaviours = []  # what to do with the next goals, in order
        self.goals = {}  # goal id (hex) -> its record
        self.waiting = {}  # goal id -> result requests not answered yet
        self.unexpected = []
        self.cancels = []
        self.received = []  # (perf_counter_ns at take, goal id) for each goal

    def endpoints(self):
        return [self.r_goal, self.w_goal, self.r_result, self.w_result, self.r_cancel, self.w_cancel,
                self.w_feedback, self.w_status]

    def attach(self, ws):
        for r in (self.r_goal, self.r_result, self.r_cancel):
            any_sample(ws, r)

    def check(self, goal):
        """What is wrong with the trajectory of a goal, in words."""
        t = goal.trajectory
        problems = []
        if list(t.joint_names) != self.names:
            problems.append(f"joint names {list(t.joint_names)}")
        if to_ns(t.header.stamp) != 0:
            problems.append("a non-zero header stamp: the controller would start it then, not now")
        if not t.points:
            problems.append("no points")
        last = -1
        for i, p in enumerate(t.points):
            if to_ns(p.time_from_start) <= last:
                problems.append(f"point {i}: time_from_start does not increase")
                break
            last = to_ns(p.time_from_start)
            if len(p.positions) != len(self.names):
                problems.append(f"point {i}: {len(p.positions)} positions")
                break
            for j, (q, (lo, hi)) in enumerate(zip(p.positions, self.limits)):
                if not (lo - 1e-9 <= q <= hi + 1e-9):
                    problems.append(f"point {i}: {self.names[j]} = {q} outside [{lo}, {hi}]")
                    break
        if self.posture is not None and t.points:
            if any(abs(a - b) > 1e-9 for a, b in zip(t.points[0].positions, self.posture)):
                problems.append("the first point is not the heard posture")
        if goal.multi_dof_trajectory.joint_names or goal.multi_dof_trajectory.points:
            problems.append("a multi-DOF trajectory")
        return problems

    def status(self, gid, code):
        rec = self.goals[gid]
        rec["status"] = code
        self.w_status.write(GoalStatusArray([
            GoalStatus(GoalInfo(UUID(list(bytes.fromhex(g))), Time(0, 0)), r["status"])
            for g, r in self.goals.items()]))

    def finish_goal(self, gid, status, code=0, text=""):
        rec = self.goals[gid]
        rec["result"] = (status, code, text)
        self.status(gid, status)
        for req in self.waiting.pop(gid, []):
            self.reply_result(req, rec)

    def reply_result(self, req, rec):
        status, code, text = rec["result"]
        self.w_result.write(GetResultResponse(req.client_guid, req.sequence_number, status,
                                              FJTResult(code, text)))

    def serve(self):
        for s in self.r_goal.take(N=16):
            if not isinstance(s, SendGoalRequest):
                continue  # the node gone: no data, only a state change
            self.received.append((time.perf_counter_ns(), bytes(s.goal_id.uuid).hex()))
            gid = bytes(s.goal_id.uuid).hex()
            behaviour = self.behaviours.pop(0) if self.behaviours else None
            if behaviour is None:
                self.unexpected.append(f"an action goal no step expected ({gid})")
                behaviour = {"server": "reject"}
            t = s.goal.trajectory
            rec = {
                "goal_id": gid, "status": ACCEPTED, "problems": self.check(s.goal),
                "points": len(t.points),
                "last": list(t.points[-1].positions) if t.points else [],
                "last_t_ns": to_ns(t.points[-1].time_from_start) if t.points else 0,
                "step": behaviour.get("name"),
            }
            self.goals[gid] = rec
            behaviour["record"] = rec
            kind = behaviour["server"]
            accepted = kind != "reject"
            self.w_goal.write(SendGoalResponse(s.client_guid, s.sequence_number, accepted,
                                               unique_stamp()))
            if not accepted:
                rec["status"] = 0
                continue
            self.status(gid, EXECUTING)
            if kind in ("succeed", "abort"):
                for k in range(FEEDBACK):
                    p = t.points[min(len(t.points) - 1, (k + 1) * len(t.points) // FEEDBACK)]
                    err = [0.0] * len(self.names)
                    err[2] = FEEDBACK_ERROR * (k + 1) / FEEDBACK
                    actual = [q - e for q, e in zip(p.positions, err)]
                    fb = FJTFeedback(
                        Header(unique_stamp(), ""), list(t.joint_names),
                        JointTrajectoryPoint(list(p.positions), [], [], [], p.time_from_start),
                        JointTrajectoryPoint(actual, [], [], [], p.time_from_start),
                        JointTrajectoryPoint(err, [], [], [], p.time_from_start),
                        [], empty_multi_point(), empty_multi_point(), empty_multi_point())
                    self.w_feedback.write(FeedbackMessage(s.goal_id, fb))
                # The feedback goes out before the result, on its own topic: give it a lead.
                rec["done_at"] = time.monotonic() + 0.1
                rec["end"] = (SUCCEEDED, 0, "") if kind == "succeed" else (
                    ABORTED, behaviour["error_code"], behaviour["error_string"])
            elif kind == "fast":
                self.finish_goal(gid, SUCCEEDED)
        for s in self.r_result.take(N=16):
            if not isinstance(s, GetResultRequest):
                continue  # the node gone: no data, only a state change
            gid = bytes(s.goal_id.uuid).hex()
            rec = self.goals.get(gid)
            if rec is None:
                self.unexpected.append(f"a result request for an unknown goal {gid}")
                continue
            if "result" in rec:
                self.reply_result(s, rec)
            else:
                self.waiting.setdefault(gid, []).append(s)
        for s in self.r_cancel.take(N=16):
            if not isinstance(s, CancelGoalRequest):
                continue  # the node gone: no data, only a state change
            gid = bytes(s.goal_info.goal_id.uuid).hex()
            self.cancels.append(gid)
            known = gid in self.goals and "result" not in self.goals[gid]
            self.w_cancel.write(CancelGoalResponse(s.client_guid, s.sequence_number, 0 if known else 2,
                                                   [s.goal_info] if known else []))
            if known:
                self.finish_goal(gid, CANCELED)
        now = time.monotonic()
        for gid, rec in list(self.goals.items()):
            if "done_at" in rec and "result" not in rec and now >= rec["done_at"]:
                self.finish_goal(gid, *rec["end"])


def main() -> int:
    scenario, node_cmd, domain = command_line()
    # ROS 2's default QoS for topics and services: reliable, volatile, keep last 10.
    qos = reliable_qos()
    # An action's status topic: reliable, transient local, keep last 1.
    status_qos = latched_qos()
    node = start_node(node_cmd)
    out = {"steps": [], "latency_us": [], "send_s": [], "unexpected": [], "cancels": []}
    try:
        dp = DomainParticipant(domain)
        w_js = writer(dp, "rt/joint_states", JointState, qos)
        w_goal = writer(dp, "rt/bodyschema/goal", PointStamped, qos)
        w_pose = writer(dp, "rt/bodyschema/pose_goal", PoseStamped, qos)
        w_cancel = writer(dp, "rt/bodyschema/cancel", Empty, qos)
        r_res = reader(dp, "rt/bodyschema/goal_result", GoalResult, qos)
        server = Server(dp, scenario["action"], qos, status_qos, scenario) if scenario["server"] else None
        endpoints = [w_js, w_goal, w_pose, w_cancel, r_res] + (server.endpoints() if server else [])
        t0 = discover(node, endpoints, out)
        if t0 is None:
            return 0
        ws = WaitSet(dp)
        any_sample(ws, r_res)
        if server:
            server.attach(ws)
        results = {}
        arrived = {}

        def pump(until, wanted):
            """Serves the action and takes results until every stamp in `wanted` has one, or
            `until` (monotonic s) passes."""
            while True:
                if server:
                    server.serve()
                for s in r_res.take(N=16):
                    if not isinstance(s, GoalResult):
                        continue
                    results[stamp_key(s.header.stamp)] = s
                    arrived.setdefault(stamp_key(s.header.stamp), time.perf_counter_ns())
                if all(w in results for w in wanted):
                    return True
                left = until - time.monotonic()
                if left <= 0:
                    return False
                ws.wait(duration(seconds=min(left, 0.01)))

        def as_dict(r):
            return {
                "frame_id": r.header.frame_id, "goal_topic": r.goal_topic, "plan": r.plan,
                "field": r.field, "reason": r.reason, "send_s": r.send_s, "execution": r.execution,
                "action": r.action, "error_code": r.error_code, "error_string": r.error_string,
                "execution_reason": r.execution_reason, "feedback_count": r.feedback_count,
                "largest_error": r.largest_error, "largest_error_joint": r.largest_error_joint,
                # NaN is not JSON: no posterior reads as null.
                "expected_error_95": None if math.isnan(r.expected_error_95)
                else r.expected_error_95,
            }

        names, frame = scenario["joint_names"], scenario["frame"]

        def send_goal(step):
            stamp = unique_stamp()
            if step.get("server") and server:
                server.behaviours.append(step)
            nan = nan_for_null(step.get("target", [0, 0, 0]))
            sent = time.perf_counter_ns()
            if step["kind"] == "pose_goal":
                w_pose.write(PoseStamped(Header(stamp, step.get("frame", frame)),
                                         Pose(Point(*nan), Quaternion(0.0, 0.0, 0.0, 1.0))))
            else:
                w_goal.write(PointStamped(Header(stamp, step.get("frame", frame)), Point(*nan)))
            return stamp_key(stamp), sent

        def joint_state(step):
            values = nan_for_null(step["positions"])
            w_js.write(JointState(Header(unique_stamp(), ""), step["names"], values, [], []))
            if server and step.get("heard", True):
                server.posture = values[:len(names)]
            # Another topic than the goals': let the node take it first.
            time.sleep(0.2)

        # Until the node's writers have matched the server's readers too, a goal can be lost
        # (the node then times it out): send one until it is executed.
        if server and scenario.get("warmup"):
            t1 = time.monotonic()
            w = scenario["warmup"]
            joint_state({"names": names, "positions": w["posture"]})
            while True:
                step = {"name": "warmup", "kind": "goal", "target": w["target"], "server": "fast"}
                k, _ = send_goal(step)
                ok = pump(time.monotonic() + 5.0, [k])
                if ok and results[k].execution == 1:
                    break
                # Only a lost message is worth another try.
                if ok and results[k].execution != 4:
                    out["error"] = f"the warm-up goal was not executed: {as_dict(results[k])}"
                    return 0
                server.behaviours.clear()
                if node.poll() is not None or time.monotonic() - t1 > 30:
                    out["error"] = f"no goal executed after {time.monotonic() - t1:.1f} s"
                    return 0
            out["warmup_s"] = time.monotonic() - t1
        pending = []
        for step in scenario["steps"]:
            kind = step["kind"]
            if kind == "joint_state":
                joint_state(step)
                continue
            if kind == "cancel":
                w_cancel.write(Empty(0))
                continue
            k, sent = send_goal(step)
            rec = {"name": step["name"], "stamp": k, "sent": sent}
            out["steps"].append(rec)
            pending.append((k, rec, step))
            if step.get("wait", True):
                ok = pump(time.monotonic() + step.get("wait_s", 5.0), [p[0] for p in pending])
                for pk, prec, pstep in pending:
                    r = results.get(pk)
                    prec["result"] = as_dict(r) if r is not None else None
                    prec["server"] = pstep.get("record")
                pending = []
                if not ok:
                    continue
        pump(time.monotonic() + 3.0, [p[0] for p in pending])
        for pk, prec, pstep in pending:
            r = results.get(pk)
            prec["result"] = as_dict(r) if r is not None else None
            prec["server"] = pstep.get("record")
        # The time from a goal's write to the action goal's take by the server, one at a time.
        for t in scenario.get("latency", {}).get("targets", []):
            step = {"name": "latency", "kind": "goal", "target": t, "server": "fast"}
            before = len(server.received)
            k, sent = send_goal(step)
            if not pump(time.monotonic() + 5.0, [k]) or len(server.received) == before:
                out["unexpected"].append("a latency goal without its result or action goal")
                continue
            out["latency_us"].append((server.received[before][0] - sent) / 1e3)
            out["send_s"].append(results[k].send_s)
            if results[k].execution != 1:
                out["unexpected"].append(f"a latency goal not executed: {as_dict(results[k])}")
        # A motion running when the node is stopped: it cancels it and answers the goal.
        stop = scenario.get("stop_running")
        if server and stop:
            step = {"name": "stop", "kind": "goal", "target": stop, "server": "hang"}
            k, _ = send_goal(step)
            deadline = time.monotonic() + 5.0
            while "record" not in step and time.monotonic() < deadline:
                pump(time.monotonic() + 0.05, [])
            node.send_signal(signal.SIGINT)
            pump(time.monotonic() + 5.0, [k])
            # The cancel request comes on its own topic: give it time to arrive.
            pump(time.monotonic() + 0.3, [None])
            out["stop"] = {"result": as_dict(results[k]) if k in results else None,
                           "goal_id": step.get("record", {}).get("goal_id")}
        for rec in out["steps"]:
            k, sent = rec["stamp"], rec.pop("sent")
            rec["result_after_s"] = (arrived[k] - sent) / 1e9 if k in arrived else None
            rec["stamp"] = list(k)
        if server:
            out["unexpected"] += server.unexpected
            out["cancels"] = server.cancels
        return 0
    finally:
        finish(node, out)


if __name__ == "__main__":
    sys.exit(main())
