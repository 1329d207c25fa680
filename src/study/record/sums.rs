//! The sums the record checks files against: size and SHA-256 of a file's bytes (`FileSum`, read
//! in blocks so that a file of any size is summed in bounded memory), a writer that sums what it
//! streams (`SummingWriter`), one output's sum (`OutputSum`), and what a check finds (`Damage`).

use anyhow::Context;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::io::{Read, Write};
use std::path::Path;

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

    /// The sum of everything `r` yields, read in blocks (a file of any size in bounded memory).
    pub fn of_reader(mut r: impl Read) -> std::io::Result<FileSum> {
        let mut h = Sha256::new();
        let mut buf = vec![0u8; 1 << 20];
        let mut bytes = 0u64;
        loop {
            let n = match r.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            h.update(&buf[..n]);
            bytes += n as u64;
        }
        Ok(FileSum {
            bytes,
            sha256: hex(&h.finalize()),
        })
    }
}

/// A writer that sums what passes through it, for files streamed to disk (results.csv,
/// points.csv) whose sum the journal records.
pub struct SummingWriter<W: Write> {
    inner: W,
    hash: Sha256,
    bytes: u64,
}

impl<W: Write> SummingWriter<W> {
    pub fn new(inner: W) -> Self {
        SummingWriter {
            inner,
            hash: Sha256::new(),
            bytes: 0,
        }
    }

    /// The sum of what was written, and the inner writer.
    pub fn finish(self) -> (FileSum, W) {
        (
            FileSum {
                bytes: self.bytes,
                sha256: hex(&self.hash.finalize()),
            },
            self.inner,
        )
    }
}

impl<W: Write> Write for SummingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.update(&buf[..n]);
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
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
        let f = std::fs::File::open(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Ok(OutputSum {
            file: file.to_string(),
            sum: FileSum::of_reader(f)
                .with_context(|| format!("cannot read {}", path.display()))?,
        })
    }
}

/// A file the journal vouches for that is missing or does not match its checksum.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    pub file: String,
    pub what: String,
    /// The chunk it belongs to (`None`: results.csv or another output).
    pub chunk: Option<usize>,
}

/// `damage` without report.html's: the page is written again by `vibromap report` from the
/// files it shows, so a deleted or edited page is no reason to distrust them.
pub fn damage_but_the_page(damage: Vec<Damage>) -> Vec<Damage> {
    damage
        .into_iter()
        .filter(|d| d.file != crate::output::own::REPORT_FILE)
        .collect()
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

/// Whether `path` is missing or differs from `sum`, in words (read in blocks).
pub(super) fn check_file(path: &Path, sum: &FileSum) -> Option<String> {
    let len = match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Some("missing".into()),
        Err(e) => return Some(format!("unreadable: {e}")),
        Ok(m) => m.len(),
    };
    if len < sum.bytes {
        return Some(format!(
            "{len} bytes where the journal recorded {}: truncated",
            sum.bytes
        ));
    }
    if len != sum.bytes {
        return Some(format!(
            "{len} bytes where the journal recorded {}: edited",
            sum.bytes
        ));
    }
    match std::fs::File::open(path).and_then(FileSum::of_reader) {
        Err(e) => Some(format!("unreadable: {e}")),
        Ok(s) if s != *sum => {
            Some("checksum differs from the journal's: edited or corrupted".into())
        }
        Ok(_) => None,
    }
}

pub(super) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
