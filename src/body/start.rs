//! Where a body's reaches start unless told otherwise: one rule for every caller (the front door,
//! the command line, the service, task files), kept beside the iCub's posture in
//! [`crate::pmp::preset`].

pub use crate::pmp::preset::{default_start, is_icub};
