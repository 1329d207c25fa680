//! The tidy results table (one row per instance), the per-point table (replicas combined) and the
//! serialisation to and from CSV. Files are put in place by [`crate::output::fs`].

use crate::engine::{Stats, Status};
use crate::output::table::TableError;
use serde::Serialize;
use std::path::Path;

/// The atomic write and the crash-point hooks live in [`crate::output::fs`]; re-exported here for
/// the callers that have always found them in this module.
pub use crate::output::fs::{crash_point, write_atomic};

/// Columns of results.csv, in order.
pub const RESULT_COLUMNS: [&str; 23] = [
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
    "average_time",
    "average_target_met",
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
    /// Time averaged (s): `t_average`, or less where a precision target ended the window.
    #[serde(default)]
    pub average_time: f64,
    /// Whether the precision target (`average_tolerance`) was met; empty without a target.
    #[serde(default)]
    pub average_target_met: Option<bool>,
    /// The values of the study's design axes, in the order of its keys; written as columns named
    /// by the keys after `eccentricity` ([`results_csv`]), absent when the study has none.
    #[serde(skip)]
    pub design: Vec<f64>,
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
            average_time: self.average_time,
            target_met: self.average_target_met,
            instance_time: self.settle_time + self.average_time,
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
    /// Time integrated over the point's runs (s): settling plus averaging, the effort it cost.
    #[serde(default)]
    pub instance_time: f64,
    /// The design axes' values, as in [`ResultRow::design`].
    #[serde(skip)]
    pub design: Vec<f64>,
    /// An ensemble's attractor count and direction certainty (`output::attractors`), written
    /// as the last columns of points.csv when the study is an ensemble.
    #[serde(skip)]
    pub ensemble: Option<EnsembleColumns>,
}

/// One operating point: its axis values (ω_ss, feed mass, e), its design values and its
/// replicas' statistics combined.
pub type CombinedPoint = ((f64, f64, f64), Vec<f64>, Stats);

/// The rows of each operating point (consecutive replicas of the grid), as slices.
pub fn group_points(rows: &[ResultRow]) -> Vec<&[ResultRow]> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < rows.len() {
        let mut j = i;
        while j < rows.len() && same_point(&rows[j], &rows[i]) {
            j += 1;
        }
        out.push(&rows[i..j]);
        i = j;
    }
    out
}

/// Group the rows of each operating point (consecutive replicas of the grid) and combine them.
pub fn combined_points(rows: &[ResultRow]) -> Vec<CombinedPoint> {
    group_points(rows).into_iter().map(combined_point).collect()
}

/// Whether two rows are replicas of one operating point.
pub fn same_point(a: &ResultRow, b: &ResultRow) -> bool {
    (a.omega_ss, a.feed_mass, a.eccentricity) == (b.omega_ss, b.feed_mass, b.eccentricity)
        && a.design == b.design
}

/// The replicas `rows` of one operating point, combined.
pub fn combined_point(rows: &[ResultRow]) -> CombinedPoint {
    let r0 = &rows[0];
    let stats: Vec<Stats> = rows.iter().map(|r| r.stats()).collect();
    (
        (r0.omega_ss, r0.feed_mass, r0.eccentricity),
        r0.design.clone(),
        Stats::combine(&stats),
    )
}

/// The rows of points.csv: [`combined_points`] as table rows.
pub fn combine_points(rows: &[ResultRow]) -> Vec<PointRow> {
    combined_points(rows).into_iter().map(point_row).collect()
}

/// One combined point as a row of points.csv.
pub fn point_row((key, design, s): CombinedPoint) -> PointRow {
    PointRow {
        design,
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
        instance_time: s.instance_time,
        ensemble: None,
    }
}

/// Bytes of a CSV table without its header line (the continuation of a table streamed in
/// parts: every part is serialised alone, and a row's text does not depend on the others).
pub fn without_header(csv: &[u8]) -> &[u8] {
    match csv.iter().position(|&b| b == b'\n') {
        Some(i) => &csv[i + 1..],
        None => &[],
    }
}

/// Serialise rows as CSV into memory.
pub fn csv_bytes<T: Serialize>(rows: &[T]) -> Result<Vec<u8>, TableError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r)?;
    }
    Ok(w.into_inner().map_err(|e| e.into_error())?)
}

/// A table row that carries a study's design values beside its fixed columns.
pub trait DesignValues {
    fn design(&self) -> &[f64];
    fn set_design(&mut self, values: Vec<f64>);
}

/// `DesignValues` for row types whose design values are a field `design: Vec<f64>`.
macro_rules! design_values_field {
    ($($row:ty),+) => {$(
        impl $crate::output::results::DesignValues for $row {
            fn design(&self) -> &[f64] {
                &self.design
            }
            fn set_design(&mut self, values: Vec<f64>) {
                self.design = values;
            }
        }
    )+};
}
pub(crate) use design_values_field;

design_values_field!(ResultRow, PointRow);

pub use crate::output::attractors::{AttractorRow, EnsembleColumns};

/// The design columns come right after the grid's own axes, so that a row reads as "where" then
/// "what was measured".
const DESIGN_COLUMNS_AFTER: &str = "eccentricity";

/// results.csv (or a chunk's body): the fixed columns with one column per design key spliced in
/// after `eccentricity`. Without design keys the bytes are exactly [`csv_bytes`]'s.
pub fn results_csv(design_keys: &[String], rows: &[ResultRow]) -> Result<Vec<u8>, TableError> {
    csv_with_design(design_keys, rows, DESIGN_COLUMNS_AFTER)
}

/// points.csv, with the design columns placed as in [`results_csv`].
/// An ensemble's points (every row with its [`EnsembleColumns`]) end with those columns.
pub fn points_csv(design_keys: &[String], rows: &[PointRow]) -> Result<Vec<u8>, TableError> {
    let fixed = csv_with_design(design_keys, rows, DESIGN_COLUMNS_AFTER)?;
    let extra: Option<Vec<EnsembleColumns>> = rows.iter().map(|r| r.ensemble).collect();
    match extra {
        Some(extra) if !rows.is_empty() => append_columns(&fixed, &csv_bytes(&extra)?),
        _ => Ok(fixed),
    }
}

/// attractors.csv (or a part of it), with the design columns placed as in [`results_csv`].
pub fn attractors_csv(
    design_keys: &[String],
    rows: &[AttractorRow],
) -> Result<Vec<u8>, TableError> {
    csv_with_design(design_keys, rows, DESIGN_COLUMNS_AFTER)
}

/// Two tables of the same rows side by side: `right`'s columns after `left`'s.
pub fn append_columns(left: &[u8], right: &[u8]) -> Result<Vec<u8>, TableError> {
    let mut a = csv::Reader::from_reader(left);
    let mut b = csv::Reader::from_reader(right);
    let mut out = csv::Writer::from_writer(Vec::new());
    let mut header = a.headers()?.clone();
    header.extend(b.headers()?.iter());
    out.write_record(&header)?;
    for (x, y) in a.records().zip(b.records()) {
        let mut row = x?;
        row.extend(y?.iter());
        out.write_record(&row)?;
    }
    Ok(out.into_inner().map_err(|e| e.into_error())?)
}

/// Any table of rows with design values: the fixed columns as serde writes them, with one
/// column per design key spliced in after the column `after`. Without design keys the bytes are
/// exactly [`csv_bytes`]'s.
pub fn csv_with_design<T: Serialize + DesignValues>(
    keys: &[String],
    rows: &[T],
    after: &str,
) -> Result<Vec<u8>, TableError> {
    let fixed = csv_bytes(rows)?;
    // No rows, no header (serde names the columns from a row): as without design columns.
    if keys.is_empty() || rows.is_empty() {
        return Ok(fixed);
    }
    // Both parts go through the same serialiser, so a design value is formatted exactly as the
    // fixed columns' numbers are.
    let mut reader = csv::Reader::from_reader(fixed.as_slice());
    let headers = reader.headers()?.clone();
    let at = 1 + headers
        .iter()
        .position(|h| h == after)
        .ok_or_else(|| TableError::NoAnchor(after.to_string()))?;
    let splice = |fixed: &csv::StringRecord, design: &csv::StringRecord| {
        let mut out = csv::StringRecord::new();
        fixed.iter().take(at).for_each(|f| out.push_field(f));
        design.iter().for_each(|f| out.push_field(f));
        fixed.iter().skip(at).for_each(|f| out.push_field(f));
        out
    };
    if let Some(row) = rows.iter().find(|r| r.design().len() != keys.len()) {
        return Err(TableError::DesignCount {
            got: row.design().len(),
            want: keys.len(),
        });
    }
    // All rows' design values as one headerless table, read back record by record.
    let mut design = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    for row in rows {
        design.serialize(row.design())?;
    }
    let design = design.into_inner().map_err(|e| e.into_error())?;
    let mut design = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(design.as_slice());
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(&splice(&headers, &csv::StringRecord::from(keys.to_vec())))?;
    for (record, values) in reader.records().zip(design.records()) {
        w.write_record(&splice(&record?, &values?))?;
    }
    Ok(w.into_inner().map_err(|e| e.into_error())?)
}

/// Rows of results.csv from any reader, with the names of its design columns (every column that
/// is not one of [`RESULT_COLUMNS`]; each must hold numbers). `what` names the source in errors.
pub fn parse_results<R: std::io::Read>(
    reader: csv::Reader<R>,
    what: &str,
) -> Result<(Vec<String>, Vec<ResultRow>), TableError> {
    parse_with_design(reader, &RESULT_COLUMNS, what)
}

/// Rows of points.csv from any reader, as [`parse_results`].
pub fn parse_points<R: std::io::Read>(
    reader: csv::Reader<R>,
    what: &str,
) -> Result<(Vec<String>, Vec<PointRow>), TableError> {
    parse_with_design(reader, &POINT_COLUMNS, what)
}

/// Columns of points.csv, in order (without design columns).
pub const POINT_COLUMNS: [&str; 18] = [
    "omega_ss",
    "feed_mass",
    "eccentricity",
    "replicas",
    "status",
    "velocity_mean",
    "velocity_stderr",
    "velocity_replica_min",
    "velocity_replica_max",
    "phidot_mean",
    "amp_x",
    "amp_y",
    "vibration_angle_deg",
    "elim1_amp",
    "elim2_amp",
    "throw_coefficient",
    "foundation_force_peak",
    "instance_time",
];

fn parse_with_design<R: std::io::Read, T: serde::de::DeserializeOwned + DesignValues>(
    reader: csv::Reader<R>,
    fixed: &[&str],
    what: &str,
) -> Result<(Vec<String>, Vec<T>), TableError> {
    let mut out = Vec::new();
    let keys = each_with_design(reader, fixed, what, &mut |_, row: T| {
        out.push(row);
        Ok(())
    })?;
    Ok((keys, out))
}

/// Every row of results.csv from any reader, one at a time (a file of any size in bounded
/// memory): `f(keys, row)` with the names of the design columns. Errors as [`parse_results`].
pub fn each_result<R: std::io::Read>(
    reader: csv::Reader<R>,
    what: &str,
    f: &mut dyn FnMut(&[String], ResultRow) -> Result<(), TableError>,
) -> Result<Vec<String>, TableError> {
    each_with_design(reader, &RESULT_COLUMNS, what, f)
}

fn each_with_design<R: std::io::Read, T: serde::de::DeserializeOwned + DesignValues>(
    mut reader: csv::Reader<R>,
    fixed: &[&str],
    what: &str,
    f: &mut dyn FnMut(&[String], T) -> Result<(), TableError>,
) -> Result<Vec<String>, TableError> {
    let headers = reader
        .headers()
        .map_err(|err| TableError::Header {
            what: what.to_string(),
            err,
        })?
        .clone();
    let design_at: Vec<usize> = (0..headers.len())
        .filter(|&i| !fixed.contains(&&headers[i]))
        .collect();
    let keys: Vec<String> = design_at.iter().map(|&i| headers[i].to_string()).collect();
    let kept: csv::StringRecord = (0..headers.len())
        .filter(|i| !design_at.contains(i))
        .map(|i| &headers[i])
        .collect();
    for (n, record) in reader.records().enumerate() {
        let malformed = |err| TableError::Row {
            what: what.to_string(),
            row: n + 1,
            err,
        };
        let record = record.map_err(malformed)?;
        let mut design = Vec::with_capacity(design_at.len());
        for (&i, key) in design_at.iter().zip(&keys) {
            let text = record.get(i).unwrap_or("");
            let value: f64 = text.parse().map_err(|_| TableError::DesignValue {
                what: what.to_string(),
                row: n + 1,
                key: key.clone(),
                text: text.to_string(),
            })?;
            design.push(value);
        }
        let rest: csv::StringRecord = (0..record.len())
            .filter(|i| !design_at.contains(i))
            .map(|i| &record[i])
            .collect();
        let mut row: T = rest.deserialize(Some(&kept)).map_err(malformed)?;
        row.set_design(design);
        f(&keys, row)?;
    }
    Ok(keys)
}

/// Read results.csv back (design values included; [`read_results_with_keys`] also names them).
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>, TableError> {
    Ok(read_results_with_keys(path)?.1)
}

/// Read results.csv back with the names of its design columns.
pub fn read_results_with_keys(path: &Path) -> Result<(Vec<String>, Vec<ResultRow>), TableError> {
    let r = csv::Reader::from_path(path).map_err(|err| TableError::Open {
        path: path.to_path_buf(),
        err,
    })?;
    parse_results(r, &path.display().to_string())
}
