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
//!   the two writes and is simply computed again. Its first line is a header
//!   (`#vibromap-chunk {json}`, [`ChunkHeader`]: program version, study fingerprint, shard,
//!   instance range, the SHA-256 of its rows, session), so that a lost or damaged journal can be
//!   rebuilt from the chunks that verify against the study ([`recover`]). CSV readers skip it as
//!   a comment; chunk files of older versions (no header) are still read through their journal;
//! - `.vibromap.lock`: locked while a run works on the directory, so two runs never interleave;
//! - `results.csv`, `points.csv`, `manifest.json`, `plots/`: assembled from the chunks once all
//!   are done (a shard writes only `results.csv` and `manifest.json`); the journal records the
//!   checksum of each ([`Journal::results`], [`Journal::outputs`]) once they are all written, so
//!   a damaged or deleted output is caught like a damaged chunk.
//!
//! `results.csv` is always assembled by reading the chunk files back, whether the run was
//! interrupted or not, and the CPU engine is deterministic, so a resumed run, a merged set of
//! shards and an uninterrupted run give byte-identical `results.csv`.

use super::run::EngineInfo;
use super::shard::ShardSpec;
use super::{Backend, Study};
use crate::engine::gpu::Precision;
use crate::output::results::{parse_results, results_csv, write_atomic, ResultRow};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The first bytes of a chunk file's header line.
pub const CHUNK_HEADER_PREFIX: &str = "#vibromap-chunk ";

pub const JOURNAL_FILE: &str = "journal.json";
pub const CHUNK_DIR: &str = "chunks";
/// Held (flock) by the run working on the directory; never part of the study's outputs.
pub const LOCK_FILE: &str = ".vibromap.lock";
/// Bumped whenever the journal's meaning changes; older journals are refused.
pub const JOURNAL_FORMAT: u32 = 1;
/// Files a finished study writes besides the journal and chunks (cleared by `--force`).
pub const OUTPUT_FILES: [&str; 7] = [
    "results.csv",
    "points.csv",
    "designs.csv",
    "designs_by_mass.csv",
    "manifest.json",
    "plots",
    crate::output::own::REPORT_FILE,
];

/// The record `vibromap merge` writes beside its outputs (a merged directory has no journal):
/// which study, from which shards, and the sum of every file it wrote, so that a later merge
/// knows its own files and `lookup` can verify results.csv.
pub const MERGE_FILE: &str = "merge.json";

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MergeRecord {
    pub format: u32,
    pub program: String,
    pub version: String,
    pub fingerprint: String,
    pub study: String,
    pub instances: usize,
    pub shards: Vec<String>,
    pub results: FileSum,
    pub outputs: Vec<OutputSum>,
}

impl MergeRecord {
    /// The record in `dir`, `Ok(None)` when there is none, `Err` when it is unreadable.
    pub fn load(dir: &Path) -> Result<Option<MergeRecord>, String> {
        let path = dir.join(MERGE_FILE);
        match std::fs::read(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(format!("cannot read {}: {e}", path.display())),
            Ok(b) => serde_json::from_slice(&b)
                .map(Some)
                .map_err(|e| format!("{} is damaged ({e})", path.display())),
        }
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        write_atomic(
            &dir.join(MERGE_FILE),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )
        .map_err(Into::into)
    }

    /// Every file the record vouches for that is missing or fails its checksum.
    pub fn verify(&self, dir: &Path) -> Vec<Damage> {
        let mut out = Vec::new();
        if let Some(what) = check_file(&dir.join("results.csv"), &self.results) {
            out.push(Damage {
                file: "results.csv".into(),
                what,
                chunk: None,
            });
        }
        out.extend(verify_outputs(dir, &self.outputs));
        for d in &mut out {
            d.what = d.what.replace("the journal", MERGE_FILE);
        }
        out
    }
}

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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The other outputs written with `results.csv` (points.csv, plots/…, manifest.json), set
    /// together with `results`. Empty in journals of older versions, whose outputs are then not
    /// checked.
    #[serde(default)]
    pub outputs: Vec<OutputSum>,
}

/// One output file (path relative to the directory) and its sum.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputSum {
    pub file: String,
    #[serde(flatten)]
    pub sum: FileSum,
}

impl OutputSum {
    /// The sum of `dir/file` as it is on disk now.
    pub fn of_file(dir: &Path, file: &str) -> anyhow::Result<OutputSum> {
        let path = dir.join(file);
        let bytes =
            std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
        Ok(OutputSum {
            file: file.to_string(),
            sum: FileSum::of(&bytes),
        })
    }
}

/// The header line of a chunk file: enough to verify the chunk against a study without the
/// journal.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChunkHeader {
    pub program: String,
    pub version: String,
    pub fingerprint: String,
    pub shard: Option<ShardSpec>,
    /// Instances of the directory (the study's, or its shard's).
    pub instances: usize,
    pub chunk_size: usize,
    pub chunk: usize,
    pub first: usize,
    pub count: usize,
    /// Size and SHA-256 of the CSV that follows the header line.
    pub rows: FileSum,
    pub session: Session,
    pub wall_s: f64,
}

/// Split a chunk file into its header (`None` for chunk files of older versions) and its CSV.
pub fn split_chunk(bytes: &[u8]) -> Result<(Option<ChunkHeader>, &[u8]), String> {
    if !bytes.starts_with(CHUNK_HEADER_PREFIX.as_bytes()) {
        return Ok((None, bytes));
    }
    let end = bytes
        .iter()
        .position(|&b| b == b'\n')
        .ok_or("its header line has no end")?;
    let json = &bytes[CHUNK_HEADER_PREFIX.len()..end];
    let h: ChunkHeader =
        serde_json::from_slice(json).map_err(|e| format!("its header is unreadable ({e})"))?;
    Ok((Some(h), &bytes[end + 1..]))
}

/// What [`recover`] rebuilt, and what it could not use.
pub struct Recovery {
    pub journal: Journal,
    /// Chunk files found in `chunks/`.
    pub files: usize,
    /// Those that verified and are now in the journal.
    pub recovered: usize,
    /// `(file, why)` for the others.
    pub rejected: Vec<(String, String)>,
    /// Whether any rejected file was written for another study.
    pub foreign: bool,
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
            outputs: Vec::new(),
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
        j.study.validate().map_err(|e| {
            format!(
                "{} holds a `study` that is not valid ({e}): it was edited or damaged",
                path.display()
            )
        })?;
        j.validate()
            .map_err(|e| format!("{} {e}: it was edited or damaged", path.display()))?;
        Ok(Some(j))
    }

    /// The journal's coverage is consistent: its instance count is the study's (or its
    /// shard's), and each chunk is listed at most once, in order, with the range, file and
    /// session its number implies. `Err` completes "journal.json …".
    pub fn validate(&self) -> Result<(), String> {
        if self.chunk_size == 0 {
            return Err("has chunk size 0".into());
        }
        let len = self.study.len();
        if self.instances_in_study != len {
            return Err(format!(
                "records {} instances in the study, whose grid has {len}",
                self.instances_in_study
            ));
        }
        let owned = match self.shard {
            Some(s) if s.k >= 1 && s.k <= s.n => len / s.n + usize::from(s.k - 1 < len % s.n),
            Some(s) => return Err(format!("names an impossible shard {}/{}", s.k, s.n)),
            None => len,
        };
        if owned == 0 {
            // `vibromap study --shard` refuses a shard without instances; a journal naming one
            // was edited (and would pass every check below with nothing in it).
            return Err(match self.shard {
                Some(s) => {
                    format!("names `shard` {s}, which owns none of the study's {len} instances")
                }
                None => "holds a study without instances".into(),
            });
        }
        if self.instances != owned {
            return Err(format!(
                "records {} instances where its {} has {owned}",
                self.instances,
                self.shard
                    .map(|s| format!("shard {s}"))
                    .unwrap_or_else(|| "study".into())
            ));
        }
        if self.sessions.is_empty() && (!self.chunks.is_empty() || self.results.is_some()) {
            return Err(format!(
                "has `sessions: []` but records {} finished chunk(s){} (each names the session that computed it)",
                self.chunks.len(),
                if self.results.is_some() { " and results.csv" } else { "" }
            ));
        }
        let n = self.chunk_count();
        let mut prev: Option<usize> = None;
        for c in &self.chunks {
            let range = self.chunk_range(c.chunk.min(n));
            if prev == Some(c.chunk) {
                return Err(format!(
                    "lists chunk {} twice (instances {}..{})",
                    c.chunk,
                    c.first,
                    c.first + c.count
                ));
            }
            if prev.is_some_and(|p| p > c.chunk) {
                return Err(format!(
                    "lists chunk {} after chunk {}",
                    c.chunk,
                    prev.unwrap()
                ));
            }
            if c.chunk >= n {
                return Err(format!(
                    "lists chunk {}, beyond the {n} chunks of its {} instances",
                    c.chunk, self.instances
                ));
            }
            if (c.first, c.count) != (range.start, range.len()) || c.file != chunk_file(c.chunk) {
                return Err(format!(
                    "lists chunk {} as {} with instances {}..{}, where it is {} with {}..{}",
                    c.chunk,
                    c.file,
                    c.first,
                    c.first + c.count,
                    chunk_file(c.chunk),
                    range.start,
                    range.end
                ));
            }
            if c.session >= self.sessions.len() {
                return Err(format!(
                    "lists chunk {} from session {}, but has {} sessions",
                    c.chunk,
                    c.session,
                    self.sessions.len()
                ));
            }
            prev = Some(c.chunk);
        }
        if self.results.is_some() && !self.all_chunks_done() {
            return Err("records results.csv before every chunk is done".into());
        }
        Ok(())
    }

    pub fn save(&self, dir: &Path) -> anyhow::Result<()> {
        write_atomic(
            &dir.join(JOURNAL_FILE),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )
        .map_err(Into::into)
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
        let body = results_csv(self.study.design_keys(), rows)?;
        let header = ChunkHeader {
            program: "vibromap".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            fingerprint: self.fingerprint.clone(),
            shard: self.shard,
            instances: self.instances,
            chunk_size: self.chunk_size,
            chunk,
            first: range.start,
            count: range.len(),
            rows: FileSum::of(&body),
            session: self
                .sessions
                .get(session)
                .cloned()
                .context("recording a chunk of a session the journal does not have")?,
            wall_s,
        };
        let mut bytes =
            format!("{CHUNK_HEADER_PREFIX}{}\n", serde_json::to_string(&header)?).into_bytes();
        bytes.extend_from_slice(&body);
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
            out.extend(verify_outputs(dir, &self.outputs));
        }
        out
    }

    /// Forget the damaged files so that their chunks are computed again and results.csv is
    /// assembled again.
    pub fn drop_damaged(&mut self, damage: &[Damage]) {
        self.chunks
            .retain(|c| !damage.iter().any(|d| d.chunk == Some(c.chunk)));
        self.results = None;
        self.outputs.clear();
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
            let r = csv::ReaderBuilder::new()
                .comment(Some(b'#'))
                .from_reader(bytes.as_slice());
            let (keys, chunk) = parse_results(r, &path.display().to_string())?;
            anyhow::ensure!(
                keys == self.study.design_keys(),
                "{}: its design columns ({}) are not the study's ({})",
                path.display(),
                keys.join(", "),
                self.study.design_keys().join(", ")
            );
            rows.extend(chunk);
        }
        Ok(rows)
    }
}

/// Each of `outputs` (paths relative to `dir`) that is missing or fails its sum.
pub fn verify_outputs(dir: &Path, outputs: &[OutputSum]) -> Vec<Damage> {
    outputs
        .iter()
        .filter_map(|o| {
            check_file(&dir.join(&o.file), &o.sum).map(|what| Damage {
                file: o.file.clone(),
                what,
                chunk: None,
            })
        })
        .collect()
}

/// Rebuild the journal of `dir` from the chunk files in `dir/chunks/` that verify against
/// `study` (run as `shard`, whose instances are `mine`): each file's header must name this
/// program version, study and shard, its rows must match the header's checksum and be the
/// study's instances of the range the header names. Chunk sizes other than the one most verified
/// chunks share are rejected; with no verified chunk the journal gets `default_chunk_size`.
pub fn recover(
    dir: &Path,
    study: &Study,
    shard: Option<ShardSpec>,
    mine: &[super::Instance],
    default_chunk_size: usize,
) -> Recovery {
    let fp = fingerprint(study);
    let mut names: Vec<String> = std::fs::read_dir(dir.join(CHUNK_DIR))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_str().map(str::to_string))
                .filter(|n| crate::output::own::is_chunk_file(n))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    let mut rejected = Vec::new();
    let mut foreign = false;
    let mut good: Vec<(String, ChunkHeader, FileSum, Vec<ResultRow>)> = Vec::new();
    for n in &names {
        let file = format!("{CHUNK_DIR}/{n}");
        let number: Option<usize> = n
            .strip_prefix("chunk-")
            .and_then(|x| x.strip_suffix(".csv"))
            .and_then(|x| x.parse().ok());
        let check = || -> Result<(ChunkHeader, FileSum, Vec<ResultRow>), (String, bool)> {
            let bytes =
                std::fs::read(dir.join(&file)).map_err(|e| (format!("unreadable: {e}"), false))?;
            let (h, body) = split_chunk(&bytes).map_err(|e| (e, false))?;
            let h = h.ok_or((
                "no header: written by an older vibromap, so it cannot be verified without its journal".to_string(),
                false,
            ))?;
            if h.program != "vibromap" || h.version != env!("CARGO_PKG_VERSION") {
                return Err((
                    format!(
                        "written by {} {}, this is {}",
                        h.program,
                        h.version,
                        env!("CARGO_PKG_VERSION")
                    ),
                    true,
                ));
            }
            if h.fingerprint != fp {
                return Err((
                    format!(
                        "written for another study: fingerprint {}, this study's is {fp}",
                        h.fingerprint
                    ),
                    true,
                ));
            }
            if h.shard != shard {
                let show = |s: Option<ShardSpec>| {
                    s.map(|s| format!("shard {s}"))
                        .unwrap_or_else(|| "the whole study".into())
                };
                return Err((
                    format!("written for {}, this run is {}", show(h.shard), show(shard)),
                    true,
                ));
            }
            if Some(h.chunk) != number || file != chunk_file(h.chunk) {
                return Err((format!("its header names chunk {}", h.chunk), false));
            }
            if FileSum::of(body) != h.rows {
                return Err((
                    "its rows do not match its header's checksum: edited or damaged".into(),
                    false,
                ));
            }
            let ok_range = h.instances == mine.len()
                && h.chunk_size > 0
                && h.first == h.chunk * h.chunk_size
                && h.count == h.chunk_size.min(mine.len().saturating_sub(h.first))
                && h.count > 0;
            if !ok_range {
                return Err((
                    format!(
                        "its header's instance range {}..{} is not chunk {} of this run",
                        h.first,
                        h.first + h.count,
                        h.chunk
                    ),
                    false,
                ));
            }
            let r = csv::ReaderBuilder::new()
                .comment(Some(b'#'))
                .from_reader(body);
            let (keys, rows) =
                parse_results(r, "the chunk").map_err(|e| (format!("{e:#}"), false))?;
            let expected = &mine[h.first..h.first + h.count];
            let same = keys == study.design_keys()
                && rows.len() == expected.len()
                && rows.iter().zip(expected).all(|(r, i)| {
                    (r.index, r.omega_ss, r.feed_mass, r.eccentricity, r.replica)
                        == (i.index, i.omega_ss, i.feed_mass, i.eccentricity, i.replica)
                        && r.design == study.design.point(i.design)
                });
            if !same {
                return Err((
                    "its rows are not this study's instances of its range".into(),
                    false,
                ));
            }
            Ok((h, FileSum::of(&bytes), rows))
        };
        match check() {
            Ok((h, sum, rows)) => good.push((file, h, sum, rows)),
            Err((why, other)) => {
                foreign |= other;
                rejected.push((file, why));
            }
        }
    }
    // The chunk size most verified chunks share (ties: the larger).
    let mut sizes: Vec<usize> = good.iter().map(|g| g.1.chunk_size).collect();
    sizes.sort();
    let chunk_size = sizes
        .chunk_by(|a, b| a == b)
        .max_by_key(|g| (g.len(), g[0]))
        .map(|g| g[0])
        .unwrap_or(default_chunk_size.max(1));
    let mut journal = Journal::new(study, shard, mine.len(), chunk_size);
    let mut recovered = 0;
    for (file, h, sum, _) in good {
        if h.chunk_size != chunk_size {
            rejected.push((
                file,
                format!(
                    "written with chunk size {} where the other chunks have {chunk_size}",
                    h.chunk_size
                ),
            ));
            continue;
        }
        let session = match journal.sessions.iter().position(|s| *s == h.session) {
            Some(i) => i,
            None => {
                journal.sessions.push(h.session.clone());
                journal.sessions.len() - 1
            }
        };
        journal.chunks.push(ChunkEntry {
            chunk: h.chunk,
            first: h.first,
            count: h.count,
            file,
            sum,
            session,
            wall_s: h.wall_s,
        });
        recovered += 1;
    }
    journal.chunks.sort_by_key(|c| c.chunk);
    rejected.sort();
    Recovery {
        journal,
        files: names.len(),
        recovered,
        rejected,
        foreign,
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
        let s = study(&TINY.replace("[130.0, 135.0]", "[130.0, 131.0, 132.0, 133.0, 135.0]"));
        let mut j = Journal::new(&s, None, 5, 2);
        j.sessions.push(Session {
            started_unix_s: 0,
            engine: crate::study::run::EngineInfo {
                backend: "cpu".into(),
                adapter: "test".into(),
                precision: Precision::F64,
                fallback_reason: None,
            },
        });
        std::fs::create_dir_all(dir.path().join(CHUNK_DIR)).unwrap();
        assert_eq!((j.chunk_count(), j.chunk_range(2)), (3, 4..5));
        let rows: Vec<ResultRow> = s.instances()[..2]
            .iter()
            .map(|i| s.result_row(i, &crate::engine::Stats::diverged()))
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

    #[test]
    fn a_journal_that_covers_an_instance_twice_or_beyond_the_study_is_refused() {
        let s = study(&TINY.replace("[130.0, 135.0]", "[130.0, 131.0, 132.0, 133.0, 135.0]"));
        let mut j = Journal::new(&s, None, 5, 2);
        j.sessions.push(Session {
            started_unix_s: 0,
            engine: crate::study::run::EngineInfo {
                backend: "cpu".into(),
                adapter: "test".into(),
                precision: Precision::F64,
                fallback_reason: None,
            },
        });
        let entry = |chunk: usize, first: usize, count: usize| ChunkEntry {
            chunk,
            first,
            count,
            file: chunk_file(chunk),
            sum: FileSum::of(b""),
            session: 0,
            wall_s: 0.0,
        };
        j.chunks = vec![entry(0, 0, 2), entry(2, 4, 1)];
        assert_eq!(j.validate(), Ok(()));
        let mut twice = j.clone();
        twice.chunks.insert(1, entry(0, 0, 2));
        assert!(twice
            .validate()
            .unwrap_err()
            .contains("lists chunk 0 twice"));
        let mut beyond = j.clone();
        beyond.chunks.push(entry(3, 6, 2));
        assert!(beyond
            .validate()
            .unwrap_err()
            .contains("beyond the 3 chunks"));
        let mut shifted = j.clone();
        shifted.chunks[1] = entry(2, 3, 2);
        assert!(shifted.validate().unwrap_err().contains("where it is"));
        let mut count = j.clone();
        count.instances = 6;
        assert!(count
            .validate()
            .unwrap_err()
            .contains("records 6 instances"));
        let mut session = j.clone();
        session.chunks[0].session = 4;
        assert!(session.validate().unwrap_err().contains("session 4"));
    }
}
