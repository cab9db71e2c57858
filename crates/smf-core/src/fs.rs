//! Crash-safe file writing: write to a temp file beside the target, flush, fsync, check every
//! error, rename, fsync the folder. A process killed at any point, or a write that fails (a full
//! disk, a file-size limit), leaves either the old file or the new one, never a torn or empty one.

use crate::{Error, Result};
use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The longest file-name prefix (bytes) a temp name keeps, so that `.<prefix>.tmp-<pid>-<n>`
/// stays under the usual 255-byte limit on a name even when the target's own name is at it.
const TEMP_PREFIX_MAX: usize = 200;

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temp path used while writing `path` (same folder, so the rename is atomic): the file
/// name, cut to [`TEMP_PREFIX_MAX`] bytes, then `.tmp-<pid>-<n>` (unique within the process).
pub fn temp_path(path: &Path) -> PathBuf {
    use std::os::unix::ffi::{OsStrExt, OsStringExt};
    let name = path.file_name().map(OsStrExt::as_bytes).unwrap_or_default();
    let mut cut = name.len().min(TEMP_PREFIX_MAX);
    // keep a UTF-8 name valid: do not split a multi-byte character
    if std::str::from_utf8(name).is_ok() {
        while cut > 0 && std::str::from_utf8(&name[..cut]).is_err() {
            cut -= 1;
        }
    }
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut temp = Vec::with_capacity(cut + 32);
    temp.push(b'.');
    temp.extend_from_slice(&name[..cut]);
    temp.extend_from_slice(format!(".tmp-{}-{n}", std::process::id()).as_bytes());
    path.with_file_name(OsString::from_vec(temp))
}

fn folder_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Refuse targets that cannot be files: an existing folder, a name without a file part.
fn check_target(path: &Path) -> Result<()> {
    if path.file_name().is_none() {
        return Err(Error::invalid(path.display().to_string(), "not a file name"));
    }
    if path.is_dir() {
        return Err(Error::invalid(path.display().to_string(), "is a folder; name a file to write"));
    }
    Ok(())
}

/// Rename the finished temp file over `path` and persist the rename; removes the temp on failure.
fn publish(tmp: &Path, path: &Path, result: Result<()>) -> Result<()> {
    let dir = folder_of(path);
    let result = result.and_then(|()| {
        std::fs::rename(tmp, path).map_err(|e| Error::io(path, e))?;
        // persist the rename itself
        std::fs::File::open(dir).and_then(|d| d.sync_all()).map_err(|e| Error::io(dir, e))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(tmp);
    }
    result
}

/// Atomically replace `path` with what `write` puts into the temp path it is given (for
/// writers that open the file themselves; they must report every error, flush included).
/// The temp file is fsynced before the rename.
pub fn atomic_write_with(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    check_target(path)?;
    let dir = folder_of(path);
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let tmp = temp_path(path);
    let result = write(&tmp).and_then(|()| std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| Error::io(&tmp, e)));
    publish(&tmp, path, result)
}

/// Atomically replace `path` with what `write` streams into a buffered writer; the buffer is
/// flushed and the file fsynced, each checked, before the rename.
pub fn atomic_write_stream(path: &Path, write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
    check_target(path)?;
    let dir = folder_of(path);
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let tmp = temp_path(path);
    let result = (|| -> std::io::Result<()> {
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        let mut w = std::io::BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(std::io::IntoInnerError::into_error)?;
        file.sync_all()
    })()
    .map_err(|e| Error::io(path, e));
    publish(&tmp, path, result)
}

/// One spelling per file, for "is this output one of the inputs": absolute, with the folder
/// resolved where it exists (symlinks, `..`), so two paths naming one file compare equal.
pub fn same_file_key(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    match (abs.parent().and_then(|d| d.canonicalize().ok()), abs.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => abs,
    }
}

/// Atomically write `bytes` to `path`.
pub fn atomic_write(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    atomic_write_stream(path.as_ref(), |w| w.write_all(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_and_leaves_no_temp_behind() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.bin");
        atomic_write(&p, b"one").unwrap();
        atomic_write(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(p.parent().unwrap()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_write_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        atomic_write(&p, b"old").unwrap();
        let r = atomic_write_with(&p, |tmp| {
            std::fs::write(tmp, b"partial").unwrap();
            Err(Error::invalid("test", "simulated failure"))
        });
        assert!(r.is_err());
        let r = atomic_write_stream(&p, |w| {
            w.write_all(b"partial")?;
            Err(std::io::Error::other("simulated failure"))
        });
        assert!(r.unwrap_err().to_string().contains("a.bin"));
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_255_byte_name_gets_a_legal_temp_name() {
        let dir = tempfile::tempdir().unwrap();
        let long = format!("{}.png", "é".repeat(125)); // 254 bytes
        let p = dir.path().join(&long);
        let t = temp_path(&p);
        let tn = t.file_name().unwrap().to_str().expect("still UTF-8");
        assert!(tn.len() <= 255, "{}", tn.len());
        atomic_write(&p, b"x").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"x");
        assert_ne!(temp_path(&p), t, "temp names are unique within a process");
    }

    #[test]
    fn a_folder_is_not_a_target() {
        let dir = tempfile::tempdir().unwrap();
        let err = atomic_write(dir.path(), b"x").unwrap_err().to_string();
        assert!(err.contains("is a folder"), "{err}");
    }
}
