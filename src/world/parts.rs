//! The assembly's parts: how a world's gripper and its fuse and box are read
//! ([`PartsSpec`]), and the parts of a computed world ([`ComputedParts`]): there the fuse
//! hangs under the gripper that holds it, stops where the box's solid top or walls would stop
//! it, and falls straight down when let go. A computed world measures no force; a fuse pushed
//! against the rim rests on it, and the judge sees it off its seat.

use super::mjcf::Parts;
use super::{Seating, Watch};
use crate::error::{Error, Result};

/// How the gripper and the parts of a cell are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartsSpec {
    /// The knob's centre in the fuse's frame, where the gripper takes it (m).
    pub knob: [f64; 3],
    /// The gripper holds the knob this far under the hand's marker, along the world's
    /// vertical when it closes (m).
    pub gap: f64,
    /// The gripper catches a knob this close to where it holds (m).
    pub catch: f64,
    /// The fuse's height and radius (m).
    pub fuse_height: f64,
    /// The fuse's radius (m).
    pub fuse_radius: f64,
    /// The box's height (m).
    pub box_height: f64,
    /// The hole's depth and half side (m).
    pub hole_depth: f64,
    /// Half the hole's side (m).
    pub hole_half: f64,
}

/// The fuse and the box of a computed world, in its true base frame (m): their geometry is
/// the layout's, the gripper's the spec's.
#[derive(Debug, Clone)]
pub struct ComputedParts {
    layout: Parts,
    spec: PartsSpec,
    /// The fuse's centre; the fuse stays upright.
    fuse: [f64; 3],
    box_xy: [f64; 2],
    held: bool,
    watch: Watch,
}

impl ComputedParts {
    /// The parts of `layout` read as `spec` says, placed where `layout` puts them first.
    pub fn new(layout: Parts, spec: PartsSpec) -> Result<ComputedParts> {
        layout.validate("the computed world's parts")?;
        for (field, v) in [("gap", spec.gap), ("catch", spec.catch)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Invalid(format!(
                    "the computed world's gripper: {field} = {} is not a finite length",
                    crate::io::shown(v)
                )));
            }
        }
        let (fuse_at, box_at) = (layout.fuse_at, layout.box_at);
        let mut parts = ComputedParts {
            fuse: [0.0; 3],
            box_xy: layout.box_at,
            held: false,
            watch: Watch::default(),
            layout,
            spec,
        };
        parts.place(fuse_at, box_at);
        Ok(parts)
    }

    /// Stand the fuse and the box upright at these places on the table, the gripper open.
    pub fn place(&mut self, fuse_xy: [f64; 2], box_xy: [f64; 2]) {
        let t = self.layout.table_z;
        self.fuse = [fuse_xy[0], fuse_xy[1], t + 0.5 * self.layout.fuse_height];
        self.box_xy = box_xy;
        self.held = false;
        self.fall();
    }

    /// Back where the layout first put them.
    pub fn reset(&mut self) {
        self.place(self.layout.fuse_at, self.layout.box_at);
        self.watch = Watch::default();
    }

    /// Where the knob's centre is.
    pub fn knob(&self) -> [f64; 3] {
        let k = self.spec.knob;
        [
            self.fuse[0] + k[0],
            self.fuse[1] + k[1],
            self.fuse[2] + k[2],
        ]
    }

    /// Where the box's fiducial's centre is.
    pub fn fiducial(&self) -> [f64; 3] {
        let f = self.layout.fiducial;
        let top = self.layout.table_z + self.layout.box_size[2];
        [self.box_xy[0] + f[0], self.box_xy[1] + f[1], top + f[2]]
    }

    /// Close the gripper at `hand` (the hand's marker) or open it; whether it holds the fuse.
    pub fn grip(&mut self, close: bool, hand: [f64; 3]) -> bool {
        if !close {
            self.held = false;
            self.fall();
            return false;
        }
        let held = [hand[0], hand[1], hand[2] - self.spec.gap];
        let k = self.knob();
        let d = (0..3).map(|i| (k[i] - held[i]).powi(2)).sum::<f64>().sqrt();
        if d > self.spec.catch {
            return false;
        }
        self.held = true;
        self.follow(hand);
        true
    }

    /// The held fuse follows the hand at `hand`, down to whatever solid is under it.
    pub fn follow(&mut self, hand: [f64; 3]) {
        if !self.held {
            return;
        }
        let k = self.spec.knob;
        self.fuse = [
            hand[0] - k[0],
            hand[1] - k[1],
            hand[2] - self.spec.gap - k[2],
        ];
        let floor = self.floor_under();
        let bottom = self.fuse[2] - 0.5 * self.layout.fuse_height;
        if bottom < floor {
            // The fuse slips up in the gripper where the box or the table stops it.
            self.fuse[2] = floor + 0.5 * self.layout.fuse_height;
        }
    }

    /// The height of the solid under the fuse's footprint: the hole's floor when the fuse is
    /// inside the opening, the box's top when it overlaps the rest of it, else the table.
    fn floor_under(&self) -> f64 {
        let (l, r) = (&self.layout, self.layout.fuse_radius);
        let dx = self.fuse[0] - self.box_xy[0];
        let dy = self.fuse[1] - self.box_xy[1];
        let inside = dx.abs() <= l.hole_half - r && dy.abs() <= l.hole_half - r;
        let top = l.table_z + l.box_size[2];
        if inside {
            return top - l.hole_depth;
        }
        // The disc against the box's footprint.
        let ex = (dx.abs() - 0.5 * l.box_size[0]).max(0.0);
        let ey = (dy.abs() - 0.5 * l.box_size[1]).max(0.0);
        if ex.hypot(ey) < r { top } else { l.table_z }
    }

    /// A free fuse falls to the solid under it.
    fn fall(&mut self) {
        self.fuse[2] = self.floor_under() + 0.5 * self.layout.fuse_height;
    }

    /// Where the fuse sits against the hole.
    pub fn seating(&self) -> Seating {
        let bottom = [
            self.fuse[0] - self.box_xy[0],
            self.fuse[1] - self.box_xy[1],
            self.fuse[2] - 0.5 * self.layout.fuse_height - self.layout.table_z,
        ];
        let top = self.layout.box_size[2];
        Seating {
            depth: top - bottom[2],
            across: [bottom[0], bottom[1]],
            tilt_deg: 0.0,
            above_floor: bottom[2] - (top - self.layout.hole_depth),
        }
    }

    /// The first of the points `x` (`3·n` values) under the table's top (within its footprint)
    /// or inside the box, and which of the two it is in.
    pub fn touching(&self, x: &[f64]) -> Option<(usize, &'static str)> {
        let l = &self.layout;
        let top = l.table_z + l.box_size[2];
        x.chunks_exact(3).enumerate().find_map(|(k, p)| {
            let in_box = (p[0] - self.box_xy[0]).abs() < 0.5 * l.box_size[0]
                && (p[1] - self.box_xy[1]).abs() < 0.5 * l.box_size[1]
                && p[2] < top;
            let on_table = (p[0] - l.table_centre[0]).abs() < 0.5 * l.table_size[0]
                && (p[1] - l.table_centre[1]).abs() < 0.5 * l.table_size[1];
            if on_table && p[2] < l.table_z {
                Some((k, "table"))
            } else if in_box {
                Some((k, "fuse box"))
            } else {
                None
            }
        })
    }

    /// Count a step in which the robot touched something: `what`, the robot's part and the
    /// thing it touched.
    pub fn count_contact(&mut self, what: (String, &str)) {
        self.watch.robot_contacts += 1;
        if self.watch.first_robot_contact.is_none() {
            self.watch.first_robot_contact = Some((what.0, what.1.into()));
        }
    }

    /// Start watching afresh.
    pub fn reset_watch(&mut self) {
        self.watch = Watch::default();
    }

    /// What was watched since [`ComputedParts::reset_watch`].
    pub fn watch(&self) -> Watch {
        self.watch.clone()
    }
}
