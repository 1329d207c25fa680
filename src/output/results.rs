//! The tidy results table (one row per instance), the per-point table (replicas combined) and the
//! JSON manifest of a study run. Files are written to a temporary name, fsynced and renamed, so a
//! reader never sees half a file.

use crate::engine::Stats;
use crate::study::run::status;
use crate::study::Instance;
use anyhow::Context;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// Columns of results.csv, in order.
pub const RESULT_COLUMNS: [&str; 21] = [
    "index",
    "omega_ss",
    "feed_mass",
    "eccentricity",
    "replica",
    "phi0",
    "status",
    "velocity_mean",
    "velocity_stderr",
    "velocity_first_half",
    "velocity_second_half",
    "phidot_mean",
    "amp_x",
    "amp_y",
    "vibration_angle_deg",
    "elim1_amp",
    "elim2_amp",
    "throw_coefficient",
    "foundation_force_peak",
    "settled",
    "settle_time",
];

/// One row of results.csv.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct ResultRow {
    pub index: usize,
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    pub replica: u32,
    pub phi0: f64,
    pub status: String,
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub velocity_first_half: f64,
    pub velocity_second_half: f64,
    pub phidot_mean: f64,
    pub amp_x: f64,
    pub amp_y: f64,
    pub vibration_angle_deg: f64,
    pub elim1_amp: f64,
    pub elim2_amp: f64,
    pub throw_coefficient: f64,
    pub foundation_force_peak: f64,
    pub settled: bool,
    /// Time settled before averaging (s): the detected steady state or the cap.
    #[serde(default)]
    pub settle_time: f64,
}

impl ResultRow {
    pub fn new(i: &Instance, s: &Stats) -> Self {
        Self {
            index: i.index,
            omega_ss: i.omega_ss,
            feed_mass: i.feed_mass,
            eccentricity: i.eccentricity,
            replica: i.replica,
            phi0: i.phi0,
            status: status(s).to_string(),
            velocity_mean: s.velocity_mean,
            velocity_stderr: s.velocity_stderr,
            velocity_first_half: s.velocity_first_half,
            velocity_second_half: s.velocity_second_half,
            phidot_mean: s.phidot_mean,
            amp_x: s.amp_x,
            amp_y: s.amp_y,
            vibration_angle_deg: s.vibration_angle_deg,
            elim1_amp: s.elim1_amp,
            elim2_amp: s.elim2_amp,
            throw_coefficient: s.throw_coefficient,
            foundation_force_peak: s.foundation_force_peak,
            settled: s.settled,
            settle_time: s.settle_time,
        }
    }

    /// The row as Stats again (for combining replicas).
    pub fn stats(&self) -> Stats {
        Stats {
            velocity_mean: self.velocity_mean,
            velocity_stderr: self.velocity_stderr,
            velocity_replica_min: self.velocity_mean,
            velocity_replica_max: self.velocity_mean,
            velocity_first_half: self.velocity_first_half,
            velocity_second_half: self.velocity_second_half,
            phidot_mean: self.phidot_mean,
            amp_x: self.amp_x,
            amp_y: self.amp_y,
            vibration_angle_deg: self.vibration_angle_deg,
            elim1_amp: self.elim1_amp,
            elim2_amp: self.elim2_amp,
            throw_coefficient: self.throw_coefficient,
            foundation_force_peak: self.foundation_force_peak,
            settled: self.settled,
            diverged: self.status == "diverged",
            replicas: 1,
            settle_time: self.settle_time,
        }
    }
}

/// One operating point with its replicas combined (points.csv).
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq)]
pub struct PointRow {
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    pub replicas: u32,
    pub status: String,
    pub velocity_mean: f64,
    pub velocity_stderr: f64,
    pub velocity_replica_min: f64,
    pub velocity_replica_max: f64,
    pub phidot_mean: f64,
    pub amp_x: f64,
    pub amp_y: f64,
    pub vibration_angle_deg: f64,
    pub elim1_amp: f64,
    pub elim2_amp: f64,
    pub throw_coefficient: f64,
    pub foundation_force_peak: f64,
}

/// One operating point: its axis values (ω_ss, feed mass, e) and its replicas' statistics combined.
pub type CombinedPoint = ((f64, f64, f64), Stats);

/// Group the rows of each operating point (consecutive replicas of the grid) and combine them.
pub fn combined_points(rows: &[ResultRow]) -> Vec<CombinedPoint> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < rows.len() {
        let key = (rows[i].omega_ss, rows[i].feed_mass, rows[i].eccentricity);
        let mut j = i;
        while j < rows.len() && (rows[j].omega_ss, rows[j].feed_mass, rows[j].eccentricity) == key {
            j += 1;
        }
        let stats: Vec<Stats> = rows[i..j].iter().map(|r| r.stats()).collect();
        out.push((key, Stats::combine(&stats)));
        i = j;
    }
    out
}

/// The rows of points.csv: [`combined_points`] as table rows.
pub fn combine_points(rows: &[ResultRow]) -> Vec<PointRow> {
    combined_points(rows)
        .into_iter()
        .map(|(key, s)| PointRow {
            omega_ss: key.0,
            feed_mass: key.1,
            eccentricity: key.2,
            replicas: s.replicas,
            status: status(&s).to_string(),
            velocity_mean: s.velocity_mean,
            velocity_stderr: s.velocity_stderr,
            velocity_replica_min: s.velocity_replica_min,
            velocity_replica_max: s.velocity_replica_max,
            phidot_mean: s.phidot_mean,
            amp_x: s.amp_x,
            amp_y: s.amp_y,
            vibration_angle_deg: s.vibration_angle_deg,
            elim1_amp: s.elim1_amp,
            elim2_amp: s.elim2_amp,
            throw_coefficient: s.throw_coefficient,
            foundation_force_peak: s.foundation_force_peak,
        })
        .collect()
}

/// Write `bytes` to `path` atomically: temporary file in the same directory, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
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
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    };
    write()
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            anyhow::Error::new(e)
        })
        .with_context(|| format!("cannot write {}", path.display()))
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

/// Serialise rows as CSV into memory.
pub fn csv_bytes<T: Serialize>(rows: &[T]) -> anyhow::Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)?;
    }
    Ok(w.into_inner().map_err(|e| anyhow::anyhow!("{e}"))?)
}

/// Read results.csv back.
pub fn read_results(path: &Path) -> anyhow::Result<Vec<ResultRow>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut out = Vec::new();
    for (i, row) in r.deserialize().enumerate() {
        out.push(row.with_context(|| format!("{}: row {} is malformed", path.display(), i + 1))?);
    }
    Ok(out)
}
