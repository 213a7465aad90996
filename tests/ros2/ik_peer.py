#!/usr/bin/env python3
"""A MoveIt client of the node's IK service, played by Eclipse Cyclone DDS (PyPI `cyclonedds`):
moveit_msgs/srv/GetPositionIK under ROS 2's DDS names (`rq/compute_ikRequest`,
`rr/compute_ikReply`), each payload led by the request header rmw_cyclonedds puts there (the
client's 64-bit id and the request's sequence number, echoed in the reply).

It starts the node (the command after `--`), waits until both endpoints match, sends each case
of the scenario file one at a time, then the first case `repeat` more times for the round trip.
It prints one JSON object: each case's reply, the round trips (µs), the node's log and exit code.

    ik_peer.py SCENARIO.json -- bodyschema ros2 icub --exact --pose-goals

SCENARIO: {"cases": [{"name": ..., "frame": ..., "position": [x, y, z],
           "quaternion_xyzw": [x, y, z, w], "link": ..., "seed_names": [...],
           "seed": [...], "avoid_collisions": false}, ...], "repeat": N}
"""

import random
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, int64, sequence, uint8, uint32, uint64
from cyclonedds.util import duration

from ros2_peer_common import (Duration, Header, JointState, JointTrajectory, Point, Pose, PoseStamped,
                              Quaternion, Time, Transform, Twist, Vector3, any_sample, command_line, discover,
                              finish, nan_for_null, reader, reliable_qos, start_node, writer)


@dataclass
class Wrench(IdlStruct, typename="geometry_msgs::msg::dds_::Wrench_"):
    force: Vector3
    torque: Vector3


@dataclass
class Point32(IdlStruct, typename="geometry_msgs::msg::dds_::Point32_"):
    x: float32
    y: float32
    z: float32


@dataclass
class Polygon(IdlStruct, typename="geometry_msgs::msg::dds_::Polygon_"):
    points: sequence[Point32]


@dataclass
class MultiDOFJointState(IdlStruct, typename="sensor_msgs::msg::dds_::MultiDOFJointState_"):
    header: Header
    joint_names: sequence[str]
    transforms: sequence[Transform]
    twist: sequence[Twist]
    wrench: sequence[Wrench]


@dataclass
class ObjectType(IdlStruct, typename="object_recognition_msgs::msg::dds_::ObjectType_"):
    key: str
    db: str


@dataclass
class SolidPrimitive(IdlStruct, typename="shape_msgs::msg::dds_::SolidPrimitive_"):
    type: uint8
    dimensions: sequence[float64, 3]
    polygon: Polygon


@dataclass
class MeshTriangle(IdlStruct, typename="shape_msgs::msg::dds_::MeshTriangle_"):
    vertex_indices: array[uint32, 3]


@dataclass
class Mesh(IdlStruct, typename="shape_msgs::msg::dds_::Mesh_"):
    triangles: sequence[MeshTriangle]
    vertices: sequence[Point]


@dataclass
class Plane(IdlStruct, typename="shape_msgs::msg::dds_::Plane_"):
    coef: array[float64, 4]


@dataclass
class CollisionObject(IdlStruct, typename="moveit_msgs::msg::dds_::CollisionObject_"):
    header: Header
    pose: Pose
    id: str
    type: ObjectType
    primitives: sequence[SolidPrimitive]
    primitive_poses: sequence[Pose]
    meshes: sequence[Mesh]
    mesh_poses: sequence[Pose]
    planes: sequence[Plane]
    plane_poses: sequence[Pose]
    subframe_names: sequence[str]
    subframe_poses: sequence[Pose]
    operation: uint8


@dataclass
class AttachedCollisionObject(IdlStruct, typename="moveit_msgs::msg::dds_::AttachedCollisionObject_"):
    link_name: str
    object: CollisionObject
    touch_links: sequence[str]
    detach_posture: JointTrajectory
    weight: float64


@dataclass
class RobotState(IdlStruct, typename="moveit_msgs::msg::dds_::RobotState_"):
    joint_state: JointState
    multi_dof_joint_state: MultiDOFJointState
    attached_collision_objects: sequence[AttachedCollisionObject]
    is_diff: bool


@dataclass
class JointConstraint(IdlStruct, typename="moveit_msgs::msg::dds_::JointConstraint_"):
    joint_name: str
    position: float64
    tolerance_above: float64
    tolerance_below: float64
    weight: float64


@dataclass
class BoundingVolume(IdlStruct, typename="moveit_msgs::msg::dds_::BoundingVolume_"):
    primitives: sequence[SolidPrimitive]
    primitive_poses: sequence[Pose]
    meshes: sequence[Mesh]
    mesh_poses: sequence[Pose]


@dataclass
class PositionConstraint(IdlStruct, typename="moveit_msgs::msg::dds_::PositionConstraint_"):
    header: Header
    link_name: str
    target_point_offset: Vector3
    constraint_region: BoundingVolume
    weight: float64


@dataclass
class OrientationConstraint(IdlStruct, typename="moveit_msgs::msg::dds_::OrientationConstraint_"):
    header: Header
    orientation: Quaternion
    link_name: str
    absolute_x_axis_tolerance: float64
    absolute_y_axis_tolerance: float64
    absolute_z_axis_tolerance: float64
    parameterization: uint8
    weight: float64


@dataclass
class VisibilityConstraint(IdlStruct, typename="moveit_msgs::msg::dds_::VisibilityConstraint_"):
    target_radius: float64
    target_pose: PoseStamped
    cone_sides: int32
    sensor_pose: PoseStamped
    max_view_angle: float64
    max_range_angle: float64
    sensor_view_direction: uint8
    weight: float64


@dataclass
class Constraints(IdlStruct, typename="moveit_msgs::msg::dds_::Constraints_"):
    name: str
    joint_constraints: sequence[JointConstraint]
    position_constraints: sequence[PositionConstraint]
    orientation_constraints: sequence[OrientationConstraint]
    visibility_constraints: sequence[VisibilityConstraint]


@dataclass
class PositionIKRequest(IdlStruct, typename="moveit_msgs::msg::dds_::PositionIKRequest_"):
    group_name: str
    robot_state: RobotState
    constraints: Constraints
    avoid_collisions: bool
    ik_link_name: str
    pose_stamped: PoseStamped
    ik_link_names: sequence[str]
    pose_stamped_vector: sequence[PoseStamped]
    timeout: Duration


@dataclass
class MoveItErrorCodes(IdlStruct, typename="moveit_msgs::msg::dds_::MoveItErrorCodes_"):
    val: int32
    message: str
    source: str


# rmw_cyclonedds's request header leads the service's own fields in one CDR stream.
@dataclass
class GetPositionIKRequest(IdlStruct, typename="moveit_msgs::srv::dds_::GetPositionIK_Request_"):
    client_guid: uint64
    sequence_number: int64
    ik_request: PositionIKRequest


@dataclass
class GetPositionIKResponse(IdlStruct, typename="moveit_msgs::srv::dds_::GetPositionIK_Response_"):
    client_guid: uint64
    sequence_number: int64
    solution: RobotState
    error_code: MoveItErrorCodes


def empty_header() -> Header:
    return Header(Time(0, 0), "")


def request(case, guid, seq) -> GetPositionIKRequest:
    values = nan_for_null(case.get("seed", []))
    seed = JointState(empty_header(), case.get("seed_names", []), values, [], [])
    state = RobotState(seed, MultiDOFJointState(empty_header(), [], [], [], []), [], False)
    goal = PoseStamped(Header(Time(0, seq), case["frame"]),
                       Pose(Point(*case["position"]), Quaternion(*case["quaternion_xyzw"])))
    ik = PositionIKRequest(
        group_name="right_arm",
        robot_state=state,
        constraints=Constraints("", [], [], [], []),
        avoid_collisions=case.get("avoid_collisions", False),
        ik_link_name=case.get("link", ""),
        pose_stamped=goal,
        ik_link_names=[],
        pose_stamped_vector=[],
        timeout=Duration(0, 0),
    )
    return GetPositionIKRequest(guid, seq, ik)


def main() -> int:
    scenario, node_cmd, domain = command_line()
    # rmw_qos_profile_services_default: reliable, volatile, keep last 10.
    qos = reliable_qos()
    node = start_node(node_cmd)
    out = {"replies": [], "round_trip_us": [], "missing": 0}
    try:
        dp = DomainParticipant(domain)
        w = writer(dp, "rq/compute_ikRequest", GetPositionIKRequest, qos)
        r = reader(dp, "rr/compute_ikReply", GetPositionIKResponse, qos)
        t0 = discover(node, [w, r], out)
        if t0 is None:
            return 0
        ws = WaitSet(dp)
        cond = any_sample(ws, r)
        guid = random.getrandbits(64)
        seq = [0]

        def call(case, wait_s=5.0):
            """Sends one request; its reply (None after `wait_s`) and the round trip (µs)."""
            seq[0] += 1
            sent = time.perf_counter_ns()
            w.write(request(case, guid, seq[0]))
            deadline = time.monotonic() + wait_s
            while True:
                for s in r.take(N=16, condition=cond):
                    # Replies to other clients, or to an earlier request, are not ours.
                    if s.client_guid == guid and s.sequence_number == seq[0]:
                        return s, (time.perf_counter_ns() - sent) / 1e3
                left = deadline - time.monotonic()
                if left <= 0:
                    return None, None
                ws.wait(duration(seconds=left))

        # As a ROS 2 client waits for a service: our reader has matched the node's reply writer,
        # but that writer may not have matched our reader yet, and a volatile reply sent before
        # it has is lost. Ask until one answer comes back; these calls are not counted.
        t1 = time.monotonic()
        while call(scenario["cases"][0], wait_s=0.5)[0] is None:
            if node.poll() is not None or time.monotonic() - t1 > 30:
                out["error"] = f"no reply from the node after {time.monotonic() - t1:.1f} s"
                return 0
        out["service_ready_s"] = time.monotonic() - t0
        for case in scenario["cases"]:
            s, _ = call(case)
            if s is None:
                out["missing"] += 1
                out["replies"].append(None)
                continue
            out["replies"].append({
                "name": case["name"],
                "val": s.error_code.val,
                "message": s.error_code.message,
                "source": s.error_code.source,
                "names": list(s.solution.joint_state.name),
                "position": list(s.solution.joint_state.position),
                "frame_id": s.solution.joint_state.header.frame_id,
            })
        for _ in range(scenario.get("repeat", 0)):
            s, us = call(scenario["cases"][0])
            if s is None or s.error_code.val != 1:
                out["missing"] += 1
                continue
            out["round_trip_us"].append(us)
        return 0
    finally:
        finish(node, out)


if __name__ == "__main__":
    sys.exit(main())
