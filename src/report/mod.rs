//! Reports: the paper's tables and figures with our numbers beside the paper's, as Markdown +
//! CSV + SVG in a folder. Each `*_tables` module formats the typed results of an experiment in
//! [`crate::tasks::experiments`]; nothing here runs one.

pub mod act_tables;
pub mod assembly_tables;
pub mod chain_tables;
pub mod looks_recovery_tables;
pub mod looks_tables;
pub mod plot;
pub mod pose_precision_tables;
pub mod pose_tables;
pub mod reach_tables;
pub mod real_body_tables;
pub mod schema_tables;
pub mod world_looks_tables;
pub mod world_tables;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A folder reports are written into (each file atomically).
pub struct ReportDir {
    /// The folder's path.
    pub dir: PathBuf,
}

impl ReportDir {
    /// Creates the folder (and its parents) if it does not exist.
    pub fn create(dir: &Path) -> Result<ReportDir> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(ReportDir {
            dir: dir.to_path_buf(),
        })
    }
    /// The path of the file `name` in the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
    /// Writes `text` to the file `name` atomically; returns its path.
    pub fn write(&self, name: &str, text: &str) -> Result<PathBuf> {
        let p = self.path(name);
        crate::io::write_atomic(&p, text.as_bytes())?;
        Ok(p)
    }
}

/// A CSV table built row by row.
pub struct Csv {
    text: String,
}

impl Csv {
    /// A table with the given column names as its header line.
    pub fn new(header: &[&str]) -> Csv {
        Csv {
            text: header.join(",") + "\n",
        }
    }
    /// Appends a row; the cells must already be CSV-safe (no commas, quotes or newlines).
    pub fn row(&mut self, cells: &[String]) {
        self.text.push_str(&cells.join(","));
        self.text.push('\n');
    }
    /// The table's text, header included.
    pub fn finish(self) -> String {
        self.text
    }
}
