//! The statistics of one map point (MODEL.md §6), accumulated on the fly over the averaging window
//! without keeping the trajectory. Both engines fill the same [`StatsAccumulator`] fields (the GPU
//! kernel in its own precision) and [`StatsAccumulator::finish`] turns them into [`Stats`], so every
//! statistic is defined in exactly one place.

use super::averaging::{Averaging, Cells, MIN_CELLS};
use serde::{Deserialize, Serialize};

/// Number of batches the averaging window is split into for the batch-means uncertainty.
pub const N_BATCHES: usize = 16;

/// What the protocol observes at the end of each step of the averaging window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Mean ξ̇ over all layers (m/s).
    pub feed_velocity: f64,
    pub x: f64,
    pub y: f64,
    pub f1: f64,
    pub f2: f64,
    pub phidot: f64,
    /// Rotor angle φ in [0, 2π) (the turns of the cells of `engine::averaging`).
    pub phi: f64,
    /// Force transmitted to the foundation, horizontal and vertical (N).
    pub foundation: [f64; 2],
}

/// Running sums over the averaging window.
#[derive(Debug, Clone, PartialEq)]
pub struct StatsAccumulator {
    pub steps_total: u64,
    pub count: u64,
    pub batch_sum: [f64; N_BATCHES],
    pub phidot_sum: f64,
    /// First sample's (x, y), the shift that keeps the covariance sums well conditioned.
    pub origin: [f64; 2],
    pub sx: f64,
    pub sy: f64,
    pub sxx: f64,
    pub syy: f64,
    pub sxy: f64,
    /// min and max of x, y, f1, f2 over the window.
    pub min: [f64; 4],
    pub max: [f64; 4],
    /// min and max of y in the first and the second half of the window.
    pub y_half_min: [f64; 2],
    pub y_half_max: [f64; 2],
    pub foundation_peak: f64,
    /// The window's cells when it is not the fixed flat window (`engine::averaging`); `None`:
    /// the 16 batch means, exactly as before cells existed.
    pub cells: Option<Cells>,
    /// The precision target that may end the window early, when there is one.
    pub target: Option<Target>,
    /// Whether the target was met (the window ended there).
    pub target_met: bool,
}

/// The velocity's part of [`Stats`], by batch means or by cells.
struct Velocity {
    mean: f64,
    stderr: f64,
    first_half: f64,
    second_half: f64,
    /// Both halves agree (velocity and vertical amplitude): the `settled` test but finiteness.
    settled: bool,
}

/// When a precision target ends an averaging window: at the first closed cell, from
/// [`MIN_CELLS`] cells and `min_count` samples on, whose calibrated standard error is at most
/// `max(tolerance, rel_tolerance·|mean|)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub tolerance: f64,
    pub rel_tolerance: f64,
    pub min_count: u64,
}

/// Tolerance of the `settled` test: the velocity of the two halves of the window may differ by
/// three combined standard errors plus `abs + rel·|v|`; the vertical amplitude by `amp_rel`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SettleTolerance {
    pub abs: f64,
    pub rel: f64,
    pub amp_rel: f64,
}

impl Default for SettleTolerance {
    fn default() -> Self {
        Self {
            abs: 5e-3,
            rel: 0.05,
            amp_rel: 0.10,
        }
    }
}

/// The statistics of one run (or, combined, of its replicas). SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Time average of the mean horizontal feed velocity (m/s, + to the right).
    pub velocity_mean: f64,
    /// Standard error of `velocity_mean` from batch means (and, for replicas, their spread).
    pub velocity_stderr: f64,
    pub velocity_replica_min: f64,
    pub velocity_replica_max: f64,
    /// Mean velocity over the first and the second half of the window.
    pub velocity_first_half: f64,
    pub velocity_second_half: f64,
    /// Mean vibrator speed φ̇ (rad/s).
    pub phidot_mean: f64,
    /// Half peak-to-peak displacement of the body centre (m).
    pub amp_x: f64,
    pub amp_y: f64,
    /// Angle of the principal axis of the (x, y) orbit from the horizontal, in [0°, 180°).
    pub vibration_angle_deg: f64,
    pub elim1_amp: f64,
    pub elim2_amp: f64,
    /// amp_y φ̇² / g: the throw coefficient of harmonic vertical vibration.
    pub throw_coefficient: f64,
    /// Peak magnitude of the force transmitted to the foundation (N).
    pub foundation_force_peak: f64,
    pub settled: bool,
    pub diverged: bool,
    pub replicas: u32,
    /// Time the protocol settled before averaging (s): the detected steady state, or the cap
    /// (for replicas, the longest).
    #[serde(default)]
    pub settle_time: f64,
    /// Time averaged (s): the window's length, or where a precision target ended it.
    #[serde(default)]
    pub average_time: f64,
    /// Whether the precision target was met (`None`: no target; for replicas, all of them).
    #[serde(default)]
    pub target_met: Option<bool>,
    /// Time integrated (s): settling plus averaging (for replicas, their sum): the effort.
    #[serde(default)]
    pub instance_time: f64,
}

impl StatsAccumulator {
    /// An accumulator for a window of `steps_total` steps.
    pub fn new(steps_total: u64) -> Self {
        Self {
            steps_total,
            count: 0,
            batch_sum: [0.0; N_BATCHES],
            phidot_sum: 0.0,
            origin: [0.0; 2],
            sx: 0.0,
            sy: 0.0,
            sxx: 0.0,
            syy: 0.0,
            sxy: 0.0,
            min: [f64::INFINITY; 4],
            max: [f64::NEG_INFINITY; 4],
            y_half_min: [f64::INFINITY; 2],
            y_half_max: [f64::NEG_INFINITY; 2],
            foundation_peak: 0.0,
            cells: None,
            target: None,
            target_met: false,
        }
    }

    /// An accumulator for a window of at most `steps_total` steps of `dt` under `averaging`:
    /// the plain one for the fixed flat window, else with cells and the target if any.
    pub fn with_averaging(steps_total: u64, averaging: &Averaging, dt: f64) -> Self {
        let mut a = Self::new(steps_total);
        if averaging.uses_cells() {
            a.cells = Some(Cells::new(averaging.window, averaging.cell_turns));
        }
        if averaging.has_target() {
            a.target = Some(Target {
                tolerance: averaging.tolerance,
                rel_tolerance: averaging.rel_tolerance,
                min_count: averaging.min_steps(dt),
            });
        }
        a
    }

    /// True once the window is over: full, or ended by its target.
    #[inline]
    pub fn done(&self) -> bool {
        self.target_met || self.count >= self.steps_total
    }

    /// Whether the cells closed so far meet the target (checked where a cell closes).
    pub fn meets_target(&self) -> bool {
        let (Some(c), Some(t)) = (&self.cells, &self.target) else {
            return false;
        };
        if c.m < MIN_CELLS || self.count < t.min_count {
            return false;
        }
        c.estimate()
            .is_some_and(|e| e.stderr <= t.tolerance.max(t.rel_tolerance * e.mean.abs()))
    }

    /// Batch of the `i`-th sample of the window: the window is cut into N_BATCHES equal parts
    /// by integer arithmetic, so every backend puts every step in the same batch.
    #[inline]
    pub fn batch_of(&self, i: u64) -> usize {
        ((i * N_BATCHES as u64) / self.steps_total) as usize
    }

    #[inline]
    pub fn push(&mut self, s: &Sample) {
        let i = self.count;
        if i == 0 {
            self.origin = [s.x, s.y];
        }
        self.batch_sum[self.batch_of(i)] += s.feed_velocity;
        self.phidot_sum += s.phidot;
        let dx = s.x - self.origin[0];
        let dy = s.y - self.origin[1];
        self.sx += dx;
        self.sy += dy;
        self.sxx += dx * dx;
        self.syy += dy * dy;
        self.sxy += dx * dy;
        let v = [s.x, s.y, s.f1, s.f2];
        for k in 0..4 {
            self.min[k] = self.min[k].min(v[k]);
            self.max[k] = self.max[k].max(v[k]);
        }
        let half = usize::from(2 * i >= self.steps_total);
        self.y_half_min[half] = self.y_half_min[half].min(s.y);
        self.y_half_max[half] = self.y_half_max[half].max(s.y);
        let f = (s.foundation[0] * s.foundation[0] + s.foundation[1] * s.foundation[1]).sqrt();
        self.foundation_peak = self.foundation_peak.max(f);
        self.count = i + 1;
        if let Some(c) = self.cells.as_mut() {
            if c.push(s.feed_velocity, s.y, s.phi) && self.target.is_some() {
                self.target_met = self.meets_target();
            }
        }
    }

    /// Number of samples in batch `b`.
    pub fn batch_len(&self, b: usize) -> u64 {
        let n = self.steps_total;
        let start = (b as u64 * n).div_ceil(N_BATCHES as u64);
        let end = ((b as u64 + 1) * n).div_ceil(N_BATCHES as u64);
        end - start
    }

    /// The velocity's statistics from the 16 batch means, and the `settled` test of the two
    /// halves of the window (velocity and vertical amplitude).
    fn batch_velocity(&self, amp_y: f64, tol: SettleTolerance) -> Velocity {
        let n = self.count.max(1) as f64;
        let means: Vec<f64> = (0..N_BATCHES)
            .map(|b| self.batch_sum[b] / self.batch_len(b).max(1) as f64)
            .collect();
        let mean = self.batch_sum.iter().sum::<f64>() / n;
        let (first, second) = means.split_at(N_BATCHES / 2);
        let (m1, se1) = mean_and_stderr(first);
        let (m2, se2) = mean_and_stderr(second);
        let (_, stderr) = mean_and_stderr(&means);
        let amp_y_half = [
            0.5 * (self.y_half_max[0] - self.y_half_min[0]),
            0.5 * (self.y_half_max[1] - self.y_half_min[1]),
        ];
        let velocity_ok = (m2 - m1).abs()
            <= 3.0 * (se1 * se1 + se2 * se2).sqrt() + tol.abs + tol.rel * mean.abs();
        let amp_ok = (amp_y_half[1] - amp_y_half[0]).abs() <= tol.amp_rel * amp_y.max(1e-12);
        Velocity {
            mean,
            stderr,
            first_half: m1,
            second_half: m2,
            settled: velocity_ok && amp_ok,
        }
    }

    /// The velocity's statistics from the cells (whole turns only; `None` below two), and the
    /// `settled` test of their fitted drift. Below MIN_CELLS cells (a rotor that hardly turns)
    /// the window ran full and [`Self::batch_velocity`] stands instead.
    fn cell_velocity(&self, c: &Cells, amp_y: f64, tol: SettleTolerance) -> Option<Velocity> {
        let e = c.estimate()?;
        // The fitted line's halves differ by slope·m/2, whose standard error is √3 times the
        // mean's (Var slope = 12 σ²/(m(m²−1))): three of them, as the batch rule allows three
        // combined errors of its halves.
        let velocity_ok = (e.second_half - e.first_half).abs()
            <= 3.0 * 3f64.sqrt() * e.stderr + tol.abs + tol.rel * e.mean.abs();
        let amp_ok = c.amplitude_drift().abs() <= tol.amp_rel * amp_y.max(1e-12);
        Some(Velocity {
            mean: e.mean,
            stderr: e.stderr,
            first_half: e.first_half,
            second_half: e.second_half,
            settled: velocity_ok && amp_ok,
        })
    }

    pub fn finish(&self, gravity: f64, tol: SettleTolerance) -> Stats {
        let n = self.count.max(1) as f64;
        let phidot_mean = self.phidot_sum / n;
        let cxx = self.sxx / n - (self.sx / n).powi(2);
        let cyy = self.syy / n - (self.sy / n).powi(2);
        let cxy = self.sxy / n - (self.sx / n) * (self.sy / n);
        let mut angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy).to_degrees();
        if angle < 0.0 {
            angle += 180.0;
        }
        let amp = |k: usize| 0.5 * (self.max[k] - self.min[k]);
        let amp_y = amp(1);
        let Velocity {
            mean: velocity_mean,
            stderr,
            first_half: m1,
            second_half: m2,
            settled,
        } = self
            .cells
            .as_ref()
            .filter(|c| c.m >= MIN_CELLS)
            .and_then(|c| self.cell_velocity(c, amp_y, tol))
            .unwrap_or_else(|| self.batch_velocity(amp_y, tol));
        let finite = velocity_mean.is_finite() && amp_y.is_finite();
        Stats {
            velocity_mean,
            velocity_stderr: stderr,
            velocity_replica_min: velocity_mean,
            velocity_replica_max: velocity_mean,
            velocity_first_half: m1,
            velocity_second_half: m2,
            phidot_mean,
            amp_x: amp(0),
            amp_y,
            vibration_angle_deg: angle,
            elim1_amp: amp(2),
            elim2_amp: amp(3),
            throw_coefficient: if gravity > 0.0 {
                amp_y * phidot_mean * phidot_mean / gravity
            } else {
                f64::INFINITY
            },
            foundation_force_peak: self.foundation_peak,
            settled: finite && settled,
            diverged: !finite,
            replicas: 1,
            settle_time: 0.0,
            average_time: 0.0,
            target_met: self.target.map(|_| self.target_met),
            instance_time: 0.0,
        }
    }
}

/// Tolerance of steady-state detection: two consecutive settling windows agree when their mean
/// velocities differ by at most `velocity_abs + velocity_rel·|v|` (plus, with `sub_windows`,
/// three combined standard errors of the two means) and their x and y amplitudes by at most
/// `amp_rel` of the amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SteadyTolerance {
    pub velocity_abs: f64,
    pub velocity_rel: f64,
    pub amp_rel: f64,
    /// Sub-windows per window whose means' spread gives each window mean its standard error
    /// (0: none, the detector as it always was). Under a precision target the detector judges
    /// the windows as the averaging judges its cells: an irregular motion's windows differ by
    /// their own noise, which no transient is.
    #[serde(default)]
    pub sub_windows: u32,
}

impl Default for SteadyTolerance {
    fn default() -> Self {
        Self {
            velocity_abs: 1e-3,
            velocity_rel: 0.01,
            amp_rel: 0.02,
            sub_windows: 0,
        }
    }
}

/// Steady-state detection during settling: the settling phase is cut into windows of a fixed
/// number of steps; once a window's mean velocity and x, y amplitudes agree with the previous
/// window's, the instance is steady and averaging may start. Both engines run this rule (the
/// GPU kernel's `settle_push` is its twin).
#[derive(Debug, Clone, PartialEq)]
pub struct SettleDetector {
    pub window_steps: u64,
    pub tol: SteadyTolerance,
    pub count: u64,
    pub velocity_sum: f64,
    /// min and max of x and y over the current window.
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// The previous window's mean velocity and x, y amplitudes (NaN before the first window).
    pub previous: [f64; 3],
    /// With sub-windows: the open sub-window's velocity sum and steps, the window's closed
    /// sub-windows' count, Σ mean and Σ mean², and the previous window's standard error.
    pub sub_sum: f64,
    pub sub_count: u64,
    pub subs: u32,
    pub sub_mean_sum: f64,
    pub sub_mean_sq: f64,
    pub previous_stderr: f64,
}

impl SettleDetector {
    pub fn new(window_steps: u64, tol: SteadyTolerance) -> Self {
        let mut d = Self {
            window_steps: window_steps.max(1),
            tol,
            count: 0,
            velocity_sum: 0.0,
            min: [0.0; 2],
            max: [0.0; 2],
            previous: [f64::NAN; 3],
            sub_sum: 0.0,
            sub_count: 0,
            subs: 0,
            sub_mean_sum: 0.0,
            sub_mean_sq: 0.0,
            previous_stderr: 0.0,
        };
        d.start_window();
        d
    }

    /// Steps of one sub-window (0: no sub-windows).
    fn sub_len(&self) -> u64 {
        match self.tol.sub_windows {
            0 => 0,
            n => (self.window_steps / n as u64).max(1),
        }
    }

    /// The standard error of the closing window's mean from its sub-windows (0 below two).
    fn window_stderr(&self) -> f64 {
        if self.subs < 2 {
            return 0.0;
        }
        let n = self.subs as f64;
        let mean = self.sub_mean_sum / n;
        let var = ((self.sub_mean_sq - n * mean * mean) / (n - 1.0)).max(0.0);
        (var / n).sqrt()
    }

    fn start_window(&mut self) {
        self.count = 0;
        self.velocity_sum = 0.0;
        self.min = [f64::INFINITY; 2];
        self.max = [f64::NEG_INFINITY; 2];
        self.sub_sum = 0.0;
        self.sub_count = 0;
        self.subs = 0;
        self.sub_mean_sum = 0.0;
        self.sub_mean_sq = 0.0;
    }

    /// Add one settling step; true when this step closes a window that agrees with the last.
    #[inline]
    pub fn push(&mut self, s: &Sample) -> bool {
        self.velocity_sum += s.feed_velocity;
        self.min[0] = self.min[0].min(s.x);
        self.max[0] = self.max[0].max(s.x);
        self.min[1] = self.min[1].min(s.y);
        self.max[1] = self.max[1].max(s.y);
        self.count += 1;
        let sub_len = self.sub_len();
        if sub_len > 0 {
            self.sub_sum += s.feed_velocity;
            self.sub_count += 1;
            if self.sub_count == sub_len {
                let m = self.sub_sum / sub_len as f64;
                self.sub_mean_sum += m;
                self.sub_mean_sq += m * m;
                self.subs += 1;
                self.sub_sum = 0.0;
                self.sub_count = 0;
            }
        }
        if self.count < self.window_steps {
            return false;
        }
        let stderr = self.window_stderr();
        let noise = 3.0 * (stderr * stderr + self.previous_stderr * self.previous_stderr).sqrt();
        self.previous_stderr = stderr;
        let current = [
            self.velocity_sum / self.window_steps as f64,
            0.5 * (self.max[0] - self.min[0]),
            0.5 * (self.max[1] - self.min[1]),
        ];
        let prev = self.previous;
        let t = &self.tol;
        let steady = (current[0] - prev[0]).abs()
            <= t.velocity_abs + t.velocity_rel * current[0].abs() + noise
            && (current[1] - prev[1]).abs() <= t.amp_rel * current[1]
            && (current[2] - prev[2]).abs() <= t.amp_rel * current[2];
        self.previous = current;
        self.start_window();
        steady
    }
}

fn mean_and_stderr(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

impl Stats {
    /// Record what a run integrated: `settle` s of settling, then `average` s of averaging.
    pub fn set_times(&mut self, settle: f64, average: f64) {
        self.settle_time = settle;
        self.average_time = average;
        self.instance_time = settle + average;
    }

    /// Stats of a run that left the physical range; every number is NaN.
    pub fn diverged() -> Self {
        let nan = f64::NAN;
        Stats {
            velocity_mean: nan,
            velocity_stderr: nan,
            velocity_replica_min: nan,
            velocity_replica_max: nan,
            velocity_first_half: nan,
            velocity_second_half: nan,
            phidot_mean: nan,
            amp_x: nan,
            amp_y: nan,
            vibration_angle_deg: nan,
            elim1_amp: nan,
            elim2_amp: nan,
            throw_coefficient: nan,
            foundation_force_peak: nan,
            settled: false,
            diverged: true,
            replicas: 1,
            settle_time: f64::NAN,
            average_time: f64::NAN,
            target_met: None,
            instance_time: f64::NAN,
        }
    }

    /// Combine replicas (same operating point, different initial vibrator angle). The standard
    /// error adds the replicas' own batch-means errors and the spread between them, so coexisting
    /// attractors show up as uncertainty instead of hiding in an average.
    pub fn combine(runs: &[Stats]) -> Stats {
        assert!(!runs.is_empty());
        if runs.len() == 1 {
            return runs[0].clone();
        }
        if runs.iter().any(|r| r.diverged) {
            let mut d = Stats::diverged();
            d.replicas = runs.len() as u32;
            return d;
        }
        let n = runs.len() as f64;
        let avg = |f: fn(&Stats) -> f64| runs.iter().map(f).sum::<f64>() / n;
        let means: Vec<f64> = runs.iter().map(|r| r.velocity_mean).collect();
        let (m, between_se) = mean_and_stderr(&means);
        let within = runs.iter().map(|r| r.velocity_stderr.powi(2)).sum::<f64>() / (n * n);
        Stats {
            velocity_mean: m,
            velocity_stderr: (within + between_se * between_se).sqrt(),
            velocity_replica_min: means.iter().cloned().fold(f64::INFINITY, f64::min),
            velocity_replica_max: means.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            velocity_first_half: avg(|r| r.velocity_first_half),
            velocity_second_half: avg(|r| r.velocity_second_half),
            phidot_mean: avg(|r| r.phidot_mean),
            amp_x: avg(|r| r.amp_x),
            amp_y: avg(|r| r.amp_y),
            vibration_angle_deg: avg(|r| r.vibration_angle_deg),
            elim1_amp: avg(|r| r.elim1_amp),
            elim2_amp: avg(|r| r.elim2_amp),
            throw_coefficient: avg(|r| r.throw_coefficient),
            foundation_force_peak: runs
                .iter()
                .map(|r| r.foundation_force_peak)
                .fold(0.0, f64::max),
            settled: runs.iter().all(|r| r.settled),
            diverged: false,
            replicas: runs.len() as u32,
            settle_time: runs.iter().map(|r| r.settle_time).fold(0.0, f64::max),
            average_time: runs.iter().map(|r| r.average_time).fold(0.0, f64::max),
            target_met: runs
                .iter()
                .map(|r| r.target_met)
                .reduce(|a, b| a.zip(b).map(|(a, b)| a && b))
                .flatten(),
            instance_time: runs.iter().map(|r| r.instance_time).sum(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_partition_the_window() {
        for n in [16u64, 17, 1000, 12345] {
            let acc = StatsAccumulator::new(n);
            let total: u64 = (0..N_BATCHES).map(|b| acc.batch_len(b)).sum();
            assert_eq!(total, n);
            for b in 0..N_BATCHES {
                let inside = (0..n).filter(|&i| acc.batch_of(i) == b).count() as u64;
                assert_eq!(inside, acc.batch_len(b), "n={n} b={b}");
            }
        }
    }

    #[test]
    fn a_harmonic_orbit_gives_its_amplitude_angle_and_mean() {
        let n = 16_000u64;
        let mut acc = StatsAccumulator::new(n);
        for i in 0..n {
            let t = i as f64 * 1e-4;
            let s = (100.0 * t).sin();
            let sample = Sample {
                feed_velocity: 0.1 + 0.01 * (300.0 * t).sin(),
                x: 0.002 * s * 0.5f64.sqrt(),
                y: -0.002 * s * 0.5f64.sqrt(),
                phidot: 100.0,
                ..Default::default()
            };
            acc.push(&sample);
        }
        let st = acc.finish(9.81, SettleTolerance::default());
        assert!((st.velocity_mean - 0.1).abs() < 1e-4);
        assert!(
            (st.vibration_angle_deg - 135.0).abs() < 1e-6,
            "{}",
            st.vibration_angle_deg
        );
        assert!((st.amp_y - 0.002 * 0.5f64.sqrt()).abs() < 1e-8);
        assert!(st.settled);
    }

    #[test]
    fn a_drifting_velocity_is_not_settled() {
        let n = 16_000u64;
        let mut acc = StatsAccumulator::new(n);
        for i in 0..n {
            acc.push(&Sample {
                feed_velocity: 0.05 + 0.1 * i as f64 / n as f64,
                y: (i as f64).sin() * 1e-3,
                ..Default::default()
            });
        }
        assert!(!acc.finish(9.81, SettleTolerance::default()).settled);
    }

    /// A stationary but noisy velocity (uncorrelated, σ = 0.05 m/s per step) with a drift of
    /// `drift` m/s per window of 1000 steps; the step at which the detector closes.
    fn detector_closes(sub_windows: u32, drift: f64) -> Option<u64> {
        let tol = SteadyTolerance {
            velocity_abs: 6e-4,
            velocity_rel: 0.0,
            amp_rel: 0.02,
            sub_windows,
        };
        let mut d = SettleDetector::new(1000, tol);
        let mut noise = crate::engine::averaging::uniform_noise(11, 0.05);
        (0..40_000u64).find(|&i| {
            d.push(&Sample {
                feed_velocity: 0.2 + noise() + drift * i as f64 / 1000.0,
                x: (i as f64 * 0.3).sin() * 1e-3,
                y: (i as f64 * 0.3).cos() * 1e-3,
                ..Default::default()
            })
        })
    }

    #[test]
    fn windows_judged_with_their_own_errors_settle_a_noisy_motion_but_not_a_drift() {
        // Window means of 1000 noisy steps differ by ~2e-3 m/s, beyond a 6e-4 tolerance: without
        // sub-windows the detector waits for a lucky pair; with them the windows' own errors
        // (~1.6e-3 each) allow the second window already.
        let with = detector_closes(5, 0.0);
        let without = detector_closes(0, 0.0);
        assert_eq!(with, Some(1999), "without: {without:?}");
        assert!(without.is_none_or(|w| w > 1999), "{without:?}");
        // A drift of 0.05 m/s per window is far beyond the noise: never steady.
        assert_eq!(detector_closes(5, 0.05), None);
        // Sub-windows off by default: the detector as it always was.
        let d = SettleDetector::new(100, SteadyTolerance::default());
        assert_eq!(d.sub_len(), 0);
    }
}
