//! The Zenoh configuration the service and the ROS 2 node's rmw_zenoh transport share.

use crate::error::{Error, Result};

/// A Zenoh configuration: peer mode, the given listen and connect endpoints, multicast scouting
/// on or off. `base` (a Zenoh JSON5 configuration file) is read first when given.
pub fn zenoh_config(
    base: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
    multicast: bool,
) -> Result<zenoh::Config> {
    let mut c = match base {
        Some(f) => zenoh::Config::from_file(f)
            .map_err(|e| Error::Invalid(format!("zenoh configuration {}: {e}", f.display())))?,
        None => {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", "\"peer\"").map_err(zerr("mode"))?;
            c
        }
    };
    let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    if !listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(listen))
            .map_err(zerr("listen endpoints"))?;
    }
    if !connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(connect))
            .map_err(zerr("connect endpoints"))?;
    }
    if !multicast {
        c.insert_json5("scouting/multicast/enabled", "false")
            .map_err(zerr("scouting/multicast/enabled"))?;
    }
    Ok(c)
}

/// A Zenoh error as the crate's, naming what failed.
pub(crate) fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> Error {
    move |e| Error::Invalid(format!("zenoh {what}: {e}"))
}
