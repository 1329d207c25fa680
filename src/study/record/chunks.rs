//! The chunk files of `chunks/`: their naming, their header line (enough to verify a chunk
//! against a study without the journal), and the rebuild of a lost or damaged journal from the
//! chunk files that verify (`recover`).

use super::journal::{fingerprint, ChunkEntry, Journal, Session};
use super::sums::FileSum;
use crate::output::own::{no_dirs, Owned};
use crate::output::results::parse_results;
use crate::study::definition::shard::{grid_index, ShardSpec};
use crate::study::Refusal;
use crate::study::Study;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The first bytes of a chunk file's header line.
pub const CHUNK_HEADER_PREFIX: &str = "#vibromap-chunk ";

pub const CHUNK_DIR: &str = "chunks";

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
    /// The journal's fixed chunk size, `None` when chunks are sized by work.
    pub chunk_size: Option<usize>,
    pub chunk: usize,
    pub first: usize,
    pub count: usize,
    /// Size and SHA-256 of the CSV that follows the header line.
    pub rows: FileSum,
    pub session: Session,
    pub wall_s: f64,
}

/// Split a chunk file into its header (`None` for chunk files of older versions) and its CSV.
pub fn split_chunk(bytes: &[u8]) -> Result<(Option<ChunkHeader>, &[u8]), Refusal> {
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

pub fn chunk_file(chunk: usize) -> String {
    format!("{CHUNK_DIR}/chunk-{chunk:06}.csv")
}

/// Whether `dir/chunks/` holds any chunk file.
pub fn has_chunk_files(dir: &Path) -> bool {
    !chunk_file_names(dir).is_empty()
}

/// The numbers of the chunk files in `dir/chunks/`.
pub(super) fn chunk_numbers_on_disk(dir: &Path) -> Vec<usize> {
    chunk_file_names(dir)
        .iter()
        .filter_map(|n| n.strip_prefix("chunk-")?.strip_suffix(".csv")?.parse().ok())
        .collect()
}

fn chunk_file_names(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir.join(CHUNK_DIR))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_str().map(str::to_string))
                .filter(|n| is_chunk_file(n))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// Rebuild the journal of `dir` from the chunk files in `dir/chunks/` that verify against
/// `study` (run as `shard`, `instances` positions): each file's header must name this program
/// version, study and shard, its rows must match the header's checksum and be the study's
/// instances of the range the header names. Verified chunks whose ranges overlap an earlier one
/// are rejected (the earlier start, then the longer, wins). The journal keeps the fixed chunk
/// size the verified chunks share, or `chunk_size` (the one asked for) when none verified;
/// otherwise chunks are sized by work.
pub fn recover(
    dir: &Path,
    study: &Study,
    shard: Option<ShardSpec>,
    instances: usize,
    chunk_size: Option<usize>,
) -> Recovery {
    let fp = fingerprint(study);
    let names = chunk_file_names(dir);
    let mut rejected = Vec::new();
    let mut foreign = false;
    let mut good: Vec<(String, ChunkHeader, FileSum)> = Vec::new();
    for n in &names {
        let file = format!("{CHUNK_DIR}/{n}");
        let number: Option<usize> = n
            .strip_prefix("chunk-")
            .and_then(|x| x.strip_suffix(".csv"))
            .and_then(|x| x.parse().ok());
        let check = || -> Result<(ChunkHeader, FileSum), (String, bool)> {
            let bytes =
                std::fs::read(dir.join(&file)).map_err(|e| (format!("unreadable: {e}"), false))?;
            let (h, body) = split_chunk(&bytes).map_err(|e| (e.0, false))?;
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
            let aligned = match h.chunk_size {
                Some(cs) => {
                    cs > 0
                        && h.first == h.chunk.saturating_mul(cs)
                        && h.count == cs.min(instances.saturating_sub(h.first))
                }
                None => true,
            };
            let ok_range = h.instances == instances
                && aligned
                && h.count > 0
                && h.first.checked_add(h.count).is_some_and(|e| e <= instances);
            if !ok_range {
                return Err((
                    format!(
                        "its header's instance range {}..{} is not chunk {} of this run",
                        h.first,
                        h.first.saturating_add(h.count),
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
            let same = keys == study.design_keys()
                && rows.len() == h.count
                && rows.iter().enumerate().all(|(k, r)| {
                    let i = study.instance(grid_index(shard, h.first + k));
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
            Ok((h, FileSum::of(&bytes)))
        };
        match check() {
            Ok((h, sum)) => good.push((file, h, sum)),
            Err((why, other)) => {
                foreign |= other;
                rejected.push((file, why));
            }
        }
    }
    // A fixed chunk size survives only when every verified chunk was written with it.
    let sizes: Vec<Option<usize>> = good.iter().map(|g| g.1.chunk_size).collect();
    let fixed = match sizes.first() {
        Some(&first) if sizes.iter().all(|&s| s == first) => first,
        Some(_) => None,
        None => chunk_size,
    };
    let mut journal = Journal::new(study, shard, instances, fixed);
    good.sort_by_key(|g| (g.1.first, std::cmp::Reverse(g.1.count)));
    let mut end = 0usize;
    let mut recovered = 0;
    for (file, h, sum) in good {
        if h.first < end {
            rejected.push((
                file,
                format!(
                    "its instances {}..{} overlap those of a chunk already recovered",
                    h.first,
                    h.first + h.count
                ),
            ));
            continue;
        }
        end = h.first + h.count;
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
    rejected.sort();
    Recovery {
        journal,
        files: names.len(),
        recovered,
        rejected,
        foreign,
    }
}

/// `chunk-NNNNNN.csv` ([`crate::study::record::chunks::chunk_file`]).
pub fn is_chunk_file(name: &str) -> bool {
    crate::output::own::is_numbered(name, "chunk-", 6, ".csv")
}

/// `chunks/`.
pub static CHUNKS: Owned = Owned {
    files: is_chunk_file,
    dirs: no_dirs,
};
