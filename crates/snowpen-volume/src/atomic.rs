//! Atomic file and directory writes: write a temporary sibling, then rename it into place.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{io_err, Result, VolumeIoError};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A unique temporary sibling of `dest` (same directory, hidden name).
pub(crate) fn temp_sibling(dest: &Path) -> PathBuf {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "volume".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = format!(".{name}.tmp-{}-{n}", std::process::id());
    match dest.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(tmp),
        _ => PathBuf::from(tmp),
    }
}

/// Writes a file atomically: `fill` writes into a buffered temporary file, which is flushed,
/// synced and renamed onto `dest`. On error the temporary file is removed and `dest` is untouched.
pub(crate) fn write_file_atomic(
    dest: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> Result<()>,
) -> Result<()> {
    let tmp = temp_sibling(dest);
    let result = (|| {
        let file = File::create(&tmp).map_err(io_err(&tmp, "create temporary file"))?;
        let mut w = BufWriter::with_capacity(1 << 20, file);
        fill(&mut w)?;
        let file = w
            .into_inner()
            .map_err(|e| io_err(&tmp, "write")(e.into_error()))?;
        file.sync_all().map_err(io_err(&tmp, "sync"))?;
        fs::rename(&tmp, dest).map_err(io_err(dest, "rename temporary file into place"))
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Writes a directory atomically: `fill` populates a temporary sibling directory, which then
/// replaces `dest` (an existing `dest` directory is moved aside first and removed afterwards).
pub(crate) fn write_dir_atomic(dest: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = temp_sibling(dest);
    let result = (|| {
        fs::create_dir(&tmp).map_err(io_err(&tmp, "create temporary directory"))?;
        fill(&tmp)?;
        if dest.exists() {
            if !dest.is_dir() {
                return Err(VolumeIoError::Unsupported {
                    path: dest.to_path_buf(),
                    detail:
                        "exists and is not a directory; refusing to replace it by a slice directory"
                            .into(),
                });
            }
            let old = temp_sibling(dest);
            fs::rename(dest, &old).map_err(io_err(dest, "move old directory aside"))?;
            fs::rename(&tmp, dest)
                .map_err(io_err(dest, "rename temporary directory into place"))?;
            let _ = fs::remove_dir_all(&old);
            Ok(())
        } else {
            fs::rename(&tmp, dest).map_err(io_err(dest, "rename temporary directory into place"))
        }
    })();
    if result.is_err() {
        let _ = fs::remove_dir_all(&tmp);
    }
    result
}

/// Writes `bytes` to a new file `path` and syncs it (used inside temporary directories and
/// for files written by other libraries, so that the final rename publishes durable data).
pub(crate) fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = File::create(path).map_err(io_err(path, "create"))?;
    f.write_all(bytes).map_err(io_err(path, "write"))?;
    f.sync_all().map_err(io_err(path, "sync"))
}

/// Syncs an existing file to disk.
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
pub(crate) fn sync_file(path: &Path) -> Result<()> {
    File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(io_err(path, "sync"))
}

/// Writes all of `bytes` and maps the error to the file.
pub(crate) fn write_all(w: &mut impl Write, bytes: &[u8], path: &Path) -> Result<()> {
    w.write_all(bytes).map_err(io_err(path, "write"))
}
