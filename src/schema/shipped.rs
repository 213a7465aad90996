//! Schemas shipped in the repository (`schemas/`), compiled in so no file or training is needed.

use super::file::Schema;
use crate::error::{Error, Result};

/// (name, file, bytes) of every shipped schema.
pub const SHIPPED: &[(&str, &str, &[u8])] = &[
    (
        "icub-right_arm_torso",
        "schemas/icub-right_arm_torso.safetensors",
        include_bytes!("../../schemas/icub-right_arm_torso.safetensors"),
    ),
    (
        "icub-right_arm_torso-whole-range",
        "schemas/icub-right_arm_torso-whole-range.safetensors",
        include_bytes!("../../schemas/icub-right_arm_torso-whole-range.safetensors"),
    ),
    (
        "icub-right_arm_torso-sin3",
        "schemas/icub-right_arm_torso-sin3.safetensors",
        include_bytes!("../../schemas/icub-right_arm_torso-sin3.safetensors"),
    ),
    (
        "staubli-tx90l-links",
        "schemas/staubli-tx90l-links.safetensors",
        include_bytes!("../../schemas/staubli-tx90l-links.safetensors"),
    ),
];

/// Load a shipped schema by name.
pub fn load(name: &str) -> Result<Schema> {
    let (_, file, bytes) = SHIPPED.iter().find(|(n, ..)| *n == name).ok_or_else(|| {
        Error::Invalid(format!(
            "no shipped schema '{name}'; shipped: {}",
            SHIPPED.iter().map(|s| s.0).collect::<Vec<_>>().join(", ")
        ))
    })?;
    Schema::from_bytes(bytes, file)
}
