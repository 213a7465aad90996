//! The followed schema's versions: the one the service starts from, one more each time
//! observations move it (saved before the next batch is taken), and a rollback to any kept one.

use std::sync::Arc;

use super::Engine;
use super::follow::Follow;
use crate::Result;
use crate::service::protocol::*;
use crate::service::versions::{VersionRecord, Versions};

impl Engine {
    /// Keep the followed schema's versions in `versions`: the latest whole one there replaces
    /// the schema the engine was built with (a restart resumes where it stopped); with none,
    /// that schema is saved as the first. Returns what was done, in words. Refused without a
    /// followed chain schema, or for a folder holding another robot's versions.
    pub fn keep_versions(&mut self, versions: Versions) -> Result<String> {
        let Some(follow) = &self.follow else {
            return Err(crate::Error::Invalid(
                "versions: this service's body is not a kinematic-chain schema followed from \
                 observations; there is nothing to version"
                    .into(),
            ));
        };
        let (latest, skipped) = versions.latest()?;
        let mut said = skipped
            .iter()
            .map(|s| format!("passed over {s}; "))
            .collect::<String>();
        let mut f = follow.lock().expect("follow lock");
        let record = match latest {
            Some((record, schema)) => {
                check_fits(&f, &schema, &record, &versions)?;
                f.reset_to(&schema, Some((record.observations, record.absorbed)))?;
                let configs = Engine::configs(&self.builder.clone().schema(schema))?;
                *self.configs.write().expect("configs lock") = Arc::new(configs);
                said += &format!(
                    "restored version {} ({}, {} observations absorbed) from {}",
                    record.seq,
                    record.reason,
                    record.absorbed,
                    versions.dir().display()
                );
                record
            }
            None => {
                let r = versions.save(1, None, f.schema(), f.counts(), &[], "start")?;
                said += &format!(
                    "saved the schema as version 1 in {}",
                    versions.dir().display()
                );
                r
            }
        };
        drop(f);
        *self.version.lock().expect("version lock") = Some(record);
        self.versions = Some(versions);
        Ok(said)
    }

    /// Saves what `f` follows as the next version; a failed save leaves the last good version
    /// the latest.
    pub(super) fn save_version(&self, f: &mut Follow, reason: &str) -> Result<()> {
        let Some(versions) = &self.versions else {
            return Ok(());
        };
        // The follow lock held by the caller orders every writer; the version's own lock is
        // taken only to read and to set it, never across the save, so that answers that name
        // their version do not wait for the disk.
        let parent = self.version().map(|r| r.seq);
        let seq = parent.map_or(1, |s| s + 1);
        let ids = f.take_unsaved_ids();
        let saved = versions.save(seq, parent, f.schema(), f.counts(), &ids, reason);
        if saved.is_err() {
            // They go into the next version that is saved.
            f.restore_unsaved_ids(ids);
        }
        let record = saved.map_err(|e| {
            crate::Error::Invalid(format!(
                "saving version {seq}: {e}; version {} is still the latest",
                parent.map_or("none".into(), |p| p.to_string())
            ))
        })?;
        *self.version.lock().expect("version lock") = Some(record);
        Ok(())
    }

    /// The file of the version the bodies now use, as another instance takes it ([`Engine::adopt`]).
    pub fn version_file(&self) -> Option<Vec<u8>> {
        let seq = self.version()?.seq;
        self.versions.as_ref()?.bytes(seq).ok().map(|(_, b)| b)
    }

    /// Takes a version another instance made (its file's bytes; `from` names it in errors)
    /// when it is newer than the one the bodies use: kept in this instance's folder as it was
    /// made, and followed from now on. `None` when it is not newer.
    pub fn adopt(&self, bytes: &[u8], from: &str) -> Result<Option<VersionRecord>> {
        let (Some(versions), Some(follow)) = (&self.versions, &self.follow) else {
            return Ok(None);
        };
        // Most versions that come are this instance's own or older: passed over unhashed.
        let current = self.version().map_or(0, |v| v.seq);
        if crate::service::versions::record_of(bytes).is_some_and(|r| r.seq <= current) {
            return Ok(None);
        }
        let (record, schema) = versions.parse(bytes, from)?;
        let mut f = follow.lock().expect("follow lock");
        if self.version().is_some_and(|v| v.seq >= record.seq) {
            return Ok(None);
        }
        check_fits(&f, &schema, &record, versions)?;
        let configs = Engine::configs(&self.builder.clone().schema(schema.clone()))?;
        versions.keep(bytes, from)?;
        f.reset_to(&schema, Some((record.observations, record.absorbed)))?;
        // What the version absorbed is not absorbed here again (a new leader's held ones).
        for id in &record.ids {
            f.remember(id);
        }
        *self.configs.write().expect("configs lock") = Arc::new(configs);
        *self.version.lock().expect("version lock") = Some(record.clone());
        Ok(Some(record))
    }

    /// The version the bodies now use (`None` when versions are not kept).
    pub fn version(&self) -> Option<VersionRecord> {
        self.version.lock().expect("version lock").clone()
    }

    /// The versions kept, oldest first.
    pub fn versions_reply(&self) -> std::result::Result<VersionsReply, FieldError> {
        let versions = self.versions.as_ref().ok_or_else(no_versions)?;
        let records = versions
            .records()
            .map_err(|e| FieldError::new("versions", e.to_string()))?;
        Ok(VersionsReply {
            current: self.version(),
            versions: records,
        })
    }

    /// Goes back to version `req.version`: it becomes a new version (one more than the latest,
    /// its parent the one gone back to) and the bodies follow it from now on.
    pub fn rollback(
        &self,
        req: &RollbackRequest,
    ) -> std::result::Result<VersionRecord, FieldError> {
        let versions = self.versions.as_ref().ok_or_else(no_versions)?;
        let follow = self.follow.as_ref().ok_or_else(no_versions)?;
        let (record, schema) = versions
            .load(req.version)
            .map_err(|e| FieldError::new("version", e.to_string()))?;
        let mut f = follow.lock().expect("follow lock");
        check_fits(&f, &schema, &record, versions)
            .map_err(|e| FieldError::new("version", e.to_string()))?;
        let failed = |e: crate::Error| FieldError::new("version", e.to_string());
        let configs =
            Engine::configs(&self.builder.clone().schema(schema.clone())).map_err(failed)?;
        f.reset_to(&schema, None).map_err(failed)?;
        *self.configs.write().expect("configs lock") = Arc::new(configs);
        let latest = versions
            .seqs()
            .map_err(failed)?
            .last()
            .copied()
            .max(self.version().map(|r| r.seq))
            .unwrap_or(0);
        let made = versions
            .save(
                latest + 1,
                Some(record.seq),
                f.schema(),
                f.counts(),
                &[],
                &format!("rollback to {}", record.seq),
            )
            .map_err(failed)?;
        *self.version.lock().expect("version lock") = Some(made.clone());
        Ok(made)
    }
}

fn no_versions() -> FieldError {
    FieldError::new(
        "versions",
        "this service keeps no versions (serve --versions DIR, with a chain schema)",
    )
}

/// A version must be of the schema followed: its joints and points.
fn check_fits(
    f: &Follow,
    schema: &crate::schema::Schema,
    record: &VersionRecord,
    versions: &Versions,
) -> Result<()> {
    if schema.meta.joints != f.joints() || schema.points() != f.points() {
        return Err(crate::Error::Invalid(format!(
            "{}: version {} is a schema of joints [{}] and points [{}]; this service follows \
             joints [{}] and points [{}]",
            versions.dir().display(),
            record.seq,
            schema.meta.joints.join(", "),
            schema.points().join(", "),
            f.joints().join(", "),
            f.points().join(", ")
        )));
    }
    Ok(())
}
