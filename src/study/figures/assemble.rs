//! The final write phase's one pass over a run's rows, in instance order, in bounded memory:
//! results.csv and points.csv streamed to disk as the rows arrive (each summed on the way), the
//! status counts and the steps integrated, the design metrics per design point × eccentricity ×
//! feed mass (a group is complete when the next begins, since ω and the replica run innermost),
//! and a bounded [`View`] of the map for the figures and the report. Nothing of the size of the
//! study is held: a chunk's rows, one point's replicas, one ω curve, the view.

use crate::engine::cpu::Timing;
use crate::engine::Status;
use crate::output::attractors::{attractor_rows, point_of, AttractorRow};
use crate::output::branches::BranchTracker;
use crate::output::fs::{crash_point, publish};
use crate::output::results::{
    attractors_csv, points_csv, results_csv, same_point, without_header, PointRow, ResultRow,
};
use crate::study::figures::designs::{self, MassMetrics};
use crate::study::record::sums::{FileSum, SummingWriter};
use crate::study::Study;
use anyhow::Context;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The most values of each operating axis a figure or the report draws; a longer axis is
/// thinned to every k-th value (the first kept), and the page says so.
pub const VIEW_MAX_OMEGA: usize = 120;
pub const VIEW_MAX_MASS: usize = 12;
pub const VIEW_MAX_ECCENTRICITY: usize = 4;
/// The report's points table and its list of unsettled and diverged points show at most this
/// many rows (the rest are in points.csv).
pub const TABLE_MAX_ROWS: usize = 500;
pub const ATTENTION_MAX_ROWS: usize = 200;

/// A source of a run's rows in instance order, in batches (a chunk's rows, a shard merge's
/// interleaving): it calls the sink with each batch.
pub type RowSource<'a> =
    dyn FnMut(&mut dyn FnMut(Vec<ResultRow>) -> anyhow::Result<()>) -> anyhow::Result<()> + 'a;

/// What the figures and the report draw of a map of any size: the points on a thinned grid of
/// the operating axes (every design point kept), the first points of the table, the first
/// points that need attention, and the counts of all.
pub struct View {
    /// The study with its ω, feed mass and eccentricity axes thinned to the kept values.
    pub study: Study,
    /// The points on the thinned grid, in grid order.
    pub points: Vec<PointRow>,
    /// Keep every k-th value of ω, feed mass, eccentricity.
    pub strides: [usize; 3],
    /// The full axes' lengths.
    pub full: [usize; 3],
    /// Points in the map (replicas combined).
    pub points_total: usize,
    pub worst: Status,
    /// The first [`TABLE_MAX_ROWS`] points.
    pub table: Vec<PointRow>,
    /// The first [`ATTENTION_MAX_ROWS`] points that are not `ok`, and how many there are.
    pub attention: Vec<PointRow>,
    pub attention_total: usize,
    /// An ensemble's attractors of the kept points, in grid order.
    pub attractors: Vec<AttractorRow>,
    /// An ensemble's runs of the kept points: every run as a dot with its attractor.
    pub runs: Vec<RunDot>,
}

/// One run of an ensemble's point as the figures draw it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunDot {
    pub omega_ss: f64,
    pub feed_mass: f64,
    pub eccentricity: f64,
    pub design: Vec<f64>,
    pub replica: u32,
    pub velocity: f64,
    /// Its attractor's id at the point (0 the main one); `None` for a diverged run.
    pub attractor: Option<u32>,
    pub status: Status,
}

/// What an ensemble's point adds to its combined row: its attractors and its runs' dots.
#[derive(Debug, Clone, PartialEq)]
pub struct EnsemblePoint {
    pub attractors: Vec<AttractorRow>,
    pub runs: Vec<RunDot>,
}

fn stride(len: usize, max: usize) -> usize {
    len.div_ceil(max.max(1)).max(1)
}

fn thin(values: &[f64], stride: usize) -> Vec<f64> {
    values.iter().step_by(stride).copied().collect()
}

impl View {
    pub fn new(study: &Study) -> View {
        let full = [
            study.omega.len(),
            study.feed_mass.len(),
            study.eccentricity.len(),
        ];
        let strides = [
            stride(full[0], VIEW_MAX_OMEGA),
            stride(full[1], VIEW_MAX_MASS),
            stride(full[2], VIEW_MAX_ECCENTRICITY),
        ];
        let mut thinned = study.clone();
        thinned.omega = thin(&study.omega, strides[0]);
        thinned.feed_mass = thin(&study.feed_mass, strides[1]);
        thinned.eccentricity = thin(&study.eccentricity, strides[2]);
        View {
            study: thinned,
            points: Vec::new(),
            strides,
            full,
            points_total: 0,
            worst: Status::Ok,
            table: Vec::new(),
            attention: Vec::new(),
            attention_total: 0,
            attractors: Vec::new(),
            runs: Vec::new(),
        }
    }

    /// Whether any axis is thinned.
    pub fn thinned(&self) -> bool {
        self.strides.iter().any(|&s| s > 1)
    }

    /// Take the next point of the map, whose first replica is grid index `index` of `study`
    /// (with an ensemble's attractors and runs).
    pub fn push(
        &mut self,
        study: &Study,
        index: usize,
        p: PointRow,
        e_point: Option<&EnsemblePoint>,
    ) {
        self.points_total += 1;
        self.worst = match (self.worst, p.status) {
            (Status::Diverged, _) | (_, Status::Diverged) => Status::Diverged,
            (Status::Unsettled, _) | (_, Status::Unsettled) => Status::Unsettled,
            _ => Status::Ok,
        };
        if p.status != Status::Ok {
            self.attention_total += 1;
            if self.attention.len() < ATTENTION_MAX_ROWS {
                self.attention.push(p.clone());
            }
        }
        if self.table.len() < TABLE_MAX_ROWS {
            self.table.push(p.clone());
        }
        let r = study.replicas.max(1) as usize;
        let [nw, nm, ne] = self.full;
        let w = (index / r) % nw;
        let m = (index / r / nw) % nm;
        let e = (index / r / nw / nm) % ne;
        let kept = w.is_multiple_of(self.strides[0])
            && m.is_multiple_of(self.strides[1])
            && e.is_multiple_of(self.strides[2]);
        if kept {
            self.points.push(p);
            if let Some(ensemble) = e_point {
                self.attractors.extend(ensemble.attractors.iter().cloned());
                self.runs.extend(ensemble.runs.iter().cloned());
            }
        }
    }

    /// The view of a finished directory's results.csv, read one row at a time.
    pub fn of_results(path: &Path, study: &Study) -> anyhow::Result<View> {
        let mut view = View::new(study);
        let mut points = PointStream::new(study);
        let r = csv::Reader::from_path(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        crate::output::results::each_result(r, &path.display().to_string(), &mut |_, row| {
            if let Some((i, p, e)) = points.push(row) {
                view.push(study, i, p, e.as_ref());
            }
            Ok(())
        })?;
        if let Some((i, p, e)) = points.finish() {
            view.push(study, i, p, e.as_ref());
        }
        Ok(view)
    }

    /// A sentence saying what the figures leave out, when they do.
    pub fn thinning_note(&self) -> Option<String> {
        if !self.thinned() {
            return None;
        }
        let names = ["ω", "feed mass", "eccentricity"];
        let parts: Vec<String> = (0..3)
            .filter(|&k| self.strides[k] > 1)
            .map(|k| {
                format!(
                    "every {} {} value ({} of {})",
                    ordinal(self.strides[k]),
                    names[k],
                    self.full[k].div_ceil(self.strides[k]),
                    self.full[k]
                )
            })
            .collect();
        Some(format!(
            "The figures draw {} so that they stay readable; every point is in points.csv and results.csv.",
            parts.join(", ")
        ))
    }
}

fn ordinal(n: usize) -> String {
    let suffix = match (n % 10, n % 100) {
        (1, 11) | (2, 12) | (3, 13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{n}{suffix}")
}

/// Rows in, combined points out: the replicas of one operating point are consecutive rows. An
/// ensemble's point also gets its attractors (`output::attractors`), which set its ensemble
/// columns.
pub struct PointStream {
    pending: Vec<ResultRow>,
    ensemble: bool,
    branches: BranchTracker,
}

/// A completed point: the grid index of its first run, its row of points.csv and, for an
/// ensemble, its attractors and runs.
pub type CompletedPoint = (usize, PointRow, Option<EnsemblePoint>);

impl PointStream {
    pub fn new(study: &Study) -> Self {
        Self {
            pending: Vec::new(),
            ensemble: study.ensemble.is_some(),
            branches: BranchTracker::default(),
        }
    }

    /// Take a row; when it starts a new point, the point before it is complete: returned with
    /// the grid index of its first replica.
    pub fn push(&mut self, row: ResultRow) -> Option<CompletedPoint> {
        let done = match self.pending.first() {
            Some(r0) if !same_point(r0, &row) => self.finish(),
            _ => None,
        };
        self.pending.push(row);
        done
    }

    /// The last point, once the rows are done.
    pub fn finish(&mut self) -> Option<CompletedPoint> {
        if self.pending.is_empty() {
            return None;
        }
        let index = self.pending[0].index;
        let (p, found) = point_of(&self.pending, self.ensemble);
        let ensemble = found.map(|found| {
            let attractor_of = |replica: u32| {
                found
                    .attractors
                    .iter()
                    .position(|a| a.runs.contains(&replica))
                    .map(|i| i as u32)
            };
            let mut attractors = attractor_rows(&self.pending, &found);
            self.branches.assign(&mut attractors);
            EnsemblePoint {
                attractors,
                runs: self
                    .pending
                    .iter()
                    .map(|r| RunDot {
                        omega_ss: r.omega_ss,
                        feed_mass: r.feed_mass,
                        eccentricity: r.eccentricity,
                        design: r.design.clone(),
                        replica: r.replica,
                        velocity: r.velocity_mean,
                        attractor: attractor_of(r.replica),
                        status: r.status,
                    })
                    .collect(),
            }
        });
        self.pending.clear();
        Some((index, p, ensemble))
    }
}

/// A CSV table streamed to `.NAME.tmp` beside its final name, summed on the way, put in place
/// by [`Self::publish`] (fsync, rename, fsync of the directory). A table dropped unpublished (an
/// error, or a stop between results.csv and points.csv) removes its temporary file, so a stopped
/// phase leaves only complete files.
struct StreamedTable {
    tmp: PathBuf,
    path: PathBuf,
    out: Option<std::io::BufWriter<SummingWriter<std::fs::File>>>,
    started: bool,
}

impl Drop for StreamedTable {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

impl StreamedTable {
    fn create(dir: &Path, name: &str) -> anyhow::Result<StreamedTable> {
        crash_point();
        let tmp = dir.join(format!(".{name}.tmp"));
        let f = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        Ok(StreamedTable {
            tmp,
            path: dir.join(name),
            out: Some(std::io::BufWriter::with_capacity(
                1 << 20,
                SummingWriter::new(f),
            )),
            started: false,
        })
    }

    /// Append a part serialised alone (its header line is dropped after the first part).
    fn append(&mut self, csv: &[u8]) -> anyhow::Result<()> {
        let bytes = if self.started {
            without_header(csv)
        } else {
            csv
        };
        self.started |= !csv.is_empty();
        self.out
            .as_mut()
            .expect("an unpublished table")
            .write_all(bytes)
            .with_context(|| format!("cannot write {}", self.tmp.display()))
    }

    fn publish(mut self) -> anyhow::Result<FileSum> {
        let out = self.out.take().expect("an unpublished table");
        let unpublished = |e: anyhow::Error| {
            let _ = std::fs::remove_file(&self.tmp);
            e
        };
        let (sum, _f) = out
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write {}", self.tmp.display()))
            .map_err(unpublished)?
            .finish();
        crash_point();
        publish(&self.tmp, &self.path)
            .with_context(|| format!("cannot write {}", self.path.display()))
            .map_err(unpublished)?;
        Ok(sum)
    }
}

/// What the pass produced.
pub struct Assembled {
    pub results: FileSum,
    /// points.csv's sum (a whole study; a shard writes none).
    pub points: Option<FileSum>,
    /// attractors.csv's sum (a whole study that is an ensemble).
    pub attractors: Option<FileSum>,
    pub rows: usize,
    pub status_counts: BTreeMap<String, usize>,
    /// Steps the rows' runs integrated.
    pub steps: u64,
    /// The design metrics (when [`designs::applies`]), in grid order.
    pub metrics: Vec<MassMetrics>,
    pub view: View,
}

/// Steps a row's run integrated: it settled for its `settle_time` (the detected steady state or
/// the cap) and then averaged for its `average_time` (the window, or where a precision target
/// ended it; rows written before it was recorded averaged the window); a diverged row counts
/// the whole protocol (it stopped earlier, at a step no row records).
fn integrated_steps(r: &ResultRow, timing: &Timing) -> u64 {
    if r.settle_time.is_finite() && r.settle_time >= 0.0 {
        let average = if r.average_time.is_finite() && r.average_time > 0.0 {
            (r.average_time / timing.dt).round() as u64
        } else {
            timing.average_steps()
        };
        (r.settle_time / timing.dt).round() as u64 + average
    } else {
        timing.total_steps()
    }
}

/// An ensemble's attractors table.
pub const ATTRACTORS_FILE: &str = "attractors.csv";

/// Points serialised per this many, so that a part's CSV stays small.
const POINTS_PER_PART: usize = 4096;

/// Where a completed point goes: the view, points.csv's next part, the current ω curve of the
/// design metrics.
struct PointSink<'a> {
    study: &'a Study,
    with_metrics: bool,
    threshold: f64,
    file: Option<StreamedTable>,
    part: Vec<PointRow>,
    attractor_file: Option<StreamedTable>,
    attractor_part: Vec<AttractorRow>,
    curve: Vec<PointRow>,
    metrics: Vec<MassMetrics>,
    view: View,
}

impl PointSink<'_> {
    /// Take the next point (its first replica is grid index `index`); `last`: no point follows.
    fn take(
        &mut self,
        index: usize,
        p: PointRow,
        e: Option<EnsemblePoint>,
        last: bool,
    ) -> anyhow::Result<()> {
        if self.with_metrics {
            let same_curve = self.curve.first().is_none_or(|c| {
                (c.eccentricity, c.feed_mass) == (p.eccentricity, p.feed_mass)
                    && c.design == p.design
            });
            if !same_curve {
                self.finish_curve();
            }
            self.curve.push(p.clone());
        }
        self.view.push(self.study, index, p.clone(), e.as_ref());
        if let (Some(f), Some(e)) = (self.attractor_file.as_mut(), e) {
            self.attractor_part.extend(e.attractors);
            if self.attractor_part.len() >= POINTS_PER_PART || last {
                f.append(&attractors_csv(
                    self.study.design_keys(),
                    &self.attractor_part,
                )?)?;
                self.attractor_part.clear();
            }
        }
        if let Some(f) = self.file.as_mut() {
            self.part.push(p);
            if self.part.len() >= POINTS_PER_PART || last {
                f.append(&points_csv(self.study.design_keys(), &self.part)?)?;
                self.part.clear();
            }
        }
        Ok(())
    }

    fn finish_curve(&mut self) {
        if self.with_metrics && !self.curve.is_empty() {
            self.metrics
                .extend(designs::metrics(self.study, &self.curve, self.threshold));
            self.curve.clear();
        }
    }
}

/// One pass over `source`'s rows: results.csv, and for a whole study (`whole`) points.csv and
/// the design metrics, all put in place only once every row has been read. `stop()` is asked
/// between rows' batches and before each file is put in place.
pub fn assemble(
    dir: &Path,
    study: &Study,
    whole: bool,
    source: &mut RowSource,
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<Assembled> {
    let check = || -> anyhow::Result<()> {
        anyhow::ensure!(!stop(), "interrupted while writing the outputs");
        Ok(())
    };
    check()?;
    let keys = study.design_keys();
    let mut results = StreamedTable::create(dir, "results.csv")?;
    let mut sink = PointSink {
        study,
        with_metrics: whole && designs::applies(study),
        threshold: designs::threshold_of(study),
        file: if whole {
            Some(StreamedTable::create(dir, "points.csv")?)
        } else {
            None
        },
        part: Vec::new(),
        attractor_file: if whole && study.ensemble.is_some() {
            Some(StreamedTable::create(dir, ATTRACTORS_FILE)?)
        } else {
            None
        },
        attractor_part: Vec::new(),
        curve: Vec::new(),
        metrics: Vec::new(),
        view: View::new(study),
    };
    let mut status_counts = BTreeMap::new();
    let mut steps = 0u64;
    let mut rows = 0usize;
    let mut next_index: Option<usize> = None;
    let mut stream = PointStream::new(study);
    source(&mut |batch: Vec<ResultRow>| {
        check()?;
        results.append(&results_csv(keys, &batch)?)?;
        for row in batch {
            anyhow::ensure!(
                next_index.is_none_or(|n| row.index >= n),
                "rows out of grid order at index {}",
                row.index
            );
            next_index = Some(row.index + 1);
            rows += 1;
            steps += integrated_steps(&row, &study.timing);
            *status_counts
                .entry(row.status.name().to_string())
                .or_insert(0) += 1;
            if let Some((i, p, e)) = stream.push(row) {
                sink.take(i, p, e, false)?;
            }
        }
        Ok(())
    })?;
    if let Some((i, p, e)) = stream.finish() {
        sink.take(i, p, e, true)?;
    }
    sink.finish_curve();
    check()?;
    let results = results.publish()?;
    let points = match sink.file {
        Some(f) => {
            check()?;
            Some(f.publish()?)
        }
        None => None,
    };
    let attractors = match sink.attractor_file {
        Some(f) => {
            check()?;
            Some(f.publish()?)
        }
        None => None,
    };
    Ok(Assembled {
        results,
        points,
        attractors,
        rows,
        status_counts,
        steps,
        metrics: sink.metrics,
        view: sink.view,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_table_dropped_unpublished_leaves_no_temporary_and_a_published_one_is_whole() {
        let d = tempfile::tempdir().unwrap();
        let mut stopped = StreamedTable::create(d.path(), "points.csv").unwrap();
        stopped.append(b"a,b\n1,2\n").unwrap();
        let mut done = StreamedTable::create(d.path(), "results.csv").unwrap();
        done.append(b"a,b\n1,2\n").unwrap();
        done.append(b"a,b\n3,4\n").unwrap();
        assert_eq!(names(d.path()), [".points.csv.tmp", ".results.csv.tmp"]);
        let sum = done.publish().unwrap();
        drop(stopped);
        assert_eq!(names(d.path()), ["results.csv"]);
        let bytes = std::fs::read(d.path().join("results.csv")).unwrap();
        assert_eq!(bytes, b"a,b\n1,2\n3,4\n");
        assert_eq!(sum, FileSum::of(&bytes));
    }
}
