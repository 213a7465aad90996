//! Target files: a CSV with a header and one goal per row, read with the file, line and column
//! of any bad cell named. Positions are in mm (as `bodyschema reach --targets` takes them).
//!
//! - Point goals: columns `<point>_x`, `<point>_y`, `<point>_z` per point pulled (or `x`, `y`,
//!   `z` when one point is pulled).
//! - Pose goals: `x`, `y`, `z` and either a quaternion `qw`, `qx`, `qy`, `qz` or an axis goal
//!   `axis` (`x`, `y` or `z`) with `toward_x`, `toward_y`, `toward_z`.

use std::path::Path;

use super::PoseGoal;
use crate::error::{Error, Result};
use crate::pmp::field::MAX_TARGET_MM;
use crate::pmp::orientation::Orientation;

/// The header's columns and the data lines (numbered from 1) of a targets CSV.
struct Table {
    cols: Vec<String>,
    rows: Vec<(usize, Vec<String>)>,
}

fn table(path: &Path) -> Result<Table> {
    let text = crate::io::read_text(path, crate::io::DATA_LIMIT, "targets file")?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: empty file (a header is needed)",
            path.display()
        ))
    })?;
    let split = |l: &str| l.split(',').map(|c| c.trim().to_string()).collect();
    let cols = split(header);
    let rows: Vec<(usize, Vec<String>)> = lines.map(|(n, l)| (n + 1, split(l))).collect();
    if rows.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no target rows",
            path.display()
        )));
    }
    Ok(Table { cols, rows })
}

impl Table {
    fn find(&self, name: &str) -> Option<usize> {
        self.cols.iter().position(|c| c == name)
    }
    /// Cell `c` of the row at `line`.
    fn cell<'a>(path: &Path, line: usize, cells: &'a [String], c: usize) -> Result<&'a str> {
        cells.get(c).map(String::as_str).ok_or_else(|| {
            Error::Invalid(format!(
                "{}, line {line}: only {} cells",
                path.display(),
                cells.len()
            ))
        })
    }
    /// Cell `c` of the row at `line`, a finite number within ±`max` (`what`: its unit and use).
    fn number(
        &self,
        path: &Path,
        line: usize,
        cells: &[String],
        c: usize,
        (max, what): (f64, &str),
    ) -> Result<f64> {
        let cell = Table::cell(path, line, cells, c)?;
        cell.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && v.abs() <= max)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{}, line {line}, column '{}': '{cell}' is not a finite number within \
                     ±{max:e}{what}",
                    path.display(),
                    self.cols[c]
                ))
            })
    }
}

/// Reads point goals: one row per goal, a target (mm) for each of `points`.
pub fn read_point_targets_mm(path: &Path, points: &[String]) -> Result<Vec<Vec<[f64; 3]>>> {
    let t = table(path)?;
    let mut idx = Vec::new();
    for p in points {
        for ax in ["x", "y", "z"] {
            let named = format!("{p}_{ax}");
            let i = t
                .find(&named)
                .or_else(|| if points.len() == 1 { t.find(ax) } else { None })
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "{}: no column '{named}'{} in the header [{}]",
                        path.display(),
                        if points.len() == 1 {
                            format!(" or '{ax}'")
                        } else {
                            String::new()
                        },
                        t.cols.join(", ")
                    ))
                })?;
            idx.push(i);
        }
    }
    t.rows
        .iter()
        .map(|(line, cells)| {
            idx.chunks(3)
                .zip(points)
                .map(|(chunk, p)| {
                    let mut v = [0.0; 3];
                    let what = format!(" mm for {p}");
                    for (k, &c) in chunk.iter().enumerate() {
                        v[k] = t.number(path, *line, cells, c, (MAX_TARGET_MM, &what))?;
                    }
                    Ok(v)
                })
                .collect()
        })
        .collect()
}

/// Reads pose goals, or `None` when the header names no orientation (a point-goal file).
pub fn read_pose_goals(path: &Path) -> Result<Option<Vec<PoseGoal>>> {
    let t = table(path)?;
    let quaternion = ["qw", "qx", "qy", "qz"].map(|c| t.find(c));
    let axis_cols = ["toward_x", "toward_y", "toward_z"].map(|c| t.find(c));
    let full = quaternion.iter().all(Option::is_some);
    let axis = t.find("axis").is_some() && axis_cols.iter().all(Option::is_some);
    if !full && !axis {
        return Ok(None);
    }
    if full && axis {
        return Err(Error::Invalid(format!(
            "{}: the header names both a quaternion (qw, qx, qy, qz) and an axis (axis, \
             toward_*): give one",
            path.display()
        )));
    }
    let position = ["x", "y", "z"].map(|c| t.find(c));
    let [Some(px), Some(py), Some(pz)] = position else {
        return Err(Error::Invalid(format!(
            "{}: a pose goal file needs the columns x, y, z (mm) beside its orientation; the \
             header is [{}]",
            path.display(),
            t.cols.join(", ")
        )));
    };
    let mut goals = Vec::with_capacity(t.rows.len());
    for (line, cells) in &t.rows {
        // Positions (mm) as far as a field may pull; the orientation's numbers within ±1e6.
        let mm = |c: usize| {
            t.number(path, *line, cells, c, (MAX_TARGET_MM, " mm"))
                .map(|v| v * 1e-3)
        };
        let num = |c: Option<usize>| t.number(path, *line, cells, c.expect("checked"), (1e6, ""));
        let position_m = [mm(px)?, mm(py)?, mm(pz)?];
        let orientation = if full {
            let q = [
                num(quaternion[0])?,
                num(quaternion[1])?,
                num(quaternion[2])?,
                num(quaternion[3])?,
            ];
            Orientation::quaternion(q)
        } else {
            let d = [num(axis_cols[0])?, num(axis_cols[1])?, num(axis_cols[2])?];
            let c = t.find("axis").expect("checked");
            let a = Table::cell(path, *line, cells, c)?;
            Orientation::parse(&format!("{a}:{},{},{}", d[0], d[1], d[2]))
        }
        .map_err(|e| Error::Invalid(format!("{}, line {line}: {e}", path.display())))?;
        goals.push(PoseGoal {
            position_m,
            orientation,
        });
    }
    Ok(Some(goals))
}
