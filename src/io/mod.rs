//! Files we write are written atomically: to a temporary file beside the target, then renamed.
//! Only regular files are ever replaced, and the new file keeps the replaced one's permissions:
//! a symbolic link is followed to the file it names, a character device or FIFO (`/dev/null`,
//! `/dev/stdout`, a pipe) is written to as a stream, and anything else is refused.

use std::io::Write;
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

pub mod trajectory;

/// The temporary file `tmp` for replacing `file`, with `file`'s permissions when it exists (a
/// mode-600 file stays 600; set-id bits are not carried over to new content), else the
/// default's. Made new, never through a link left at `tmp`.
fn create_beside(tmp: &Path, file: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let mode = std::fs::metadata(file)
        .ok()
        .map(|m| m.permissions().mode() & 0o777);
    let open = || {
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            // Never wider than the file's own mode while it is written.
            .mode(mode.unwrap_or(0o666))
            .open(tmp)
    };
    let f = match open() {
        // One left by an earlier run of the same process id.
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            std::fs::remove_file(tmp)?;
            open()?
        }
        r => r?,
    };
    if let Some(mode) = mode {
        // The creation mode is cut by the umask; the replaced file's bits are set exactly.
        f.set_permissions(std::fs::Permissions::from_mode(mode))?;
    }
    Ok(f)
}

/// Where a write to `path` goes.
enum Target {
    /// A regular file, or none yet: replace atomically.
    File(PathBuf),
    /// A character device or FIFO: write in place.
    Stream,
}

fn target(path: &Path) -> Result<Target> {
    // Follow symbolic links (a chain of them too) to what they name.
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Target::File(p)),
            Err(e) => return Err(Error::io(path, e)),
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&p).map_err(|e| Error::io(path, e))?;
                p = match p.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            Ok(m) => {
                let t = m.file_type();
                return if t.is_file() {
                    Ok(Target::File(p))
                } else if t.is_char_device() || t.is_fifo() {
                    Ok(Target::Stream)
                } else {
                    Err(Error::Invalid(format!(
                        "{} is {}, not a file: refusing to replace it",
                        path.display(),
                        if t.is_dir() {
                            "a directory"
                        } else if t.is_block_device() {
                            "a block device"
                        } else {
                            "a socket"
                        }
                    )))
                };
            }
        }
    }
    Err(Error::Invalid(format!(
        "{}: too many levels of symbolic links",
        path.display()
    )))
}

/// Whether `path` names a stream (a character device or FIFO, through links): files written
/// beside it (sidecars) are then left out.
pub fn is_stream(path: &Path) -> bool {
    matches!(target(path), Ok(Target::Stream))
}

/// Write `bytes` to `path` atomically (readers see the old file or the new one, never a part).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut w = AtomicWriter::create(path)?;
    w.write(bytes)?;
    w.commit()
}

/// A file written piece by piece and replaced atomically when committed: long runs stream their
/// results to it rather than holding them. Dropped uncommitted, it leaves the target as it was.
/// A stream target (a device, a FIFO) is written in place as the pieces come.
pub struct AtomicWriter {
    path: PathBuf,
    /// The temporary file and the file it replaces; `None` for a stream.
    tmp: Option<(PathBuf, PathBuf)>,
    out: std::io::BufWriter<std::fs::File>,
    committed: bool,
}

impl AtomicWriter {
    /// Starts writing `path`: to a temporary file beside it, or in place for a device or FIFO.
    pub fn create(path: &Path) -> Result<AtomicWriter> {
        let (file, tmp) = match target(path)? {
            Target::Stream => {
                let f = std::fs::OpenOptions::new()
                    .write(true)
                    .open(path)
                    .map_err(|e| Error::io(path, e))?;
                (f, None)
            }
            Target::File(file) => {
                let dir = file
                    .parent()
                    .filter(|p| !p.as_os_str().is_empty())
                    .unwrap_or(Path::new("."));
                let name = file.file_name().ok_or_else(|| {
                    Error::Invalid(format!("{} is not a file path", path.display()))
                })?;
                let tmp = dir.join(format!(
                    ".{}.tmp-{}",
                    name.to_string_lossy(),
                    std::process::id()
                ));
                let f = create_beside(&tmp, &file).map_err(|e| Error::io(path, e))?;
                (f, Some((tmp, file)))
            }
        };
        Ok(AtomicWriter {
            path: path.to_path_buf(),
            tmp,
            out: std::io::BufWriter::new(file),
            committed: false,
        })
    }

    /// Appends `bytes` to what is written so far.
    pub fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.out
            .write_all(bytes)
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Flushes, syncs and renames the temporary file over the target.
    pub fn commit(mut self) -> Result<()> {
        let r = (|| {
            self.out.flush()?;
            if let Some((tmp, file)) = &self.tmp {
                self.out.get_ref().sync_all()?;
                std::fs::rename(tmp, file)?;
            }
            Ok(())
        })();
        self.committed = r.is_ok();
        r.map_err(|e| Error::io(&self.path, e))
    }
}

impl Drop for AtomicWriter {
    fn drop(&mut self) {
        if let (false, Some((tmp, _))) = (self.committed, &self.tmp) {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// The most a settings file (a scene, a real body, a camera, a task) may hold.
pub const SETTINGS_LIMIT: u64 = 16 << 20;
/// The most a URDF file may hold.
pub const URDF_LIMIT: u64 = 256 << 20;
/// The most a data set may hold.
pub const DATA_LIMIT: u64 = 8 << 30;
/// The most a schema file may hold: a network's most parameters as f64, and its metadata.
pub const SCHEMA_LIMIT: u64 = 1 << 30;

/// What a file of type `t` is, unless it is a regular file ("a directory", "a FIFO", ...).
pub fn not_a_file(t: std::fs::FileType) -> Option<&'static str> {
    if t.is_file() {
        None
    } else if t.is_dir() {
        Some("a directory")
    } else if t.is_fifo() {
        Some("a FIFO")
    } else if t.is_char_device() {
        Some("a character device")
    } else if t.is_block_device() {
        Some("a block device")
    } else if t.is_socket() {
        Some("a socket")
    } else {
        Some("not a regular file")
    }
}

/// `path` opened for reading, with its metadata, when it is a regular file (links followed); else
/// refused naming what it is (a `what`) and never opened, since opening a FIFO waits for a
/// writer. It is opened without blocking and checked again, in case one was swapped in.
pub fn open_regular(path: &Path, what: &str) -> Result<(std::fs::File, std::fs::Metadata)> {
    use std::os::unix::fs::OpenOptionsExt;
    let refuse = |kind: &str| {
        Error::Invalid(format!(
            "{} is {kind}, not a {what}: not read",
            path.display()
        ))
    };
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if let Some(kind) = not_a_file(meta.file_type()) {
        return Err(refuse(kind));
    }
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    if let Some(kind) = not_a_file(meta.file_type()) {
        return Err(refuse(kind));
    }
    Ok((f, meta))
}

/// The whole of `path`, refused when it holds more than `limit` bytes (or never ends, as
/// `/dev/zero` does) with the file's name, what it was read as and the limit.
pub fn read_limited(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut f = f.take(limit + 1);
    let mut bytes = Vec::new();
    // In chunks whose memory is reserved first, so that a memory limit gives an error.
    const CHUNK: usize = 1 << 20;
    loop {
        if bytes.capacity() == bytes.len() {
            // Doubling, but never past the limit's one byte more.
            let room = (limit + 1).saturating_sub(bytes.len() as u64).max(1);
            let more = (bytes.capacity().max(CHUNK) as u64).min(room) as usize;
            bytes.try_reserve_exact(more).map_err(|_| {
                Error::Invalid(format!(
                    "{}: cannot hold {} MiB of it in memory (a {what})",
                    path.display(),
                    (bytes.len() + more) >> 20
                ))
            })?;
        }
        let start = bytes.len();
        bytes.resize(start + CHUNK.min(bytes.capacity() - start), 0);
        let n = loop {
            match f.read(&mut bytes[start..]) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                r => break r,
            }
        };
        let n = n.map_err(|e| Error::io(path, e))?;
        bytes.truncate(start + n);
        if n == 0 {
            break;
        }
    }
    if bytes.len() as u64 > limit {
        return Err(too_large(path, limit, what));
    }
    Ok(bytes)
}

/// The error of a file over the `limit` (bytes) a `what` may hold.
pub fn too_large(path: &Path, limit: u64, what: &str) -> Error {
    Error::Invalid(format!(
        "{}: larger than {} MiB, the most a {what} may hold",
        path.display(),
        limit >> 20
    ))
}

/// [`read_limited`] as UTF-8 text.
pub fn read_text(path: &Path, limit: u64, what: &str) -> Result<String> {
    String::from_utf8(read_limited(path, limit, what)?).map_err(|e| {
        Error::Invalid(format!(
            "{}: not UTF-8 text (a {what}): invalid byte at {}",
            path.display(),
            e.utf8_error().valid_up_to()
        ))
    })
}

/// A number as a message shows it: plainly, or in exponent form when it is huge or tiny
/// (so that 1e308 is not printed as 309 digits).
pub fn shown(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}
