//! The one way vibromap puts a file in place: write it under a temporary name in the same
//! directory, fsync it, rename it over the final name, fsync the directory. A reader (or a
//! `kill -9`, a crash, a power loss) never sees half a file. Every output goes through here:
//! [`write_atomic`] for files built in memory, [`publish`] for files streamed to a temporary
//! name first (figures, `simulate --series`). Also the crash-point test hooks ([`crash_point`]).
//! Which temporary names are vibromap's is [`crate::output::own`]'s business.

use std::io::Write;
use std::path::{Path, PathBuf};

/// A file that could not be put in place. The I/O error is the source (not part of the message),
/// so a caller can still find its errno in the error's chain (`study::dir::write_failure`).
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    #[source]
    pub err: std::io::Error,
}

/// Write `bytes` to `path` atomically: temporary file `.NAME.tmp` in the same directory, fsync,
/// rename, fsync of the directory.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let dir = parent(path);
    let tmp = dir.join(format!(
        ".{}.tmp",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("out")
    ));
    let write = || -> std::io::Result<()> {
        crash_point();
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        crash_point();
        std::fs::rename(&tmp, path)?;
        sync_dir(dir);
        Ok(())
    };
    write().map_err(|err| {
        let _ = std::fs::remove_file(&tmp);
        WriteError {
            path: path.to_path_buf(),
            err,
        }
    })
}

/// Put a complete temporary file `tmp` (written by the caller in `path`'s directory) in place
/// under `path`: fsync it, rename it, fsync the directory. The caller removes `tmp` on failure.
pub fn publish(tmp: &Path, path: &Path) -> std::io::Result<()> {
    std::fs::OpenOptions::new()
        .write(true)
        .open(tmp)?
        .sync_all()?;
    std::fs::rename(tmp, path)?;
    sync_dir(parent(path));
    Ok(())
}

fn parent(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Make a rename in `dir` durable (best effort: not every file system lets a directory be synced).
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// A moment where a kill could land between two durable steps: before a temporary file is
/// written, between writing it and renaming it into place (and, for plots, between the renames).
/// Two test hooks act here, read once per process:
/// - `VIBROMAP_TEST_KILL_AT_WRITE=N`: the N-th crash point of the process sends SIGKILL to the
///   process itself, so the crash-consistency test (tests/resume.rs) can kill at every step of a
///   run, the final write phase and plot drawing included, without depending on timing;
/// - `VIBROMAP_TEST_WRITE_DELAY_MS=D`: every crash point sleeps D ms, so a test can send a signal
///   while the outputs are being written.
pub fn crash_point() {
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::OnceLock;
    static HOOK: OnceLock<(Option<u64>, Option<u64>)> = OnceLock::new();
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let (kill_at, delay) = *HOOK.get_or_init(|| {
        let var = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
        (
            var("VIBROMAP_TEST_KILL_AT_WRITE"),
            var("VIBROMAP_TEST_WRITE_DELAY_MS"),
        )
    });
    if let Some(ms) = delay {
        std::thread::sleep(std::time::Duration::from_millis(ms));
    }
    if let Some(n) = kill_at {
        if COUNT.fetch_add(1, Ordering::SeqCst) + 1 == n {
            // SAFETY: kill(2) on our own pid; no memory is involved.
            unsafe {
                libc::kill(libc::getpid(), libc::SIGKILL);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_the_file_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.csv");
        std::fs::write(&p, b"old contents, longer").unwrap();
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.csv")]);
    }

    #[test]
    fn publish_moves_the_temporary_into_place_and_fails_without_one() {
        let d = tempfile::tempdir().unwrap();
        let tmp = d.path().join("x.partial");
        let p = d.path().join("x.csv");
        assert!(publish(&tmp, &p).is_err());
        assert!(!p.exists());
        std::fs::write(&tmp, b"body").unwrap();
        publish(&tmp, &p).unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"body");
        assert!(!tmp.exists());
    }
}
