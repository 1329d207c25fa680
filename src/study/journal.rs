//! The journal of a study's output directory: which study (and shard) the directory holds, which
//! chunks of instances are finished, and a checksum of every file it vouches for, so that a run
//! resumes after a crash and a damaged file is caught before it is trusted.
//!
//! A directory holds:
//! - `journal.json`: this record, rewritten atomically (temporary file, fsync, rename, fsync of
//!   the directory) after every chunk. Rewriting it whole costs about 150 bytes per chunk so
//!   far, which stays small at the default chunk sizes (a study has hundreds to a few thousand
//!   chunks) and buys a file that is never half-written;
//! - `chunks/chunk-NNNNNN.csv`: the rows of one finished chunk, written atomically *before* the
//!   journal names it. A chunk file the journal does not name is left over from a kill between
//!   the two writes and is simply computed again;
//! - `.vibromap.lock`: locked while a run works on the directory, so two runs never interleave;
//! - `results.csv`, `points.csv`, `manifest.json`, `plots/`: assembled from the chunks once all
//!   are done (a shard writes only `results.csv` and `manifest.json`).
//!
//! `results.csv` is always assembled by reading the chunk files back, whether the run was
//! interrupted or not, and the CPU engine is deterministic, so a resumed run, a merged set of
//! shards and an uninterrupted run give byte-identical `results.csv`.

use super::run::EngineInfo;
use super::shard::ShardSpec;
use super::{Backend, Study};
use crate::engine::gpu::Precision;
use crate::output::results::{csv_bytes, write_atomic, ResultRow};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

pub const JOURNAL_FILE: &str = "journal.json";
pub const CHUNK_DIR: &str = "chunks";
/// Held (flock) by the run working on the directory; never part of the study's outputs.
pub const LOCK_FILE: &str = ".vibromap.lock";
/// Bumped whenever the journal's meaning changes; older journals are refused.
pub const JOURNAL_FORMAT: u32 = 1;
/// Files a finished study writes besides the journal and chunks (cleared by `--force`).
pub const OUTPUT_FILES: [&str; 4] = ["results.csv", "points.csv", "manifest.json", "plots"];

/// Size and SHA-256 of a file's bytes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSum {
    pub bytes: u64,
    pub sha256: String,
}

impl FileSum {
    pub fn of(bytes: &[u8]) -> FileSum {
        FileSum {
            bytes: bytes.len() as u64,
            sha256: hex(&Sha256::digest(bytes)),
        }
    }
}

/// One invocation of `vibromap study` on this directory, and the engine it ran on. A GPU that
/// fails under `backend = "auto"` opens a new session on the CPU.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Session {
    pub started_unix_s: u64,
    pub engine: EngineInfo,
}

/// One finished chunk: instances `first .. first + count` of this directory's instance list.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChunkEntry {
    pub chunk: usize,
    pub first: usize,
    pub count: usize,
    pub file: String,
    #[serde(flatten)]
    pub sum: FileSum,
    /// Index into [`Journal::sessions`].
    pub session: usize,
    pub wall_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Journal {
    pub format: u32,
    pub program: String,
    pub version: String,
    /// [`fingerprint`] of the study: what decides whether a directory holds "this" study.
    pub fingerprint: String,
    pub study: Study,
    pub shard: Option<ShardSpec>,
    pub instances_in_study: usize,
    /// Instances this directory computes (all of them, or one shard's).
    pub instances: usize,
    pub chunk_size: usize,
    pub sessions: Vec<Session>,
    /// Sorted by `chunk`.
    pub chunks: Vec<ChunkEntry>,
    /// Set once `results.csv` is written: the run is complete.
    pub results: Option<FileSum>,
}

/// A file the journal vouches for that is missing or does not match its checksum.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub file: String,
    pub what: String,
    /// The chunk it belongs to (`None`: results.csv).
    pub chunk: Option<usize>,
}

/// Hash of the resolved study and the program version. The backend and GPU precision are left
/// out: they decide where the numbers are computed, not which numbers are asked for, so a study
/// started on a GPU may be finished on the CPU (each session's engine is journalled).
pub fn fingerprint(study: &Study) -> String {
    let mut s = study.clone();
    s.backend = Backend::Auto;
    s.precision = Precision::F32;
    s.description.clear();
    let mut h = Sha256::new();
    h.update(concat!("vibromap ", env!("CARGO_PKG_VERSION"), "\n").as_bytes());
    h.update(serde_json::to_vec(&s).expect("a study serialises"));
    hex(&h.finalize())[..32].to_string()
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn chunk_file(chunk: usize) -> String {
    format!("{CHUNK_DIR}/chunk-{chunk:06}.csv")
}

impl Journal {
    pub fn new(
        study: &Study,
        shard: Option<ShardSpec>,
        instances: usize,
        chunk_size: usize,
    ) -> Journal {
        Journal {
            format: JOURNAL_FORMAT,
            program: "vibromap".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            fingerprint: fingerprint(study),
            study: study.clone(),
            shard,
            instances_in_study: study.len(),
            instances,
            chunk_size: chunk_size.max(1),
            sessions: Vec::new(),
            chunks: Vec::new(),
            results: None,
        }
    }

    /// The journal in `dir`, `Ok(None)` when there is none, `Err` with a one-line reason when it
    /// cannot be read or is not a journal this program understands.
    pub fn load(dir: &Path) -> Result<Option<Journal>, String> {
        let path = dir.join(JOURNAL_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
        };
        let j: Journal = serde_json::from_str(&text)
            .map_err(|e| format!("{} is damaged ({e})", path.display()))?;
        if j.format != JOURNAL_FORMAT || j.program != "vibromap" {
            return Err(format!(
                "{} has journal format {} of `{}`; this program reads format {JOURNAL_FORMAT}",
                path.display(),
                j.format,
                j.program
            ));
        }
        Ok(Some(j))
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        write_atomic(
            &dir.join(JOURNAL_FILE),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )
    }

    pub fn chunk_count(&self) -> usize {
        self.instances.div_ceil(self.chunk_size)
    }

    pub fn instances_done(&self) -> usize {
        self.chunks.iter().map(|c| c.count).sum()
    }

    pub fn all_chunks_done(&self) -> bool {
        self.chunks.len() == self.chunk_count()
    }

    /// Chunks not yet finished, in order.
    pub fn missing_chunks(&self) -> Vec<usize> {
        let done: std::collections::HashSet<usize> = self.chunks.iter().map(|c| c.chunk).collect();
        (0..self.chunk_count())
            .filter(|c| !done.contains(c))
            .collect()
    }

    /// Positions (in this directory's instance list) covered by `chunk`.
    pub fn chunk_range(&self, chunk: usize) -> std::ops::Range<usize> {
        let first = chunk * self.chunk_size;
        first..(first + self.chunk_size).min(self.instances)
    }

    /// Write a finished chunk's rows, then name it in the journal. Only after both renames does
    /// the chunk count as done.
    pub fn record_chunk(
        &mut self,
        dir: &Path,
        chunk: usize,
        rows: &[ResultRow],
        session: usize,
        wall_s: f64,
    ) -> anyhow::Result<()> {
        let range = self.chunk_range(chunk);
        anyhow::ensure!(
            rows.len() == range.len(),
            "chunk {chunk} has {} rows, expected {}",
            rows.len(),
            range.len()
        );
        let bytes = csv_bytes(rows)?;
        let file = chunk_file(chunk);
        write_atomic(&dir.join(&file), &bytes)?;
        let entry = ChunkEntry {
            chunk,
            first: range.start,
            count: range.len(),
            file,
            sum: FileSum::of(&bytes),
            session,
            wall_s,
        };
        let at = self.chunks.partition_point(|c| c.chunk < chunk);
        anyhow::ensure!(
            self.chunks.get(at).is_none_or(|c| c.chunk != chunk),
            "chunk {chunk} is already in the journal"
        );
        self.chunks.insert(at, entry);
        if let Err(e) = self.save(dir) {
            // The journal on disk does not name the chunk, so neither may this one.
            self.chunks.remove(at);
            return Err(e);
        }
        Ok(())
    }

    /// Every file the journal vouches for that is missing or fails its checksum.
    pub fn verify(&self, dir: &Path) -> Vec<Damage> {
        let mut out = Vec::new();
        for c in &self.chunks {
            if let Some(what) = check_file(&dir.join(&c.file), &c.sum) {
                out.push(Damage {
                    file: c.file.clone(),
                    what,
                    chunk: Some(c.chunk),
                });
            }
        }
        if let Some(sum) = &self.results {
            if let Some(what) = check_file(&dir.join("results.csv"), sum) {
                out.push(Damage {
                    file: "results.csv".into(),
                    what,
                    chunk: None,
                });
            }
        }
        out
    }

    /// Forget the damaged files so that their chunks are computed again and results.csv is
    /// assembled again.
    pub fn drop_damaged(&mut self, damage: &[Damage]) {
        self.chunks
            .retain(|c| !damage.iter().any(|d| d.chunk == Some(c.chunk)));
        self.results = None;
    }

    /// All finished rows, read back from the chunk files (each checked against its checksum), in
    /// instance order.
    pub fn read_rows(&self, dir: &Path) -> anyhow::Result<Vec<ResultRow>> {
        let mut rows = Vec::with_capacity(self.instances);
        for c in &self.chunks {
            let path = dir.join(&c.file);
            let bytes =
                std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
            anyhow::ensure!(
                FileSum::of(&bytes) == c.sum,
                "{} changed while the study ran (checksum mismatch)",
                path.display()
            );
            let mut r = csv::Reader::from_reader(bytes.as_slice());
            for row in r.deserialize() {
                rows.push(row.with_context(|| format!("{}: a row is malformed", path.display()))?);
            }
        }
        Ok(rows)
    }
}

fn check_file(path: &Path, sum: &FileSum) -> Option<String> {
    match std::fs::read(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some("missing".into()),
        Err(e) => Some(format!("unreadable: {e}")),
        Ok(b) if (b.len() as u64) < sum.bytes => Some(format!(
            "{} bytes where the journal recorded {}: truncated",
            b.len(),
            sum.bytes
        )),
        Ok(b) if b.len() as u64 != sum.bytes => Some(format!(
            "{} bytes where the journal recorded {}: edited",
            b.len(),
            sum.bytes
        )),
        Ok(b) if FileSum::of(&b) != *sum => {
            Some("checksum differs from the journal's: edited or corrupted".into())
        }
        Ok(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "dt = 1e-5\nt_settle = 0.02\nt_average = 0.02\ncontact = \"spring-dashpot\"\n[axes]\nomega = [130.0, 135.0]\n";

    fn study(text: &str) -> Study {
        Study::from_toml_str(text, "t").unwrap()
    }

    #[test]
    fn the_fingerprint_follows_the_physics_not_the_engine() {
        let base = fingerprint(&study(TINY));
        assert_eq!(
            base,
            fingerprint(&study(&format!(
                "backend = \"gpu\"\nprecision = \"f64\"\n{TINY}"
            )))
        );
        assert_eq!(
            base,
            fingerprint(&study(&format!("description = \"notes\"\n{TINY}")))
        );
        assert_ne!(base, fingerprint(&study(&TINY.replace("135.0", "136.0"))));
        assert_ne!(
            base,
            fingerprint(&study(&format!("{TINY}[params.feed]\nfriction = 0.3\n")))
        );
    }

    #[test]
    fn chunks_are_recorded_verified_and_damage_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let s = study(TINY);
        let mut j = Journal::new(&s, None, 5, 2);
        std::fs::create_dir_all(dir.path().join(CHUNK_DIR)).unwrap();
        assert_eq!((j.chunk_count(), j.chunk_range(2)), (3, 4..5));
        let rows: Vec<ResultRow> = s.instances()[..2]
            .iter()
            .map(|i| ResultRow::new(i, &crate::engine::Stats::diverged()))
            .collect();
        j.record_chunk(dir.path(), 0, &rows, 0, 0.1).unwrap();
        assert!(
            j.record_chunk(dir.path(), 0, &rows, 0, 0.1).is_err(),
            "a chunk is recorded once"
        );
        assert_eq!(j.missing_chunks(), vec![1, 2]);
        let back = Journal::load(dir.path()).unwrap().unwrap();
        assert_eq!(back.read_rows(dir.path()).unwrap().len(), 2);
        assert_eq!(back.verify(dir.path()), vec![]);
        std::fs::write(dir.path().join(chunk_file(0)), b"index\n").unwrap();
        let damage = back.verify(dir.path());
        assert_eq!(damage.len(), 1);
        assert!(damage[0].what.contains("truncated"), "{:?}", damage);
    }
}
