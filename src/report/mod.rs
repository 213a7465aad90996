//! Reports: commands that regenerate the paper's tables and figures with our numbers beside the
//! paper's, as Markdown + CSV + SVG in a folder.

pub mod act_tables;
pub mod chain_tables;
pub mod plot;
pub mod pose_tables;
pub mod reach_tables;
pub mod real_tables;
pub mod schema_tables;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A folder reports are written into (each file atomically).
pub struct ReportDir {
    pub dir: PathBuf,
}

impl ReportDir {
    pub fn create(dir: &Path) -> Result<ReportDir> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(ReportDir {
            dir: dir.to_path_buf(),
        })
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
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
    pub fn new(header: &[&str]) -> Csv {
        Csv {
            text: header.join(",") + "\n",
        }
    }
    pub fn row(&mut self, cells: &[String]) {
        self.text.push_str(&cells.join(","));
        self.text.push('\n');
    }
    pub fn finish(self) -> String {
        self.text
    }
}
