//! The followed schema's versions on disk: each one a file of its own, written atomically (a
//! temporary file beside it, synced, renamed, the folder synced), with a record of where it came
//! from. A version is never rewritten, so whatever a crash leaves, every version file is whole;
//! the record's hash tells a damaged one, and the latest whole one is where a restart resumes.
//!
//! A version file is one line of JSON (its [`VersionRecord`]), a newline, then the schema file's
//! bytes (safetensors, as `train` writes them); `hash` is the SHA-256 of those bytes. Versions are
//! ordered by `seq` alone (clocks may disagree between machines).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::schema::Schema;
use crate::schema::file::SchemaFile;
use crate::{Error, Result};

/// Where a version came from.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, schemars::JsonSchema)]
pub struct VersionRecord {
    /// Its number: one more than the latest before it.
    pub seq: u64,
    /// The version it was made from (absent for the first, learnt offline).
    pub parent: Option<u64>,
    /// When it was written (s since the Unix epoch, by the writer's clock; not used to order).
    pub time_s: f64,
    /// The robot the schema is of.
    pub robot: String,
    /// Observations taken since the first version, this one's included.
    pub observations: u64,
    /// Of those, the ones the schema absorbed (accepted by the follower).
    pub absorbed: u64,
    /// SHA-256 of the schema bytes (hex).
    pub hash: String,
    /// Why it was made: `start` (the schema the service was given), `observations`,
    /// `rollback to N`.
    pub reason: String,
    /// The ids of the observations taken since its parent: an instance that takes this version
    /// does not take them again.
    #[serde(default)]
    pub ids: Vec<String>,
}

/// A version: its record and its schema.
pub type Version = (VersionRecord, Schema);

/// The versions of one robot's schema in a folder.
#[derive(Debug, Clone)]
pub struct Versions {
    dir: PathBuf,
    robot: String,
    keep: usize,
}

/// The most versions a folder keeps by default: older ones are removed as new ones come.
pub const KEEP: usize = 256;

/// The largest version file read (a schema with its posterior is well under this).
const MAX_VERSION_BYTES: u64 = 64 << 20;

fn file_name(seq: u64) -> String {
    format!("v{seq:012}.bsv")
}

fn seq_of(name: &str) -> Option<u64> {
    let digits = name.strip_prefix('v')?.strip_suffix(".bsv")?;
    (digits.len() == 12 && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

/// A version file's record line, unchecked (`None` when it has none): cheap, for deciding whether
/// the rest is worth checking.
pub fn record_of(bytes: &[u8]) -> Option<VersionRecord> {
    let line = bytes.split(|b| *b == b'\n').next()?;
    serde_json::from_slice(line).ok()
}

fn sha256_hex(bytes: &[u8]) -> String {
    sha2_const_stable::Sha256::new()
        .update(bytes)
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl Versions {
    /// The versions of `robot`'s schema in `dir` (made if missing). Temporary files a killed
    /// writer left are removed.
    pub fn open(dir: &Path, robot: &str) -> Result<Versions> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let meta = std::fs::metadata(dir).map_err(|e| Error::io(dir, e))?;
        if !meta.is_dir() {
            return Err(Error::Invalid(format!("{}: not a folder", dir.display())));
        }
        for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
            let entry = entry.map_err(|e| Error::io(dir, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(".v") && name.contains(".bsv.tmp-") {
                let _ = std::fs::remove_file(entry.path());
            }
        }
        Ok(Versions {
            dir: dir.to_path_buf(),
            robot: robot.to_string(),
            keep: KEEP,
        })
    }

    /// Keep at most `keep` versions (at least 1).
    pub fn keeping(mut self, keep: usize) -> Versions {
        self.keep = keep.max(1);
        self
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The version numbers present, in order.
    pub fn seqs(&self) -> Result<Vec<u64>> {
        let mut seqs = Vec::new();
        for entry in std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))? {
            let entry = entry.map_err(|e| Error::io(&self.dir, e))?;
            if let Some(s) = seq_of(&entry.file_name().to_string_lossy()) {
                seqs.push(s);
            }
        }
        seqs.sort_unstable();
        Ok(seqs)
    }

    /// Version `seq`, checked: whole (its hash), of this robot, a schema that parses.
    pub fn load(&self, seq: u64) -> Result<Version> {
        let (path, bytes) = self.bytes(seq)?;
        let (record, schema) = self.parse(&bytes, &path.display().to_string())?;
        if record.seq != seq {
            return Err(Error::Invalid(format!(
                "{}: holds version {}, not {seq}",
                path.display(),
                record.seq
            )));
        }
        Ok((record, schema))
    }

    /// Version `seq`'s file: its path and bytes, unchecked.
    pub fn bytes(&self, seq: u64) -> Result<(PathBuf, Vec<u8>)> {
        let path = self.dir.join(file_name(seq));
        let bytes = crate::io::read_limited(&path, MAX_VERSION_BYTES, "schema version")?;
        Ok((path, bytes))
    }

    /// A version file's bytes (from this folder, or sent by another instance; `from` names
    /// them in errors), checked: whole, of this robot, a schema that parses.
    pub fn parse(&self, bytes: &[u8], from: &str) -> Result<Version> {
        let bad = |why: String| Error::Invalid(format!("{from}: {why}"));
        let split = bytes
            .iter()
            .position(|b| *b == b'\n')
            .ok_or_else(|| bad("no version record line".into()))?;
        let record: VersionRecord = serde_json::from_slice(&bytes[..split])
            .map_err(|e| bad(format!("version record: {e}")))?;
        let body = &bytes[split + 1..];
        if sha256_hex(body) != record.hash {
            return Err(bad("damaged: its schema bytes do not match its hash".into()));
        }
        if record.robot != self.robot {
            return Err(bad(format!(
                "a schema version of robot '{}', not of '{}' (this service's robot)",
                record.robot, self.robot
            )));
        }
        let file = SchemaFile::parse(body, from)?;
        if file.schema.meta.robot != self.robot {
            return Err(bad(format!(
                "its schema is of robot '{}', not of '{}'",
                file.schema.meta.robot, self.robot
            )));
        }
        Ok((record, file.schema))
    }

    /// Keeps a version another instance made, as it made it (its bytes checked by
    /// [`Versions::parse`] first); one already here is left as it is.
    pub fn keep(&self, bytes: &[u8], from: &str) -> Result<Version> {
        let (record, schema) = self.parse(bytes, from)?;
        let path = self.dir.join(file_name(record.seq));
        if !path.exists() {
            self.write(&path, &[bytes])?;
        }
        Ok((record, schema))
    }

    /// Writes `parts` as the file `path` atomically and durably, then prunes the oldest.
    fn write(&self, path: &Path, parts: &[&[u8]]) -> Result<()> {
        let mut w = crate::io::AtomicWriter::create(path)?;
        for p in parts {
            w.write(p)?;
        }
        w.commit()?;
        // The rename itself is made durable by syncing the folder that holds it.
        if let Ok(d) = std::fs::File::open(&self.dir) {
            let _ = d.sync_all();
        }
        let seqs = self.seqs()?;
        if seqs.len() > self.keep {
            for old in &seqs[..seqs.len() - self.keep] {
                let _ = std::fs::remove_file(self.dir.join(file_name(*old)));
            }
        }
        Ok(())
    }

    /// The latest whole version, and the newer ones that are not (with why), newest first. A
    /// folder whose newest version is of another robot is refused, naming both.
    pub fn latest(&self) -> Result<(Option<Version>, Vec<String>)> {
        let seqs = self.seqs()?;
        if let Some(&newest) = seqs.last() {
            let (_, bytes) = self.bytes(newest)?;
            if let Some(r) = record_of(&bytes)
                && r.robot != self.robot
            {
                return Err(Error::Invalid(format!(
                    "{}: holds schema versions of robot '{}', not of '{}' (this service's \
                     robot); give each robot a folder of its own",
                    self.dir.display(),
                    r.robot,
                    self.robot
                )));
            }
        }
        let mut skipped = Vec::new();
        for seq in seqs.into_iter().rev() {
            match self.load(seq) {
                Ok(v) => return Ok((Some(v), skipped)),
                Err(e) => skipped.push(e.to_string()),
            }
        }
        Ok((None, skipped))
    }

    /// The records of the versions present, oldest first (damaged ones left out).
    pub fn records(&self) -> Result<Vec<VersionRecord>> {
        Ok(self
            .seqs()?
            .into_iter()
            .filter_map(|s| self.load(s).ok().map(|(r, _)| r))
            .collect())
    }

    /// Writes `schema` as version `seq` (made from `parent`); the oldest versions beyond
    /// [`Versions::keeping`] are then removed. On error nothing is written and the versions
    /// present stay as they were.
    pub fn save(
        &self,
        seq: u64,
        parent: Option<u64>,
        schema: &Schema,
        counts: (u64, u64),
        ids: &[String],
        reason: &str,
    ) -> Result<VersionRecord> {
        if schema.meta.robot != self.robot {
            return Err(Error::Invalid(format!(
                "a schema of robot '{}' cannot be a version of '{}'",
                schema.meta.robot, self.robot
            )));
        }
        let body = schema.to_bytes(&[], &[])?;
        let record = VersionRecord {
            seq,
            parent,
            time_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            robot: self.robot.clone(),
            observations: counts.0,
            absorbed: counts.1,
            hash: sha256_hex(&body),
            reason: reason.to_string(),
            ids: ids.to_vec(),
        };
        let path = self.dir.join(file_name(seq));
        if path.exists() {
            return Err(Error::Invalid(format!(
                "{}: version {seq} exists; a version is never rewritten",
                path.display()
            )));
        }
        let line = serde_json::to_string(&record).expect("a record serialises");
        self.write(&path, &[line.as_bytes(), b"\n", &body])?;
        Ok(record)
    }
}
