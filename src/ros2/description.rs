//! The robot's description from the ROS graph: the URDF text `robot_state_publisher` publishes
//! on `/robot_description` (std_msgs/String, reliable, transient local, keep last 1), read as a
//! late joiner reads it, so the node may start after the publisher.
//!
//! A description that does not load is logged with the reason and the node waits for the next
//! (robot_state_publisher publishes again when its `robot_description` parameter is set); with
//! none that loads by the deadline the node exits with an error naming the last reason.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};

use super::msg::StringMessage;
use super::{NodeConfig, context, dds};
use crate::error::{Error, Result};
use crate::logs::clip;

/// Where `robot_state_publisher` publishes the description.
pub const DEFAULT_TOPIC: &str = "/robot_description";

/// The ROS 2 name of topic `topic` (`/robot_description`, `/arm/robot_description`; a name
/// without a leading `/` is taken from the root namespace), or an error naming it.
pub fn topic_name(topic: &str) -> Result<Name> {
    let bad = |why: String| {
        Error::Invalid(format!(
            "--robot-description-topic '{}': {why}",
            clip(topic)
        ))
    };
    let rel = topic.strip_prefix('/').unwrap_or(topic);
    let (ns, base) = match rel.rsplit_once('/') {
        Some((ns, base)) => (format!("/{ns}"), base),
        None => ("/".to_string(), rel),
    };
    Name::new(&ns, base).map_err(|e| {
        bad(format!(
            "not a ROS 2 topic name ({e:?}): letters, digits and '_' between '/'"
        ))
    })
}

/// The description's QoS, as robot_state_publisher offers it: reliable, transient local, keep
/// last 1.
fn description_qos() -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(100)))
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
}

/// Waits on `topic` for a description that `accept` takes (it builds the body from the URDF
/// text), for at most `timeout` or until `stop` is set. Each one `accept` refuses is logged
/// with its reason; the error at the end names the topic, the time waited and the last reason.
pub fn wait_for<T>(
    cfg: &NodeConfig,
    topic: &str,
    timeout: Duration,
    stop: &AtomicBool,
    log: &mut dyn FnMut(&str),
    accept: &mut dyn FnMut(&str) -> Result<T>,
) -> Result<T> {
    let name = topic_name(topic)?;
    let context = context(cfg)?;
    let node_name = NodeName::new("/", &cfg.name).map_err(|e| dds("node name", e))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| dds("node", e))?;
    let qos = description_qos();
    let t = node
        .create_topic(&name, MessageTypeName::new("std_msgs", "String"), &qos)
        .map_err(|e| dds(topic, e))?;
    let sub = node
        .create_subscription::<StringMessage>(&t, Some(qos))
        .map_err(|e| dds(topic, e))?;
    log(&format!(
        "waiting up to {:.0} s for the robot's description on {topic} (domain {})",
        timeout.as_secs_f64(),
        cfg.domain_id
    ));
    let start = Instant::now();
    let mut last: Option<String> = None;
    while start.elapsed() < timeout {
        if stop.load(Ordering::SeqCst) {
            return Err(Error::Invalid(format!(
                "stopped while waiting for the robot's description on {topic}"
            )));
        }
        match sub.take() {
            Ok(Some((m, _))) => {
                let text = m.data;
                let loaded = if text.len() as u64 > crate::io::URDF_LIMIT {
                    Err(Error::Invalid(format!(
                        "{} bytes: a description is at most {} bytes",
                        text.len(),
                        crate::io::URDF_LIMIT
                    )))
                } else if text.trim().is_empty() {
                    Err(Error::Invalid("empty: no URDF in its data".into()))
                } else {
                    accept(&text)
                };
                match loaded {
                    Ok(t) => {
                        log(&format!(
                            "the robot's description from {topic}: {} bytes, after {:.2} s",
                            text.len(),
                            start.elapsed().as_secs_f64()
                        ));
                        return Ok(t);
                    }
                    Err(e) => {
                        let why = clip(&e.to_string()).to_string();
                        log(&format!(
                            "the description on {topic} does not load: {why}; waiting for another"
                        ));
                        last = Some(why);
                    }
                }
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => {
                let why = format!(
                    "cannot decode it as std_msgs/String ({})",
                    clip(&format!("{e:?}"))
                );
                log(&format!("dropped a message on {topic}: {why}"));
                last = Some(why);
            }
        }
    }
    let s = timeout.as_secs_f64();
    Err(Error::Invalid(match last {
        Some(why) => {
            format!("no description that loads on {topic} within {s:.0} s; the last one: {why}")
        }
        None => format!(
            "no description on {topic} within {s:.0} s (domain {}): is robot_state_publisher \
             running? Or give the robot (a built-in name, or --urdf FILE)",
            cfg.domain_id
        ),
    }))
}
