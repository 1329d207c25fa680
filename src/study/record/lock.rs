//! The exclusive lock on an output directory, held by the run working on it.

use crate::study::Refusal;
use std::path::Path;

/// Held (flock) by the run working on the directory; never part of the study's outputs.
pub const LOCK_FILE: &str = ".vibromap.lock";

/// Hold an exclusive lock on `dir` for the life of the process, so that two runs (a requeued
/// Slurm task next to its predecessor, two terminals) cannot interleave their journals. The
/// kernel releases a `flock` when the process dies, even by `kill -9`, so no stale lock remains.
pub fn lock_directory(dir: &Path) -> Result<std::fs::File, Refusal> {
    use std::os::unix::io::AsRawFd;
    let path = dir.join(LOCK_FILE);
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| Refusal(format!("`--out`: cannot write into {}: {e}", dir.display())))?;
    // SAFETY: flock on a descriptor we own; no memory is involved.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(Refusal(format!(
            "`--out`: {} is in use by another running `vibromap study` (it holds {}); wait for it to finish or stop it first",
            dir.display(),
            path.display()
        )));
    }
    Ok(f)
}
