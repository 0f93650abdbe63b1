//! The run directory's lock: one process trains a run directory at a time.
//!
//! [`RunLock::acquire`] takes an exclusive advisory lock (`flock`, through
//! [`std::fs::File::try_lock`]) on `<run dir>/.lock` and writes the holder (pid, host, start
//! time) into it for messages. The operating system releases the lock when the holder exits in
//! any way, so a lock file left by a killed process is stale by construction: the next
//! [`RunLock::acquire`] takes it and reports the previous holder ([`RunLock::stale_holder`];
//! a holder that drops its lock empties the file first, so only a killed one is reported).
//! Two executors of one sweep, or a sweep and a hand-started `maple train`, therefore never
//! write the same run: the second gets [`RunError::Locked`] naming the first.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::error::RunError;
use crate::run::dir::io_err;

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// A held lock on a run directory (released when dropped, or when the process ends).
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
    stale: Option<String>,
}

/// The holder line written into the lock file.
fn holder_line() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "unknown-host".into());
    let since = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("pid {} on {host} since unix time {since}", std::process::id())
}

impl RunLock {
    /// Locks `run_dir` (created if missing) or fails with [`RunError::Locked`] naming the
    /// process that holds it.
    pub fn acquire(run_dir: &Path) -> Result<RunLock, RunError> {
        std::fs::create_dir_all(run_dir).map_err(|e| io_err(run_dir, e))?;
        let path = run_dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| io_err(&path, e))?;
        let mut previous = String::new();
        // An unreadable previous holder line only loses the message.
        let _ = file.read_to_string(&mut previous);
        let previous = previous.trim().to_string();
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(RunError::Locked {
                    dir: run_dir.to_path_buf(),
                    holder: if previous.is_empty() { "another process".into() } else { previous },
                });
            }
            Err(TryLockError::Error(e)) => return Err(io_err(&path, e)),
        }
        let line = holder_line();
        file.set_len(0).map_err(|e| io_err(&path, e))?;
        file.seek(SeekFrom::Start(0)).map_err(|e| io_err(&path, e))?;
        file.write_all(format!("{line}\n").as_bytes()).map_err(|e| io_err(&path, e))?;
        let stale = (!previous.is_empty()).then_some(previous);
        Ok(RunLock { file, path, stale })
    }

    /// Whether some process holds `run_dir`'s lock now (`Some(holder)`), without taking it and
    /// without touching the file (a stale holder line stays for the next [`RunLock::acquire`]).
    pub fn holder(run_dir: &Path) -> Option<String> {
        let path = run_dir.join(LOCK_FILE);
        let mut file = OpenOptions::new().read(true).open(&path).ok()?;
        match file.try_lock_shared() {
            Ok(()) => {
                let _ = file.unlock();
                None
            }
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                let _ = file.read_to_string(&mut text);
                let text = text.trim().to_string();
                Some(if text.is_empty() { "another process".into() } else { text })
            }
            Err(TryLockError::Error(_)) => None,
        }
    }

    /// The holder recorded by a previous process that ended without releasing the file (it was
    /// killed, or exited): `None` on a first lock.
    pub fn stale_holder(&self) -> Option<&str> {
        self.stale.as_deref()
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunLock {
    /// Empties the file before the lock goes with it, so a holder line found later means its
    /// process ended without dropping the lock (killed).
    fn drop(&mut self) {
        let _ = self.file.set_len(0);
    }
}

#[cfg(test)]
mod tests;
