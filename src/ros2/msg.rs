//! The ROS 2 messages the node speaks, field for field in their `.msg` order (CDR needs nothing
//! more). `builtin_interfaces` Time and Duration come from ros2-client.

pub use ros2_client::builtin_interfaces::{Duration, Time};
use serde::{Deserialize, Serialize};

/// std_msgs/msg/Header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time the data is for (ROS time: s and ns).
    pub stamp: Time,
    /// The frame the data is in (on a goal the node reads an empty one as its root frame).
    pub frame_id: String,
}

/// sensor_msgs/msg/JointState.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame of the state.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Joint positions (rad, or m for a prismatic joint), in `name` order.
    pub position: Vec<f64>,
    /// Joint velocities (rad/s or m/s), in `name` order; may be empty.
    pub velocity: Vec<f64>,
    /// Joint efforts (N·m or N), in `name` order; may be empty.
    pub effort: Vec<f64>,
}

/// geometry_msgs/msg/Point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x coordinate (m).
    pub x: f64,
    /// y coordinate (m).
    pub y: f64,
    /// z coordinate (m).
    pub z: f64,
}

/// geometry_msgs/msg/PointStamped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointStamped {
    /// Stamp and frame of the point.
    pub header: Header,
    /// The point (m).
    pub point: Point,
}

/// geometry_msgs/msg/Quaternion (x, y, z, w: ROS's order).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x of the vector part.
    pub x: f64,
    /// y of the vector part.
    pub y: f64,
    /// z of the vector part.
    pub z: f64,
    /// The scalar part.
    pub w: f64,
}

/// geometry_msgs/msg/Pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position of the frame's origin (m).
    pub position: Point,
    /// Orientation of the frame, a unit quaternion.
    pub orientation: Quaternion,
}

/// geometry_msgs/msg/PoseStamped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// trajectory_msgs/msg/JointTrajectoryPoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    /// Joint positions (rad, or m for a prismatic joint), in `joint_names` order.
    pub positions: Vec<f64>,
    /// Joint velocities (rad/s or m/s); may be empty.
    pub velocities: Vec<f64>,
    /// Joint accelerations (rad/s² or m/s²); may be empty.
    pub accelerations: Vec<f64>,
    /// Joint efforts (N·m or N); may be empty.
    pub effort: Vec<f64>,
    /// Time of this point from the trajectory's start.
    pub time_from_start: Duration,
}

/// trajectory_msgs/msg/JointTrajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointTrajectory {
    /// Stamp and frame of the trajectory (the node's: its goal's stamp and the root frame).
    pub header: Header,
    /// The joints each point lists, in order.
    pub joint_names: Vec<String>,
    /// The trajectory's points, in time order.
    pub points: Vec<JointTrajectoryPoint>,
}

/// geometry_msgs/msg/TransformStamped: where `child_frame_id` is in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp of the transform and its parent frame.
    pub header: Header,
    /// The frame the transform places.
    pub child_frame_id: String,
    /// The child frame's pose in the parent frame.
    pub transform: Transform,
}

/// tf2_msgs/msg/TFMessage: what `/tf` and `/tf_static` carry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    /// The transforms, one per child frame.
    pub transforms: Vec<TransformStamped>,
}

/// std_msgs/msg/String: what `/robot_description` carries (the URDF's text).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StringMessage {
    /// The text.
    pub data: String,
}

// MoveIt's IK service, moveit_msgs/srv/GetPositionIK as Jazzy defines it (moveit_msgs 2.6), with
// every type it nests. Fields the node does not read are still declared: CDR carries no names,
// so a missing field would shift every later one.

/// geometry_msgs/msg/Vector3.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// geometry_msgs/msg/Transform.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation, a unit quaternion.
    pub rotation: Quaternion,
}

/// geometry_msgs/msg/Twist.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// geometry_msgs/msg/Wrench.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force (N).
    pub force: Vector3,
    /// Torque (N·m).
    pub torque: Vector3,
}

/// geometry_msgs/msg/Point32.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point32 {
    /// x coordinate (m).
    pub x: f32,
    /// y coordinate (m).
    pub y: f32,
    /// z coordinate (m).
    pub z: f32,
}

/// geometry_msgs/msg/Polygon.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Polygon {
    /// The polygon's corners.
    pub points: Vec<Point32>,
}

/// sensor_msgs/msg/MultiDOFJointState.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiDofJointState {
    /// Stamp and frame of the state.
    pub header: Header,
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Each joint's transform.
    pub transforms: Vec<Transform>,
    /// Each joint's velocity.
    pub twist: Vec<Twist>,
    /// Each joint's wrench.
    pub wrench: Vec<Wrench>,
}

/// object_recognition_msgs/msg/ObjectType.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectType {
    /// The object's key in its database.
    pub key: String,
    /// The database's parameters.
    pub db: String,
}

/// shape_msgs/msg/SolidPrimitive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolidPrimitive {
    /// BOX = 1, SPHERE, CYLINDER, CONE, PRISM.
    pub r#type: u8,
    /// The shape's dimensions (m), at most 3.
    pub dimensions: Vec<f64>,
    /// A prism's base.
    pub polygon: Polygon,
}

/// shape_msgs/msg/MeshTriangle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeshTriangle {
    /// Indices of the triangle's vertices (a fixed array: no length on the wire).
    pub vertex_indices: [u32; 3],
}

/// shape_msgs/msg/Mesh.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    /// The triangles, by vertex index.
    pub triangles: Vec<MeshTriangle>,
    /// The vertices (m).
    pub vertices: Vec<Point>,
}

/// shape_msgs/msg/Plane: ax + by + cz + d = 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// a, b, c, d (a fixed array).
    pub coef: [f64; 4],
}

/// moveit_msgs/msg/CollisionObject.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollisionObject {
    /// Stamp and frame of the object.
    pub header: Header,
    /// The object's pose.
    pub pose: Pose,
    /// The object's name.
    pub id: String,
    /// The object's type in a database.
    pub r#type: ObjectType,
    /// Solid primitives.
    pub primitives: Vec<SolidPrimitive>,
    /// Their poses.
    pub primitive_poses: Vec<Pose>,
    /// Meshes.
    pub meshes: Vec<Mesh>,
    /// Their poses.
    pub mesh_poses: Vec<Pose>,
    /// Planes.
    pub planes: Vec<Plane>,
    /// Their poses.
    pub plane_poses: Vec<Pose>,
    /// Named frames on the object.
    pub subframe_names: Vec<String>,
    /// Their poses.
    pub subframe_poses: Vec<Pose>,
    /// ADD = 0, REMOVE, APPEND, MOVE.
    pub operation: u8,
}

/// moveit_msgs/msg/AttachedCollisionObject.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AttachedCollisionObject {
    /// The link the object is attached to.
    pub link_name: String,
    /// The object.
    pub object: CollisionObject,
    /// Links the object may touch.
    pub touch_links: Vec<String>,
    /// The posture that lets the object go.
    pub detach_posture: JointTrajectory,
    /// The object's weight.
    pub weight: f64,
}

/// moveit_msgs/msg/RobotState.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobotState {
    /// Single-DOF joints.
    pub joint_state: JointState,
    /// Multi-DOF joints.
    pub multi_dof_joint_state: MultiDofJointState,
    /// Objects attached to the robot.
    pub attached_collision_objects: Vec<AttachedCollisionObject>,
    /// Whether this state is a difference from a current one.
    pub is_diff: bool,
}

/// moveit_msgs/msg/JointConstraint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointConstraint {
    /// The joint.
    pub joint_name: String,
    /// Its position.
    pub position: f64,
    /// Tolerance above the position.
    pub tolerance_above: f64,
    /// Tolerance below the position.
    pub tolerance_below: f64,
    /// The constraint's weight.
    pub weight: f64,
}

/// moveit_msgs/msg/BoundingVolume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoundingVolume {
    /// Solid primitives.
    pub primitives: Vec<SolidPrimitive>,
    /// Their poses.
    pub primitive_poses: Vec<Pose>,
    /// Meshes.
    pub meshes: Vec<Mesh>,
    /// Their poses.
    pub mesh_poses: Vec<Pose>,
}

/// moveit_msgs/msg/PositionConstraint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositionConstraint {
    /// Stamp and frame of the region.
    pub header: Header,
    /// The constrained link.
    pub link_name: String,
    /// The constrained point in the link's frame.
    pub target_point_offset: Vector3,
    /// Where the point must be.
    pub constraint_region: BoundingVolume,
    /// The constraint's weight.
    pub weight: f64,
}

/// moveit_msgs/msg/OrientationConstraint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrientationConstraint {
    /// Stamp and frame of the orientation.
    pub header: Header,
    /// The orientation.
    pub orientation: Quaternion,
    /// The constrained link.
    pub link_name: String,
    /// Tolerance about x (rad).
    pub absolute_x_axis_tolerance: f64,
    /// Tolerance about y (rad).
    pub absolute_y_axis_tolerance: f64,
    /// Tolerance about z (rad).
    pub absolute_z_axis_tolerance: f64,
    /// XYZ_EULER_ANGLES = 0, ROTATION_VECTOR = 1.
    pub parameterization: u8,
    /// The constraint's weight.
    pub weight: f64,
}

/// moveit_msgs/msg/VisibilityConstraint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VisibilityConstraint {
    /// Radius of the disc kept visible (m).
    pub target_radius: f64,
    /// The disc's pose.
    pub target_pose: PoseStamped,
    /// Sides of the cone's approximation.
    pub cone_sides: i32,
    /// The sensor's pose.
    pub sensor_pose: PoseStamped,
    /// Largest view angle (rad).
    pub max_view_angle: f64,
    /// Largest range angle (rad).
    pub max_range_angle: f64,
    /// SENSOR_Z = 0, SENSOR_Y, SENSOR_X.
    pub sensor_view_direction: u8,
    /// The constraint's weight.
    pub weight: f64,
}

/// moveit_msgs/msg/Constraints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Constraints {
    /// The set's name.
    pub name: String,
    /// Joint constraints.
    pub joint_constraints: Vec<JointConstraint>,
    /// Position constraints.
    pub position_constraints: Vec<PositionConstraint>,
    /// Orientation constraints.
    pub orientation_constraints: Vec<OrientationConstraint>,
    /// Visibility constraints.
    pub visibility_constraints: Vec<VisibilityConstraint>,
}

/// moveit_msgs/msg/PositionIKRequest.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PositionIkRequest {
    /// The planning group (the node drives one chain and takes any name).
    pub group_name: String,
    /// The seed: its joint state's positions start the reach.
    pub robot_state: RobotState,
    /// Constraints the solution must keep.
    pub constraints: Constraints,
    /// Whether the solution must be free of collisions.
    pub avoid_collisions: bool,
    /// The link that goes to `pose_stamped` (empty: the chain's tip).
    pub ik_link_name: String,
    /// The goal.
    pub pose_stamped: PoseStamped,
    /// Links for several goals at once.
    pub ik_link_names: Vec<String>,
    /// Their goals.
    pub pose_stamped_vector: Vec<PoseStamped>,
    /// How long the solver may take (zero: the node's default).
    pub timeout: Duration,
}

/// moveit_msgs/srv/GetPositionIK's request.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GetPositionIkRequest {
    /// The IK problem.
    pub ik_request: PositionIkRequest,
}

/// moveit_msgs/msg/MoveItErrorCodes (`message` and `source` since moveit_msgs 2.4, Jazzy's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoveItErrorCodes {
    /// One of the codes in [`error_code`].
    pub val: i32,
    /// Why, in words.
    pub message: String,
    /// Who answered.
    pub source: String,
}

/// MoveItErrorCodes' values the IK service answers with (moveit_msgs' msg/MoveItErrorCodes.msg).
pub mod error_code {
    /// Solved.
    pub const SUCCESS: i32 = 1;
    /// Anything else that went wrong.
    pub const FAILURE: i32 = 99999;
    /// The deadline passed.
    pub const TIMED_OUT: i32 = -6;
    /// Constraints the node cannot keep.
    pub const INVALID_GOAL_CONSTRAINTS: i32 = -16;
    /// A seed that is not finite or outside the limits.
    pub const INVALID_ROBOT_STATE: i32 = -17;
    /// A link that is not the chain's tip.
    pub const INVALID_LINK_NAME: i32 = -18;
    /// A goal in a frame the node does not know.
    pub const FRAME_TRANSFORM_FAILURE: i32 = -21;
    /// Collision avoidance asked of a node without a collision model.
    pub const COLLISION_CHECKING_UNAVAILABLE: i32 = -22;
    /// No posture reaches the goal.
    pub const NO_IK_SOLUTION: i32 = -31;
}

/// moveit_msgs/srv/GetPositionIK's response.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GetPositionIkResponse {
    /// The solution: the chain's joints at it.
    pub solution: RobotState,
    /// The outcome.
    pub error_code: MoveItErrorCodes,
}

impl ros2_client::Message for GetPositionIkRequest {}
impl ros2_client::Message for GetPositionIkResponse {}
