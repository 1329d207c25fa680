//! The tidy results table (one row per instance), the per-point table (replicas combined) and the
//! serialisation to and from CSV. Files are put in place by [`crate::output::fs`].

use crate::engine::{Stats, Status};
use anyhow::Context;
use serde::Serialize;
use std::path::Path;

/// The atomic write and the crash-point hooks live in [`crate::output::fs`]; re-exported here for
/// the callers that have always found them in this module.
pub use crate::output::fs::{crash_point, write_atomic};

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
    pub status: Status,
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

/// `ResultRow::new(&Instance, &Stats)` is defined beside `Instance` in `study`, the layer above.
impl ResultRow {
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
            diverged: self.status == Status::Diverged,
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
    pub status: Status,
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
            status: Status::of(&s),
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
