//! The durable record of a study's output directory: which study (and shard) the directory
//! holds, which ranges of instances are finished, and a checksum of every file it vouches for,
//! so that a run resumes after a crash and a damaged file is caught before it is trusted. Its
//! cost per commit does not grow with the study: the header is rewritten only when a session
//! starts or ends, and a finished chunk costs one appended line.
//!
//! A directory holds:
//! - `journal.json`: the header ([`Journal`] without its chunks): format, study, fingerprint,
//!   shard, instance count, how chunks are sized, the sessions, and once the run is complete the
//!   sums of results.csv and the derived outputs. Rewritten atomically (temporary file, fsync,
//!   rename, fsync of the directory) when a session starts, when the GPU falls back, when a
//!   repair changes the record and when the outputs are written: a few times per invocation;
//! - `journal.log`: one JSON line per finished chunk ([`ChunkEntry`]: its number, instance
//!   range, file, size and SHA-256, session, compute time), appended and fsynced after the
//!   chunk's file is in place. A line cut short by a kill (no newline) is ignored and dropped at
//!   the next append, so its chunk is computed again; a damaged line elsewhere is damage, for
//!   `--resume --repair`. A repair rewrites the log whole (compaction, atomic);
//! - `chunks/chunk-NNNNNN.csv`: the rows of one finished chunk, written atomically *before* the
//!   log names it. Its first line is a header (`#vibromap-chunk {json}`, [`ChunkHeader`]:
//!   program version, study fingerprint, shard, instance range, the SHA-256 of its rows,
//!   session), so that a lost or damaged journal can be rebuilt from the chunks that verify
//!   against the study ([`super::chunks::recover`]). CSV readers skip it as a comment;
//! - `.vibromap.lock`: locked while a run works on the directory, so two runs never interleave;
//! - `results.csv`, `points.csv`, `manifest.json`, `plots/`…: assembled from the chunks once all
//!   are done; the header records the checksum of each ([`Journal::results`],
//!   [`Journal::outputs`]), so a damaged or deleted output is caught like a damaged chunk.
//!
//! Chunks are ranges of this directory's instance list (the study's, or a shard's, in grid
//! order). Under `--chunk-size N` chunk `k` is instances `kN .. (k+1)N` (as in format 1);
//! otherwise each chunk is sized by the work it holds (`study::compute::chunking`) and numbered in the
//! order it was started. `results.csv` is always assembled by reading the chunk files back in
//! instance order, and an instance's result does not depend on its chunk, so a resumed run, a
//! merged set of shards and an uninterrupted run give byte-identical `results.csv`.
//!
//! Format 1 (journal.json with every chunk inline, rewritten per chunk) is still read; the first
//! write of a resumed format-1 directory turns it into format 2 (the log first, then the header).

use super::chunks::{chunk_file, chunk_numbers_on_disk, ChunkHeader, CHUNK_HEADER_PREFIX};
use super::sums::{check_file, hex, verify_outputs, Damage, FileSum, OutputSum};
use crate::engine::gpu::Precision;
use crate::output::results::{parse_results, results_csv, write_atomic, ResultRow};
use crate::study::compute::run::EngineInfo;
use crate::study::definition::shard::ShardSpec;
use crate::study::Refusal;
use crate::study::{Backend, Study};
use anyhow::Context;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::Write;
use std::ops::Range;
use std::path::Path;

pub const JOURNAL_FILE: &str = "journal.json";
/// The append-only log of finished chunks beside the header.
pub const JOURNAL_LOG: &str = "journal.log";
/// Bumped whenever the journal's meaning changes. Format 1 is read and converted; others are
/// refused.
pub const JOURNAL_FORMAT: u32 = 2;

/// One invocation of `vibromap study` on this directory, and the engine it ran on. A GPU that
/// fails under `backend = "auto"` opens a new session on the CPU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    pub started_unix_s: u64,
    pub engine: EngineInfo,
}

/// One finished chunk: instances `first .. first + count` of this directory's instance list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

impl ChunkEntry {
    pub fn range(&self) -> Range<usize> {
        self.first..self.first + self.count
    }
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
    /// Instances per chunk when fixed (`--chunk-size`, or any format-1 journal); `None`: each
    /// chunk sized by its work (`study::compute::chunking`).
    pub chunk_size: Option<usize>,
    pub sessions: Vec<Session>,
    /// Sorted by `first`. In journal.log (format 2), inline in journal.json (format 1 only).
    #[serde(default, skip_serializing)]
    pub chunks: Vec<ChunkEntry>,
    /// Set once `results.csv` is written: the run is complete.
    pub results: Option<FileSum>,
    /// The other outputs written with `results.csv` (points.csv, plots/…, manifest.json), set
    /// together with `results`. Empty in journals of older versions, whose outputs are then not
    /// checked.
    #[serde(default)]
    pub outputs: Vec<OutputSum>,
    /// Set when the header changed since it was last saved (a session was added): saved before
    /// the next chunk that names the session is logged.
    #[serde(skip)]
    header_dirty: bool,
    /// Read from a format-1 journal: the next save writes the log first.
    #[serde(skip)]
    legacy: bool,
    /// Bytes of journal.log that hold complete lines; a longer log ends in a torn line that the
    /// next append cuts off.
    #[serde(skip)]
    log_len: u64,
}

/// Hash of the resolved study and the program version. The backend and the GPU's and CPU's
/// precisions are left out: they decide where the numbers are computed, not which numbers are
/// asked for, so a study started on a GPU may be finished on the CPU (each session's engine is
/// journalled).
pub fn fingerprint(study: &Study) -> String {
    let mut s = study.clone();
    s.backend = Backend::Auto;
    s.precision = Precision::F32;
    s.cpu_precision = Precision::F64;
    s.description.clear();
    let mut h = Sha256::new();
    h.update(concat!("vibromap ", env!("CARGO_PKG_VERSION"), "\n").as_bytes());
    h.update(serde_json::to_vec(&s).expect("a study serialises"));
    hex(&h.finalize())[..32].to_string()
}

impl Journal {
    pub fn new(
        study: &Study,
        shard: Option<ShardSpec>,
        instances: usize,
        chunk_size: Option<usize>,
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
            chunk_size: chunk_size.map(|c| c.max(1)),
            sessions: Vec::new(),
            chunks: Vec::new(),
            results: None,
            outputs: Vec::new(),
            header_dirty: true,
            legacy: false,
            log_len: 0,
        }
    }

    /// The journal in `dir`, `Ok(None)` when there is none, `Err` with a one-line reason when it
    /// cannot be read or is not a journal this program understands.
    pub fn load(dir: &Path) -> Result<Option<Journal>, Refusal> {
        let path = dir.join(JOURNAL_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(Refusal(format!("cannot read {}: {e}", path.display()))),
        };
        let mut j: Journal = serde_json::from_str(&text)
            .map_err(|e| format!("{} is damaged ({e})", path.display()))?;
        if !(j.format == JOURNAL_FORMAT || j.format == 1) || j.program != "vibromap" {
            return Err(Refusal(format!(
                "{} has journal format {} of `{}`; this program reads formats 1 and {JOURNAL_FORMAT}",
                path.display(),
                j.format,
                j.program
            )));
        }
        if j.format == 1 {
            // Format 1 kept its chunks inline and always had a fixed chunk size.
            if j.chunk_size.is_none() {
                return Err(Refusal(format!(
                    "{} (format 1) has no `chunk_size`: it was edited or damaged",
                    path.display()
                )));
            }
            j.legacy = true;
        } else {
            if !j.chunks.is_empty() {
                return Err(Refusal(format!(
                    "{} lists `chunks` inline, which format {JOURNAL_FORMAT} keeps in {JOURNAL_LOG}: it was edited or damaged",
                    path.display()
                )));
            }
            let (chunks, complete) = read_log(dir)?;
            j.chunks = chunks;
            j.chunks.sort_by_key(|c| c.first);
            j.log_len = complete;
        }
        j.header_dirty = false;
        j.study.validate().map_err(|e| {
            format!(
                "{} holds a `study` that is not valid ({e}): it was edited or damaged",
                path.display()
            )
        })?;
        j.validate().map_err(|e| {
            // Format 2 keeps the chunk list in the log, everything else in the header.
            let file = if j.format != 1 && e.0.starts_with("lists chunk") {
                JOURNAL_LOG
            } else {
                JOURNAL_FILE
            };
            format!("{}/{file} {e}: it was edited or damaged", dir.display())
        })?;
        Ok(Some(j))
    }

    /// The coverage is consistent: the instance count is the study's (or its shard's), chunk
    /// numbers are unique, ranges do not overlap and lie inside the instance list (aligned to the
    /// chunk size when it is fixed), files are named by their number, sessions exist. `Err`
    /// completes "journal.log …" (or "journal.json …").
    pub fn validate(&self) -> Result<(), Refusal> {
        if self.chunk_size == Some(0) {
            return Err("has chunk size 0".into());
        }
        let len = self.study.len();
        if self.instances_in_study != len {
            return Err(Refusal(format!(
                "records {} instances in the study, whose grid has {len}",
                self.instances_in_study
            )));
        }
        let owned = match self.shard {
            Some(s) if s.k >= 1 && s.k <= s.n => s.count(len),
            Some(s) => {
                return Err(Refusal(format!(
                    "names an impossible shard {}/{}",
                    s.k, s.n
                )))
            }
            None => len,
        };
        if owned == 0 {
            // `vibromap study --shard` refuses a shard without instances; a journal naming one
            // was edited (and would pass every check below with nothing in it).
            return Err(match self.shard {
                Some(s) => Refusal(format!(
                    "names `shard` {s}, which owns none of the study's {len} instances"
                )),
                None => "holds a study without instances".into(),
            });
        }
        if self.instances != owned {
            return Err(Refusal(format!(
                "records {} instances where its {} has {owned}",
                self.instances,
                self.shard
                    .map(|s| format!("shard {s}"))
                    .unwrap_or_else(|| "study".into())
            )));
        }
        if self.sessions.is_empty() && (!self.chunks.is_empty() || self.results.is_some()) {
            return Err(Refusal(format!(
                "has `sessions: []` but records {} finished chunk(s){} (each names the session that computed it)",
                self.chunks.len(),
                if self.results.is_some() { " and results.csv" } else { "" }
            )));
        }
        let mut numbers: Vec<usize> = self.chunks.iter().map(|c| c.chunk).collect();
        numbers.sort_unstable();
        if let Some(w) = numbers.windows(2).find(|w| w[0] == w[1]) {
            let c = self.chunks.iter().find(|c| c.chunk == w[0]).unwrap();
            return Err(Refusal(format!(
                "lists chunk {} twice (instances {}..{})",
                c.chunk,
                c.first,
                c.first + c.count
            )));
        }
        let mut end = 0usize;
        for c in &self.chunks {
            if c.count == 0
                || c.first
                    .checked_add(c.count)
                    .is_none_or(|e| e > self.instances)
            {
                return Err(Refusal(format!(
                    "lists chunk {} with instances {}..{}, beyond the {} instances",
                    c.chunk,
                    c.first,
                    c.first.saturating_add(c.count),
                    self.instances
                )));
            }
            if c.first < end {
                return Err(Refusal(format!(
                    "lists chunk {} with instances {}..{}, which overlap an earlier chunk's",
                    c.chunk,
                    c.first,
                    c.first + c.count
                )));
            }
            if let Some(cs) = self.chunk_size {
                let want = c.chunk.saturating_mul(cs)
                    ..(c.chunk.saturating_mul(cs).saturating_add(cs)).min(self.instances);
                if c.range() != want || c.file != chunk_file(c.chunk) {
                    return Err(Refusal(format!(
                        "lists chunk {} as {} with instances {}..{}, where it is {} with {}..{}",
                        c.chunk,
                        c.file,
                        c.first,
                        c.first + c.count,
                        chunk_file(c.chunk),
                        want.start,
                        want.end
                    )));
                }
            } else if c.file != chunk_file(c.chunk) {
                return Err(Refusal(format!(
                    "lists chunk {} as {}, where it is {}",
                    c.chunk,
                    c.file,
                    chunk_file(c.chunk)
                )));
            }
            if c.session >= self.sessions.len() {
                return Err(Refusal(format!(
                    "lists chunk {} from session {}, but has {} sessions",
                    c.chunk,
                    c.session,
                    self.sessions.len()
                )));
            }
            end = c.first + c.count;
        }
        if self.results.is_some() && !self.all_chunks_done() {
            return Err("records results.csv before every chunk is done".into());
        }
        Ok(())
    }

    /// Write the header (journal.json). A journal read from format 1 first writes its chunks
    /// into journal.log, so that no moment on disk has a format-2 header without its log.
    pub fn save(&mut self, dir: &Path) -> anyhow::Result<()> {
        if self.legacy {
            self.rewrite_log(dir)?;
            self.format = JOURNAL_FORMAT;
        }
        write_atomic(
            &dir.join(JOURNAL_FILE),
            serde_json::to_string_pretty(self)?.as_bytes(),
        )?;
        self.legacy = false;
        self.header_dirty = false;
        Ok(())
    }

    /// Replace journal.log by the chunks in memory (atomically): after a repair dropped some,
    /// or when a format-1 journal is converted.
    pub fn rewrite_log(&mut self, dir: &Path) -> anyhow::Result<()> {
        let mut text = Vec::new();
        for c in &self.chunks {
            serde_json::to_writer(&mut text, c)?;
            text.push(b'\n');
        }
        write_atomic(&dir.join(JOURNAL_LOG), &text)?;
        self.log_len = text.len() as u64;
        Ok(())
    }

    /// Record a new session (saved with the header before its first chunk is logged).
    pub fn push_session(&mut self, s: Session) -> usize {
        self.sessions.push(s);
        self.header_dirty = true;
        self.sessions.len() - 1
    }

    pub fn instances_done(&self) -> usize {
        self.chunks.iter().map(|c| c.count).sum()
    }

    pub fn all_chunks_done(&self) -> bool {
        self.instances_done() == self.instances
    }

    /// The ranges of positions no finished chunk covers, in order.
    pub fn missing_ranges(&self) -> Vec<Range<usize>> {
        let mut out = Vec::new();
        let mut at = 0;
        for c in &self.chunks {
            if c.first > at {
                out.push(at..c.first);
            }
            at = at.max(c.first + c.count);
        }
        if at < self.instances {
            out.push(at..self.instances);
        }
        out
    }

    /// The number the next chunk sized by work takes: after every chunk logged and every chunk
    /// file present, so that no file of this directory is ever reused for other instances.
    pub fn next_chunk_number(&self, dir: &Path) -> usize {
        let logged = self.chunks.iter().map(|c| c.chunk + 1).max().unwrap_or(0);
        let on_disk = chunk_numbers_on_disk(dir)
            .into_iter()
            .map(|n| n + 1)
            .max()
            .unwrap_or(0);
        logged.max(on_disk)
    }

    /// The positions `chunk` covers: the entry's, or for a fixed size the range its number
    /// implies.
    pub fn chunk_positions(&self, chunk: usize) -> Range<usize> {
        if let Some(c) = self.chunks.iter().find(|c| c.chunk == chunk) {
            return c.range();
        }
        match self.chunk_size {
            Some(cs) => self.chunk_positions_fixed(chunk, cs),
            None => 0..0,
        }
    }

    /// Write a finished chunk's rows (positions `first .. first + rows.len()`), then name it in
    /// the log. Only after the file's rename and the log line's fsync does the chunk count as
    /// done.
    pub fn record_chunk(
        &mut self,
        dir: &Path,
        chunk: usize,
        first: usize,
        rows: &[ResultRow],
        session: usize,
        wall_s: f64,
    ) -> anyhow::Result<()> {
        let range = first..first + rows.len();
        anyhow::ensure!(
            !rows.is_empty() && range.end <= self.instances,
            "chunk {chunk} has {} rows at {first}, outside the {} instances",
            rows.len(),
            self.instances
        );
        if let Some(cs) = self.chunk_size {
            anyhow::ensure!(
                range == self.chunk_positions_fixed(chunk, cs),
                "chunk {chunk} has {} rows at {first}, which is not chunk {chunk} of size {cs}",
                rows.len()
            );
        }
        let at = self.chunks.partition_point(|c| c.first < first);
        anyhow::ensure!(
            !self.chunks.iter().any(|c| c.chunk == chunk)
                && self.chunks.get(at).is_none_or(|c| c.first >= range.end)
                && (at == 0 || self.chunks[at - 1].first + self.chunks[at - 1].count <= first),
            "chunk {chunk} is already in the journal"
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
            first,
            count: rows.len(),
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
        if self.header_dirty || self.legacy {
            self.save(dir)?;
        }
        let entry = ChunkEntry {
            chunk,
            first,
            count: rows.len(),
            file,
            sum: FileSum::of(&bytes),
            session,
            wall_s,
        };
        self.append_log(dir, &entry)?;
        self.chunks.insert(at, entry);
        Ok(())
    }

    fn chunk_positions_fixed(&self, chunk: usize, cs: usize) -> Range<usize> {
        let first = chunk.saturating_mul(cs).min(self.instances);
        first..first.saturating_add(cs).min(self.instances)
    }

    /// Append one line to journal.log and fsync it; a torn line left by a kill is cut off first.
    fn append_log(&mut self, dir: &Path, entry: &ChunkEntry) -> anyhow::Result<()> {
        let path = dir.join(JOURNAL_LOG);
        let mut line = serde_json::to_vec(entry)?;
        line.push(b'\n');
        let write = || -> std::io::Result<()> {
            crate::output::fs::crash_point();
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)?;
            let len = f.metadata()?.len();
            if len != self.log_len {
                f.set_len(self.log_len)?;
            }
            f.write_all(&line)?;
            f.sync_data()?;
            if len == 0 && self.log_len == 0 {
                // A new file: its directory entry must be durable too.
                std::fs::File::open(dir)?.sync_all()?;
            }
            Ok(())
        };
        write().map_err(|e| {
            anyhow::Error::new(e).context(format!("cannot append to {}", path.display()))
        })?;
        self.log_len += line.len() as u64;
        Ok(())
    }

    /// Every file the journal vouches for that is missing or fails its checksum (read in
    /// blocks: any size in bounded memory).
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
    /// assembled again. The caller saves the header, then rewrites the log.
    pub fn drop_damaged(&mut self, damage: &[Damage]) {
        self.chunks
            .retain(|c| !damage.iter().any(|d| d.chunk == Some(c.chunk)));
        self.results = None;
        self.outputs.clear();
        self.header_dirty = true;
    }

    /// Instances the damaged chunks in `damage` held.
    pub fn instances_in(&self, damage: &[Damage]) -> usize {
        damage
            .iter()
            .filter_map(|d| d.chunk)
            .map(|c| self.chunk_positions(c).len())
            .sum()
    }

    /// Every finished chunk's rows, read back from its file (checked against its checksum) one
    /// chunk at a time, in instance order: `f(entry, rows)`.
    pub fn for_each_chunk(
        &self,
        dir: &Path,
        f: &mut dyn FnMut(&ChunkEntry, Vec<ResultRow>) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        for c in &self.chunks {
            let rows = self.read_chunk(dir, c)?;
            f(c, rows)?;
        }
        Ok(())
    }

    /// One chunk's rows, checked against its checksum and the study's design columns.
    pub fn read_chunk(&self, dir: &Path, c: &ChunkEntry) -> anyhow::Result<Vec<ResultRow>> {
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
        let (keys, rows) = parse_results(r, &path.display().to_string())?;
        anyhow::ensure!(
            keys == self.study.design_keys(),
            "{}: its design columns ({}) are not the study's ({})",
            path.display(),
            keys.join(", "),
            self.study.design_keys().join(", ")
        );
        anyhow::ensure!(
            rows.len() == c.count,
            "{}: {} rows where the journal recorded {}",
            path.display(),
            rows.len(),
            c.count
        );
        Ok(rows)
    }

    /// All finished rows in instance order (tests and small directories; a run streams them with
    /// [`Journal::for_each_chunk`]).
    pub fn read_rows(&self, dir: &Path) -> anyhow::Result<Vec<ResultRow>> {
        let mut rows = Vec::new();
        self.for_each_chunk(dir, &mut |_, r| {
            rows.extend(r);
            Ok(())
        })?;
        Ok(rows)
    }

    /// Compute time summed over the chunks.
    pub fn wall_s(&self) -> f64 {
        self.chunks.iter().map(|c| c.wall_s).sum()
    }
}

/// journal.log's entries and the length of its complete lines. A last line without its newline
/// is a kill during the append: ignored. Any other unreadable line is damage.
fn read_log(dir: &Path) -> Result<(Vec<ChunkEntry>, u64), Refusal> {
    let path = dir.join(JOURNAL_LOG);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(Refusal(format!("cannot read {}: {e}", path.display()))),
    };
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let body = &bytes[..complete];
    let body = body.strip_suffix(b"\n").unwrap_or(body);
    let mut out = Vec::new();
    if !body.is_empty() {
        for (k, line) in body.split(|&b| b == b'\n').enumerate() {
            let e: ChunkEntry = serde_json::from_slice(line)
                .map_err(|e| format!("{} line {} is damaged ({e})", path.display(), k + 1))?;
            out.push(e);
        }
    }
    Ok((out, complete as u64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::record::chunks::CHUNK_DIR;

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
        let mut j = Journal::new(&s, None, 5, Some(2));
        j.sessions.push(cpu_session());
        std::fs::create_dir_all(dir.path().join(CHUNK_DIR)).unwrap();
        assert_eq!(j.chunk_positions(2), 4..5);
        let rows: Vec<ResultRow> = s.instances()[..2]
            .iter()
            .map(|i| s.result_row(i, &crate::engine::Stats::diverged()))
            .collect();
        j.record_chunk(dir.path(), 0, 0, &rows, 0, 0.1).unwrap();
        assert!(
            j.record_chunk(dir.path(), 0, 0, &rows, 0, 0.1).is_err(),
            "a chunk is recorded once"
        );
        assert_eq!(j.missing_ranges(), vec![2..5]);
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
        let mut j = Journal::new(&s, None, 5, Some(2));
        j.sessions.push(cpu_session());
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
            .0
            .contains("lists chunk 0 twice"));
        let mut beyond = j.clone();
        beyond.chunks.push(entry(3, 6, 2));
        assert!(beyond
            .validate()
            .unwrap_err()
            .0
            .contains("beyond the 5 instances"));
        let mut shifted = j.clone();
        shifted.chunks[1] = entry(2, 3, 2);
        assert!(shifted.validate().unwrap_err().0.contains("where it is"));
        let mut count = j.clone();
        count.instances = 6;
        assert!(count
            .validate()
            .unwrap_err()
            .0
            .contains("records 6 instances"));
        let mut session = j.clone();
        session.chunks[0].session = 4;
        assert!(session.validate().unwrap_err().0.contains("session 4"));
    }

    fn cpu_session() -> Session {
        Session {
            started_unix_s: 0,
            engine: crate::study::compute::run::EngineInfo {
                backend: "cpu".into(),
                adapter: "test".into(),
                precision: Precision::F64,
                fallback_reason: None,
            },
        }
    }

    #[test]
    fn the_log_grows_by_one_line_per_chunk_a_torn_tail_is_dropped_and_a_damaged_line_refused() {
        let dir = tempfile::tempdir().unwrap();
        let s = study(&TINY.replace("[130.0, 135.0]", "[130.0, 131.0, 132.0, 133.0, 135.0]"));
        let mut j = Journal::new(&s, None, 5, None);
        j.push_session(cpu_session());
        std::fs::create_dir_all(dir.path().join(CHUNK_DIR)).unwrap();
        let rows = |r: std::ops::Range<usize>| -> Vec<ResultRow> {
            r.map(|i| s.result_row(&s.instance(i), &crate::engine::Stats::diverged()))
                .collect()
        };
        // Chunks sized by work: any ranges, numbered in order, recorded out of order.
        j.record_chunk(dir.path(), 0, 0, &rows(0..3), 0, 0.1)
            .unwrap();
        let header = std::fs::read(dir.path().join(JOURNAL_FILE)).unwrap();
        j.record_chunk(dir.path(), 1, 4, &rows(4..5), 0, 0.1)
            .unwrap();
        assert_eq!(
            std::fs::read(dir.path().join(JOURNAL_FILE)).unwrap(),
            header,
            "a chunk of a saved session does not rewrite the header"
        );
        assert!(
            j.record_chunk(dir.path(), 2, 2, &rows(2..4), 0, 0.1)
                .is_err(),
            "an overlapping range is refused"
        );
        assert_eq!(j.missing_ranges(), vec![3..4]);
        let log = std::fs::read_to_string(dir.path().join(JOURNAL_LOG)).unwrap();
        assert_eq!(log.lines().count(), 2);
        // A kill during the next append: half a line, ignored on load, cut off by the next one.
        let mut torn = log.clone().into_bytes();
        torn.extend_from_slice(b"{\"chunk\": 2, \"fir");
        std::fs::write(dir.path().join(JOURNAL_LOG), &torn).unwrap();
        let mut back = Journal::load(dir.path()).unwrap().unwrap();
        assert_eq!((back.chunks.len(), back.instances_done()), (2, 4));
        back.record_chunk(dir.path(), 2, 3, &rows(3..4), 0, 0.1)
            .unwrap();
        let back = Journal::load(dir.path()).unwrap().unwrap();
        assert!(back.all_chunks_done());
        let indices: Vec<usize> = back
            .read_rows(dir.path())
            .unwrap()
            .iter()
            .map(|r| r.index)
            .collect();
        assert_eq!(indices, vec![0, 1, 2, 3, 4]);
        assert_eq!(
            std::fs::read_to_string(dir.path().join(JOURNAL_LOG))
                .unwrap()
                .lines()
                .count(),
            3
        );
        // A damaged line that is not the last is damage, named with its line.
        let text = std::fs::read_to_string(dir.path().join(JOURNAL_LOG)).unwrap();
        std::fs::write(dir.path().join(JOURNAL_LOG), text.replacen("{", "{x", 1)).unwrap();
        let err = Journal::load(dir.path()).unwrap_err();
        assert!(err.0.contains("journal.log line 1 is damaged"), "{err}");
    }

    #[test]
    fn a_format_1_journal_is_read_and_converted_on_its_first_save() {
        let dir = tempfile::tempdir().unwrap();
        let s = study(&TINY.replace("[130.0, 135.0]", "[130.0, 131.0, 132.0, 133.0, 135.0]"));
        let mut j = Journal::new(&s, None, 5, Some(2));
        j.push_session(cpu_session());
        std::fs::create_dir_all(dir.path().join(CHUNK_DIR)).unwrap();
        let rows: Vec<ResultRow> = (0..2)
            .map(|i| s.result_row(&s.instance(i), &crate::engine::Stats::diverged()))
            .collect();
        j.record_chunk(dir.path(), 0, 0, &rows, 0, 0.1).unwrap();
        // Format 1: the chunks inline, no log.
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(JOURNAL_FILE)).unwrap()).unwrap();
        v["format"] = 1.into();
        v["chunks"] = serde_json::to_value(&j.chunks).unwrap();
        std::fs::write(dir.path().join(JOURNAL_FILE), v.to_string()).unwrap();
        std::fs::remove_file(dir.path().join(JOURNAL_LOG)).unwrap();
        let mut old = Journal::load(dir.path()).unwrap().unwrap();
        assert_eq!((old.format, old.chunks.clone()), (1, j.chunks.clone()));
        assert_eq!(old.verify(dir.path()), vec![]);
        old.save(dir.path()).unwrap();
        let new = Journal::load(dir.path()).unwrap().unwrap();
        assert_eq!((new.format, new.chunks.clone()), (2, j.chunks.clone()));
        let text = std::fs::read_to_string(dir.path().join(JOURNAL_FILE)).unwrap();
        assert!(
            !text.contains("\"chunks\""),
            "format 2 keeps no chunks in journal.json"
        );
    }
}
