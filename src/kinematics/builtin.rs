//! Built-in robots: the description files of `robots/`, compiled into the binary.

use std::sync::Arc;

use super::model::Model;
use super::robot_file::RobotFile;
use crate::error::{Error, Result};

/// (file name, text) of every built-in robot.
pub const FILES: &[(&str, &str)] = &[
    ("robots/icub.toml", include_str!("../../robots/icub.toml")),
    (
        "robots/staubli-tx90l.toml",
        include_str!("../../robots/staubli-tx90l.toml"),
    ),
    (
        "robots/staubli-rx130b.toml",
        include_str!("../../robots/staubli-rx130b.toml"),
    ),
];

/// Every name a built-in robot answers to (`icub`, `icub-v2`, ...).
pub fn names() -> Vec<String> {
    FILES
        .iter()
        .filter_map(|(f, t)| RobotFile::parse(t, f).ok())
        .flat_map(|rf| rf.configurations())
        .collect()
}

/// Load a built-in robot by name; `name-variant` selects a variant of a file.
pub fn load(name: &str) -> Result<Arc<Model>> {
    for (file, text) in FILES {
        let rf = RobotFile::parse(text, file)?;
        if rf.name == name {
            return rf.build(None, file).map(Arc::new);
        }
        if let Some(v) = name
            .strip_prefix(rf.name.as_str())
            .and_then(|rest| rest.strip_prefix('-'))
            && rf.variants.iter().any(|s| s.name == v)
        {
            return rf.build(Some(v), file).map(Arc::new);
        }
    }
    Err(Error::UnknownRobot {
        name: name.to_string(),
        known: names().join(", "),
    })
}
