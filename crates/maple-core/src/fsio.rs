//! Crash-safe writes: a file is either the old version or the complete new one, never a torn
//! mixture. Write to a temporary sibling, fsync it, rename over the target, fsync the folder.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// An I/O failure, with the path it concerns.
#[derive(Debug, thiserror::Error)]
#[error("{op} {path}: {source}")]
pub struct FsError {
    /// What was being done ("create", "write", "rename", ...).
    pub op: &'static str,
    /// The file concerned.
    pub path: PathBuf,
    /// The underlying error (a full disk shows up here as `StorageFull`/`ENOSPC`).
    #[source]
    pub source: io::Error,
}

fn ctx<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> FsError + 'a {
    move |source| FsError { op, path: path.to_path_buf(), source }
}

/// Writes `bytes` to `path` atomically (see the module doc). On any failure the temporary file is
/// removed and the previous content of `path`, if any, is untouched.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> Result<(), FsError> {
    atomic_write_with(path, |w| w.write_all(bytes))
}

/// Like [`atomic_write`], with the content produced by `fill` writing into a buffered writer.
pub fn atomic_write_with(
    path: &Path,
    fill: impl FnOnce(&mut io::BufWriter<File>) -> io::Result<()>,
) -> Result<(), FsError> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(ctx("create folder", dir))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let file = File::create(&tmp).map_err(ctx("create", &tmp))?;
        let mut w = io::BufWriter::new(file);
        fill(&mut w).map_err(ctx("write", &tmp))?;
        let file = w.into_inner().map_err(|e| ctx("write", &tmp)(e.into_error()))?;
        file.sync_all().map_err(ctx("fsync", &tmp))?;
        fs::rename(&tmp, path).map_err(ctx("rename", path))?;
        // Make the rename itself durable.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests;
