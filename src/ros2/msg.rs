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
