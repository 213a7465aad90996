//! RIHS01 type hashes (REP-2011), which rmw_zenoh puts in every topic's key expression: the
//! SHA-256 of a type's description, as JSON, with every type it refers to.
//!
//! The description follows rosidl_generator_type_description: `{"type_description": T,
//! "referenced_type_descriptions": [R...]}` with the referenced types sorted by name, each type
//! `{"type_name": "pkg/msg/Name", "fields": [...]}` and each field `{"name": n, "type":
//! {"type_id": i, "capacity": 0, "string_capacity": 0, "nested_type_name": t}}` (default values
//! left out), written as Python's `json.dumps` with separators `", "` and `": "`. Constants are
//! not fields and do not count. The node's types have no fixed arrays or bounded strings, so
//! both capacities are always 0.

/// A field's `type_id` (type_description_interfaces/msg/FieldType).
mod id {
    pub const NESTED: u8 = 1;
    pub const UINT8: u8 = 3;
    pub const INT32: u8 = 6;
    pub const UINT32: u8 = 7;
    pub const DOUBLE: u8 = 11;
    pub const STRING: u8 = 17;
    /// Added to a value type's id for its unbounded sequence (`float64[]`).
    pub const SEQUENCE: u8 = 144;
}

use id::*;

/// One type: its name and its fields (name, `type_id`, nested type's name or "").
struct Description {
    name: &'static str,
    fields: &'static [(&'static str, u8, &'static str)],
}

const TIME: &str = "builtin_interfaces/msg/Time";
const DURATION: &str = "builtin_interfaces/msg/Duration";
const HEADER: &str = "std_msgs/msg/Header";
const POINT: &str = "geometry_msgs/msg/Point";
const QUATERNION: &str = "geometry_msgs/msg/Quaternion";
const POSE: &str = "geometry_msgs/msg/Pose";
const POINT_TRAJ: &str = "trajectory_msgs/msg/JointTrajectoryPoint";

/// The types the node's zenoh transport speaks, field for field in their `.msg` order.
const TYPES: &[Description] = &[
    Description {
        name: TIME,
        fields: &[("sec", INT32, ""), ("nanosec", UINT32, "")],
    },
    Description {
        name: DURATION,
        fields: &[("sec", INT32, ""), ("nanosec", UINT32, "")],
    },
    Description {
        name: HEADER,
        fields: &[("stamp", NESTED, TIME), ("frame_id", STRING, "")],
    },
    Description {
        name: "std_msgs/msg/String",
        fields: &[("data", STRING, "")],
    },
    Description {
        name: POINT,
        fields: &[("x", DOUBLE, ""), ("y", DOUBLE, ""), ("z", DOUBLE, "")],
    },
    Description {
        name: QUATERNION,
        fields: &[
            ("x", DOUBLE, ""),
            ("y", DOUBLE, ""),
            ("z", DOUBLE, ""),
            ("w", DOUBLE, ""),
        ],
    },
    Description {
        name: POSE,
        fields: &[
            ("position", NESTED, POINT),
            ("orientation", NESTED, QUATERNION),
        ],
    },
    Description {
        name: "geometry_msgs/msg/PointStamped",
        fields: &[("header", NESTED, HEADER), ("point", NESTED, POINT)],
    },
    Description {
        name: "geometry_msgs/msg/PoseStamped",
        fields: &[("header", NESTED, HEADER), ("pose", NESTED, POSE)],
    },
    Description {
        name: "sensor_msgs/msg/JointState",
        fields: &[
            ("header", NESTED, HEADER),
            ("name", STRING + SEQUENCE, ""),
            ("position", DOUBLE + SEQUENCE, ""),
            ("velocity", DOUBLE + SEQUENCE, ""),
            ("effort", DOUBLE + SEQUENCE, ""),
        ],
    },
    Description {
        name: POINT_TRAJ,
        fields: &[
            ("positions", DOUBLE + SEQUENCE, ""),
            ("velocities", DOUBLE + SEQUENCE, ""),
            ("accelerations", DOUBLE + SEQUENCE, ""),
            ("effort", DOUBLE + SEQUENCE, ""),
            ("time_from_start", NESTED, DURATION),
        ],
    },
    Description {
        name: "trajectory_msgs/msg/JointTrajectory",
        fields: &[
            ("header", NESTED, HEADER),
            ("joint_names", STRING + SEQUENCE, ""),
            ("points", NESTED + SEQUENCE, POINT_TRAJ),
        ],
    },
    // ros2/bodyschema_msgs/msg/GoalResult.msg
    Description {
        name: "bodyschema_msgs/msg/GoalResult",
        fields: &[
            ("header", NESTED, HEADER),
            ("goal_topic", STRING, ""),
            ("plan", UINT8, ""),
            ("field", STRING, ""),
            ("reason", STRING, ""),
            ("send_s", DOUBLE, ""),
            ("execution", UINT8, ""),
            ("action", STRING, ""),
            ("error_code", INT32, ""),
            ("error_string", STRING, ""),
            ("execution_reason", STRING, ""),
            ("feedback_count", UINT32, ""),
            ("largest_error", DOUBLE, ""),
            ("largest_error_joint", STRING, ""),
            ("expected_error", DOUBLE, ""),
            ("expected_error_95", DOUBLE, ""),
            ("tolerance", DOUBLE, ""),
        ],
    },
];

fn find(name: &str) -> Option<&'static Description> {
    TYPES.iter().find(|d| d.name == name)
}

fn push_type(out: &mut String, d: &Description) {
    out.push_str(&format!("{{\"type_name\": \"{}\", \"fields\": [", d.name));
    for (i, (name, type_id, nested)) in d.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str(&format!(
            "{{\"name\": \"{name}\", \"type\": {{\"type_id\": {type_id}, \"capacity\": 0, \
             \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}"
        ));
    }
    out.push_str("]}");
}

/// The JSON whose SHA-256 is the type's hash; `None` for a type the node does not speak
/// (`pkg/msg/Name`).
pub fn description_json(name: &str) -> Option<String> {
    let top = find(name)?;
    let mut referenced = std::collections::BTreeSet::new();
    let mut queue: Vec<&str> = vec![name];
    while let Some(t) = queue.pop() {
        for &(_, _, nested) in find(t)?.fields {
            if !nested.is_empty() && referenced.insert(nested) {
                queue.push(nested);
            }
        }
    }
    let mut out = String::from("{\"type_description\": ");
    push_type(&mut out, top);
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, r) in referenced.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        push_type(&mut out, find(r)?);
    }
    out.push_str("]}");
    Some(out)
}

/// The type's RIHS01 hash as ROS 2 writes it (`RIHS01_` and 64 hex digits); `None` for a type
/// the node does not speak.
pub fn type_hash(name: &str) -> Option<String> {
    let json = description_json(name)?;
    let digest = sha2_const_stable::Sha256::new()
        .update(json.as_bytes())
        .finalize();
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Some(format!("RIHS01_{hex}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hashes ROS 2 (Jazzy and later) generates for these types: rosidl's generated
    /// `*__description.c` files carry them, and rmw_zenoh's key expressions end in them.
    #[test]
    fn type_hashes_are_the_ones_ros_2_publishes() {
        for (name, hash) in [
            (
                "std_msgs/msg/String",
                "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
            ),
            (
                TIME,
                "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
            ),
            (
                POINT,
                "6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
            ),
            (
                QUATERNION,
                "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
            ),
            (
                HEADER,
                "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
            ),
            (
                "geometry_msgs/msg/PointStamped",
                "4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897",
            ),
            (
                "sensor_msgs/msg/JointState",
                "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
            ),
            (
                "trajectory_msgs/msg/JointTrajectory",
                "179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
            ),
        ] {
            assert_eq!(
                type_hash(name).unwrap(),
                format!("RIHS01_{hash}"),
                "{name}: {}",
                description_json(name).unwrap()
            );
        }
    }

    #[test]
    fn every_referenced_type_is_described_and_unknown_types_have_no_hash() {
        for d in TYPES {
            assert!(type_hash(d.name).is_some(), "{}", d.name);
        }
        assert_eq!(type_hash("std_msgs/msg/Nothing"), None);
    }
}
