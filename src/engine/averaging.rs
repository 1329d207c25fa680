//! The averaging window when it is not the fixed flat window of MODEL.md §6: a window cut into
//! cells of whole rotor turns, each cell averaged flat or under a smooth taper, the cells' spread
//! turned into a calibrated error, and the rule that ends the window once that error meets a
//! precision target (issue 33; the evidence in docs/VALIDATION.md "Averaging to a precision").
//!
//! Why cells of whole turns: the steady states are quasi-periodic (the per-turn velocity beats
//! with a period of a few turns), so the error of a k-turn mean falls like 1/k where the motion is
//! regular and like 1/√k where it is irregular. A mean over whole turns removes the turn-periodic
//! part exactly; the taper (a weighted Birkhoff average, weight exp(−1/(s(1−s))) over each cell,
//! s the rotor's progress through the cell) removes the beat too at a regular point. The cells'
//! means are then close to independent at an irregular point, and strongly agreeing at a regular
//! one, so their standard error (with Student's t for the few cells, and an AR(1) inflation for
//! cells that still drift together) covers the error in both.
//!
//! Everything here is a pure function of the run's samples, so a run stops at the same step
//! however it is chunked, sharded or resumed; `shaders/stats.wgsl` `cells_push` is the GPU twin.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// How each cell of the averaging window weighs its steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Window {
    /// Every step of a cell counts the same (a cell of whole turns).
    #[default]
    Flat,
    /// Each cell weighted by exp(−1/(s(1−s))) of the rotor's progress s through it.
    Taper,
}

impl Window {
    pub fn name(self) -> &'static str {
        match self {
            Window::Flat => "flat",
            Window::Taper => "taper",
        }
    }
}

/// Cells of the window that at least must be closed before a target may end it (three degrees
/// of freedom: Student's t is 3.18 there, and the expansion in [`student_t975`] is within 1 %).
pub const MIN_CELLS: u32 = 4;

/// Default length of one cell in rotor turns (docs/VALIDATION.md "Averaging to a precision").
pub const DEFAULT_CELL_TURNS: u32 = 4;

/// Default shortest window under a target (s).
pub const DEFAULT_T_AVERAGE_MIN: f64 = 1.0;

/// The largest lag-1 correlation of the cell means the error is inflated for ((1+r)/(1−r) ≤ 19).
pub const MAX_CELL_CORRELATION: f64 = 0.9;

/// The averaging rule of a protocol: the window's weight, the precision target, the shortest
/// window under a target and the cell length. The default (flat, no target) is the fixed window
/// with today's 16 batch means, computed exactly as before (`StatsAccumulator` without cells).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Averaging {
    #[serde(default)]
    pub window: Window,
    /// Absolute target of the 95 % half-width of `velocity_mean` (m/s); 0: none.
    #[serde(default)]
    pub tolerance: f64,
    /// Relative target (of |velocity_mean|); 0: none. With both, the larger one is the target.
    #[serde(default)]
    pub rel_tolerance: f64,
    /// The window ends no earlier than this (s), with a target.
    #[serde(default = "default_t_min")]
    pub t_min: f64,
    /// Rotor turns per cell.
    #[serde(default = "default_cell_turns")]
    pub cell_turns: u32,
}

fn default_t_min() -> f64 {
    DEFAULT_T_AVERAGE_MIN
}

fn default_cell_turns() -> u32 {
    DEFAULT_CELL_TURNS
}

impl Default for Averaging {
    fn default() -> Self {
        Self {
            window: Window::Flat,
            tolerance: 0.0,
            rel_tolerance: 0.0,
            t_min: DEFAULT_T_AVERAGE_MIN,
            cell_turns: DEFAULT_CELL_TURNS,
        }
    }
}

/// Why an averaging rule is refused; each message names the key and a value that would do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AveragingError {
    #[error("`average_tolerance`: must be a finite speed >= 0 m/s (0: no target), got {}", crate::model::shown(.0))]
    Tolerance(f64),
    #[error("`average_rel_tolerance`: must be a finite fraction >= 0 of |velocity_mean| (0: no target), got {}", crate::model::shown(.0))]
    RelTolerance(f64),
    #[error("`t_average_min`: must be a finite time >= 0 s and at most t_average = {t_average} s, got {}", crate::model::shown(.t_min))]
    Minimum { t_min: f64, t_average: f64 },
    #[error("`average_cell_turns`: must be a whole number of rotor turns from 1 to 1000, got {0}")]
    CellTurns(u32),
}

impl Averaging {
    /// True for the fixed flat window (no target): the protocol of MODEL.md §6 as it always was.
    pub fn is_fixed_flat(&self) -> bool {
        self.window == Window::Flat && !self.has_target()
    }

    pub fn has_target(&self) -> bool {
        self.tolerance > 0.0 || self.rel_tolerance > 0.0
    }

    /// Whether the window is cut into cells (a target, or the taper).
    pub fn uses_cells(&self) -> bool {
        !self.is_fixed_flat()
    }

    /// The fewest averaging steps of `dt` before a target may end the window (`t_min`
    /// rounded to steps; 0 without a target).
    pub fn min_steps(&self, dt: f64) -> u64 {
        if self.has_target() {
            (self.t_min / dt).round() as u64
        } else {
            0
        }
    }

    pub fn validate(&self, t_average: f64) -> Result<(), AveragingError> {
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(AveragingError::Tolerance(self.tolerance));
        }
        if !(self.rel_tolerance.is_finite() && self.rel_tolerance >= 0.0) {
            return Err(AveragingError::RelTolerance(self.rel_tolerance));
        }
        // The shortest window matters only under a target.
        if self.has_target()
            && !(self.t_min.is_finite() && self.t_min >= 0.0 && self.t_min <= t_average)
        {
            return Err(AveragingError::Minimum {
                t_min: self.t_min,
                t_average,
            });
        }
        if !(1..=1000).contains(&self.cell_turns) {
            return Err(AveragingError::CellTurns(self.cell_turns));
        }
        Ok(())
    }
}

/// The taper's weight at progress `s` through a cell: exp(−1/(s(1−s))) inside (0, 1), 0 at and
/// outside its ends (where every derivative vanishes: the weight of Das, Saiki, Sander and Yorke's
/// weighted Birkhoff average).
#[inline]
pub fn taper_weight(s: f64) -> f64 {
    if s > 0.0 && s < 1.0 {
        (-1.0 / (s * (1.0 - s))).exp()
    } else {
        0.0
    }
}

/// The two-sided 95 % quantile of Student's t with `dof` degrees of freedom, by the
/// Cornish–Fisher expansion in 1/ν to its fourth term (Abramowitz & Stegun 26.7.5): within 0.2 %
/// from three degrees of freedom (3.179 against 3.182) and 0.02 % from seven. One closed form, so
/// that the kernel's twin computes the same number without a table.
pub fn student_t975(dof: f64) -> f64 {
    let z = 1.959_963_984_540_054_f64;
    let (z2, nu) = (z * z, dof.max(1.0));
    let g1 = z * (z2 + 1.0) / 4.0;
    let g2 = z * ((5.0 * z2 + 16.0) * z2 + 3.0) / 96.0;
    let g3 = z * (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) / 384.0;
    let g4 = z * ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) / 92160.0;
    z + (g1 + (g2 + (g3 + g4 / nu) / nu) / nu) / nu
}

/// The cells of one run's averaging window, filled step by step.
#[derive(Debug, Clone, PartialEq)]
pub struct Cells {
    pub window: Window,
    pub cell_turns: u32,
    /// Whether a turn has begun since the window opened (the partial turn before it is outside
    /// every cell).
    pub open: bool,
    /// Turns completed in the open cell.
    pub turns: u32,
    /// The rotor angle of the step before (NaN before the window's first step).
    pub last_phi: f64,
    /// The open cell's weighted sums of velocity and of the weight.
    pub wv: f64,
    pub w: f64,
    /// The open cell's extremes of y.
    pub y_min: f64,
    pub y_max: f64,
    /// Closed cells.
    pub m: u32,
    /// The first cell's mean, the origin of the sums below (well conditioned in f32 too).
    pub origin: f64,
    /// Σ y_j, Σ y_j², Σ y_j y_{j−1}, Σ j y_j over closed cells, y_j = u_j − origin.
    pub sum_y: f64,
    pub sum_yy: f64,
    pub sum_lag: f64,
    pub sum_jy: f64,
    /// The last closed cell's y.
    pub y_last: f64,
    /// Σ a_j and Σ j a_j of the closed cells' half peak-to-peak y (m).
    pub sum_amp: f64,
    pub sum_jamp: f64,
}

/// The cells' statistic: the mean, its calibrated standard error and the drift across the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub mean: f64,
    /// Standard error scaled so that ±1.96 of it is the 95 % interval (Student's t of m − 1
    /// degrees of freedom and the AR(1) inflation folded in).
    pub stderr: f64,
    /// The fitted line of the cell means over the first and the second half of the window.
    pub first_half: f64,
    pub second_half: f64,
}

impl Cells {
    pub fn new(window: Window, cell_turns: u32) -> Self {
        Self {
            window,
            cell_turns: cell_turns.max(1),
            open: false,
            turns: 0,
            last_phi: f64::NAN,
            wv: 0.0,
            w: 0.0,
            y_min: f64::INFINITY,
            y_max: f64::NEG_INFINITY,
            m: 0,
            origin: 0.0,
            sum_y: 0.0,
            sum_yy: 0.0,
            sum_lag: 0.0,
            sum_jy: 0.0,
            y_last: 0.0,
            sum_amp: 0.0,
            sum_jamp: 0.0,
        }
    }

    /// Add one averaging step: the mean feed velocity `v`, the body's `y` and the rotor angle
    /// `phi` in [0, 2π) after the step. A turn begins where φ wraps (it moves by more than π in
    /// one step). Returns true when this step closed a cell.
    #[inline]
    pub fn push(&mut self, v: f64, y: f64, phi: f64) -> bool {
        let wrapped = (phi - self.last_phi).abs() > PI;
        self.last_phi = phi;
        let mut closed = false;
        if wrapped {
            if self.open {
                self.turns += 1;
                if self.turns == self.cell_turns {
                    self.close();
                    closed = true;
                }
            } else {
                self.open = true;
            }
        }
        if self.open {
            let weight = match self.window {
                Window::Flat => 1.0,
                Window::Taper => {
                    taper_weight((self.turns as f64 + phi / TAU) / self.cell_turns as f64)
                }
            };
            self.wv += weight * v;
            self.w += weight;
            self.y_min = self.y_min.min(y);
            self.y_max = self.y_max.max(y);
        }
        closed
    }

    fn close(&mut self) {
        let u = self.wv / self.w;
        let amp = 0.5 * (self.y_max - self.y_min);
        if self.m == 0 {
            self.origin = u;
        }
        let y = u - self.origin;
        self.m += 1;
        self.sum_y += y;
        self.sum_yy += y * y;
        if self.m > 1 {
            self.sum_lag += y * self.y_last;
        }
        self.sum_jy += self.m as f64 * y;
        self.y_last = y;
        self.sum_amp += amp;
        self.sum_jamp += self.m as f64 * amp;
        self.turns = 0;
        self.wv = 0.0;
        self.w = 0.0;
        self.y_min = f64::INFINITY;
        self.y_max = f64::NEG_INFINITY;
    }

    /// The change of the cells' vertical amplitude across the window: the least-squares line of
    /// a_j over j, its second half's mean less its first half's (m); 0 below two cells.
    pub fn amplitude_drift(&self) -> f64 {
        line_drift(self.m, self.sum_amp, self.sum_jamp)
    }

    /// The statistic of the closed cells; `None` below two cells.
    pub fn estimate(&self) -> Option<Estimate> {
        cell_estimate(
            self.m,
            self.origin,
            self.sum_y,
            self.sum_yy,
            self.sum_lag,
            self.sum_jy,
            self.y_last,
        )
    }
}

/// The statistic of `m` closed cells from their sums (the one definition both engines' sums go
/// through: the GPU's are read back into [`Cells`]).
///
/// - mean ū = origin + ȳ;
/// - the cells' variance s² and lag-1 correlation r (from Σ y_j y_{j−1}, with y_1 = 0 by the
///   choice of origin), clamped to [0, [`MAX_CELL_CORRELATION`]]: cells that drift together
///   inflate the variance of their mean by (1+r)/(1−r) (the AR(1) long-run variance);
/// - stderr = t₀.₉₇₅(m−1) / 1.96 · √(s² (1+r)/(1−r) / m);
/// - the least-squares line of u_j over j, evaluated as its mean over each half of the cells.
pub fn cell_estimate(
    m: u32,
    origin: f64,
    sum_y: f64,
    sum_yy: f64,
    sum_lag: f64,
    sum_jy: f64,
    y_last: f64,
) -> Option<Estimate> {
    if m < 2 {
        return None;
    }
    let n = m as f64;
    let ybar = sum_y / n;
    let ss = (sum_yy - n * ybar * ybar).max(0.0);
    let var = ss / (n - 1.0);
    // Σ_{j≥2} (y_j − ȳ)(y_{j−1} − ȳ), with y_1 = 0.
    let lag = sum_lag - ybar * (2.0 * sum_y - y_last) + (n - 1.0) * ybar * ybar;
    let r = if ss > 0.0 { lag / ss } else { 0.0 };
    let r = r.clamp(0.0, MAX_CELL_CORRELATION);
    let inflation = (1.0 + r) / (1.0 - r);
    let t = student_t975(n - 1.0) / student_t975(f64::INFINITY);
    let stderr = t * (var * inflation / n).sqrt();
    let drift = line_drift(m, sum_y, sum_jy);
    let mean = origin + ybar;
    Some(Estimate {
        mean,
        stderr,
        first_half: mean - drift / 2.0,
        second_half: mean + drift / 2.0,
    })
}

/// slope·m/2 of the least-squares line of x_j over j = 1..m from Σ x_j and Σ j x_j: the
/// difference between the line's means over the second and the first half. Slope =
/// Σ (j − j̄)(x − x̄) / Σ (j − j̄)², j̄ = (m+1)/2, Σ (j − j̄)² = m(m²−1)/12.
pub fn line_drift(m: u32, sum_x: f64, sum_jx: f64) -> f64 {
    if m < 2 {
        return 0.0;
    }
    let n = m as f64;
    let slope = (sum_jx - 0.5 * (n + 1.0) * sum_x) / (n * (n * n - 1.0) / 12.0);
    slope * n / 2.0
}

/// Uncorrelated noise of standard deviation `sigma` (SplitMix64 → uniform), the same sequence
/// for a seed: the tests' stand-in for an irregular velocity.
#[cfg(test)]
pub(crate) fn uniform_noise(seed: u64, sigma: f64) -> impl FnMut() -> f64 {
    let mut x = seed;
    move || {
        x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = x;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) as f64 / u64::MAX as f64 - 0.5) * 12f64.sqrt() * sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_t_is_close_to_its_table() {
        // Two-sided 95 % quantiles of Student's t (any statistics table).
        for (dof, want) in [
            (3.0, 3.182),
            (4.0, 2.776),
            (7.0, 2.365),
            (15.0, 2.131),
            (30.0, 2.042),
        ] {
            let t = student_t975(dof);
            assert!(
                (t - want).abs() < 0.002 * want,
                "ν = {dof}: {t} against {want}"
            );
        }
        assert!((student_t975(f64::INFINITY) - 1.959_964).abs() < 1e-6);
    }

    #[test]
    fn the_taper_vanishes_at_the_ends_and_peaks_in_the_middle() {
        assert_eq!(taper_weight(0.0), 0.0);
        assert_eq!(taper_weight(1.0), 0.0);
        assert!((taper_weight(0.5) - (-4.0f64).exp()).abs() < 1e-15);
        assert!(taper_weight(0.1) < taper_weight(0.3));
        assert!((taper_weight(0.2) - taper_weight(0.8)).abs() < 1e-15);
    }

    /// Samples of a rotor at `omega` (rad/s) with step `dt` from angle `phi0`.
    fn run(
        cells: &mut Cells,
        steps: usize,
        dt: f64,
        omega: f64,
        phi0: f64,
        v: impl Fn(f64) -> f64,
    ) {
        for i in 1..=steps {
            let t = i as f64 * dt;
            let phi = (phi0 + omega * t).rem_euclid(TAU);
            cells.push(v(t), 0.0, phi);
        }
    }

    #[test]
    fn cells_are_whole_turns_from_the_first_wrap_on() {
        let (dt, omega) = (1e-4, 100.0);
        let mut c = Cells::new(Window::Flat, 2);
        run(&mut c, 10_000, dt, omega, 3.0, |_| 0.0);
        // 1 s at 100 rad/s is 15.9 turns: the first partial turn, then 7 cells of 2 turns.
        assert_eq!(c.m, 7);
        assert!(c.open);
    }

    #[test]
    fn a_turn_periodic_velocity_averages_exactly_over_whole_turns() {
        // v = 0.1 + 0.05 sin φ: every cell of whole turns has mean 0.1 (up to the step's
        // discretisation), so the cells agree and the error is tiny; a taper does as well.
        for window in [Window::Flat, Window::Taper] {
            let (dt, omega) = (1e-5, 130.0);
            let mut c = Cells::new(window, 4);
            run(&mut c, 400_000, dt, omega, 1.0, |t| {
                0.1 + 0.05 * (1.0 + omega * t).sin()
            });
            let e = c.estimate().unwrap();
            assert!((e.mean - 0.1).abs() < 2e-5, "{window:?}: {}", e.mean);
            assert!(e.stderr < 2e-5, "{window:?}: {}", e.stderr);
        }
    }

    #[test]
    fn the_taper_removes_a_beat_that_the_flat_cells_leave() {
        // A beat of 5.5 turns on top of the turn: flat cells of 32 turns (5.8 beats) see it,
        // tapered ones barely do.
        let (dt, omega) = (1e-5, 130.0);
        let beat = omega / 5.5;
        let v = |t: f64| 0.1 + 0.01 * (omega * t).sin() + 0.01 * (beat * t + 0.3).sin();
        let mut flat = Cells::new(Window::Flat, 32);
        let mut taper = Cells::new(Window::Taper, 32);
        run(&mut flat, 2_000_000, dt, omega, 0.0, v);
        run(&mut taper, 2_000_000, dt, omega, 0.0, v);
        let (f, t) = (flat.estimate().unwrap(), taper.estimate().unwrap());
        assert!((t.mean - 0.1).abs() < 5e-6, "taper {}", t.mean);
        assert!(
            t.stderr < f.stderr / 10.0,
            "taper {} flat {}",
            t.stderr,
            f.stderr
        );
        // The flat cells' stated error still covers their own error.
        assert!((f.mean - 0.1).abs() < 1.96 * f.stderr, "{f:?}");
    }

    #[test]
    fn independent_cells_give_the_error_of_their_mean() {
        // White noise of σ = 0.01 per step (SplitMix64 → uniform, variance 1/12 scaled): the error
        // of the mean of N steps is σ/√N, and the cells' estimate is that within its spread.
        let mut next = uniform_noise(7, 0.01);
        let (dt, omega) = (1e-4, 100.0);
        let mut c = Cells::new(Window::Flat, 2);
        let steps = 2_000_000;
        for i in 1..=steps {
            let phi = (omega * i as f64 * dt).rem_euclid(TAU);
            c.push(next(), 0.0, phi);
        }
        let e = c.estimate().unwrap();
        let want = 0.01 / (steps as f64).sqrt();
        assert!(
            e.stderr > 0.8 * want && e.stderr < 1.25 * want,
            "{} against {want}",
            e.stderr
        );
    }

    #[test]
    fn drifting_cells_inflate_the_error_and_show_their_drift() {
        let (dt, omega) = (1e-4, 100.0);
        let drift = |t: f64| 0.1 + 0.01 * t;
        let mut c = Cells::new(Window::Flat, 2);
        run(&mut c, 20_000, dt, omega, 0.0, drift);
        let e = c.estimate().unwrap();
        // 2 s of a drift of 0.01 m/s²: the halves differ by about 0.01 m/s.
        assert!((e.second_half - e.first_half - 0.01).abs() < 2e-3, "{e:?}");
        // The lag-1 correlation of a line is near 1: the inflation is at its bound.
        let n = c.m as f64;
        let ybar = c.sum_y / n;
        let plain = ((c.sum_yy - n * ybar * ybar) / (n - 1.0) / n).sqrt();
        assert!(e.stderr > 3.0 * plain, "{} vs {plain}", e.stderr);
    }

    #[test]
    fn validation_names_the_key() {
        let bad = |a: Averaging| a.validate(5.0).unwrap_err().to_string();
        let base = Averaging::default();
        assert!(bad(Averaging {
            tolerance: -1.0,
            ..base
        })
        .contains("`average_tolerance`"));
        assert!(bad(Averaging {
            rel_tolerance: f64::NAN,
            ..base
        })
        .contains("`average_rel_tolerance`"));
        let target = Averaging {
            tolerance: 1e-4,
            ..base
        };
        assert!(bad(Averaging {
            t_min: 6.0,
            ..target
        })
        .contains("`t_average_min`"));
        assert!(
            Averaging { t_min: 6.0, ..base }.validate(5.0).is_ok(),
            "no target, no minimum"
        );
        assert!(bad(Averaging {
            cell_turns: 0,
            ..base
        })
        .contains("`average_cell_turns`"));
        assert!(base.validate(5.0).is_ok());
        assert!(base.is_fixed_flat() && !base.uses_cells());
    }
}
