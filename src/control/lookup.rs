//! From a velocity map v(ω, feed mass) to the table of the paper's Table 1: for each feed mass
//! and target velocity, the ω_ss inside that direction's operating band where the transport
//! velocity equals the target.
//!
//! The band is found from the map and the machine's modes: ω below the first natural frequency
//! above the lower tuned eliminator frequency (the ≈142 rad/s resonance of MODEL.md §7) less a
//! guard, and at least a guard away from every natural frequency. The root is bracketed between
//! neighbouring map points (replicas combined) and refined by regula falsi (Illinois variant) with
//! fresh simulations through a [`VelocityOracle`]. Its uncertainty is the velocity's standard
//! error at the root divided by the local slope |dv/dω|.

use super::law::{ControlLawFile, Direction, LawCurve, LAW_FORMAT};
use super::regression::LinearFit;
use crate::linear::modes::modal_report;
use crate::model::Params;
use crate::output::own::{is_figure, is_numbered, no_dirs, Owned, REPORT_FILE};
use serde::Serialize;

/// The law's figures in `plots/` (`law_DIRECTION_TARGET`, `surface_DIRECTION`).
pub static PLOTS: Owned = Owned {
    files: |n| is_figure(n, |s| s.starts_with("law_") || s.starts_with("surface_")),
    dirs: no_dirs,
};

/// What `vibromap lookup` writes into its directory: the table, the law, the surfaces, the
/// index of a design study's laws, the page, the figures, and each design's law in
/// `design-N/`. Not `map/` (the study a lookup of a study file runs first): that is a study
/// directory under the study's own rule, reused when the same lookup runs again.
pub static OUTPUTS: Owned = Owned {
    files: |n| {
        matches!(
            n,
            "table.csv"
                | "control-law.toml"
                | "surface_right.csv"
                | "surface_left.csv"
                | "designs.csv"
                | REPORT_FILE
        )
    },
    dirs: |d| match d {
        "plots" => Some(&PLOTS),
        d if is_numbered(d, "design-", 1, "") => Some(&OUTPUTS),
        _ => None,
    },
};

/// Something that can measure the transport velocity at (mass, ω): returns (mean, standard error).
pub trait VelocityOracle: Sync {
    fn velocity(&self, feed_mass: f64, omega: f64) -> (f64, f64);
}

/// One map point of one feed mass (replicas combined).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapPoint {
    pub omega: f64,
    pub velocity: f64,
    pub stderr: f64,
    /// Whether the point's direction is certain: always for a map without an ensemble; for an
    /// ensemble, its direction certainty at least the study's `certainty_level`. Roots are
    /// solved only between certain points.
    pub certain: bool,
}

/// Which ω the operating bands may use.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BandRule {
    /// Upper end: the resonance less the guard (rad/s).
    pub resonance: f64,
    /// Natural frequencies to stay away from (rad/s).
    pub natural_frequencies: Vec<f64>,
    /// Half-width of the excluded band around each natural frequency (rad/s).
    pub guard: f64,
}

impl BandRule {
    /// The rule for a machine: its full linearised natural frequencies, and as resonance the
    /// lowest of them above the lower tuned eliminator frequency (both operating points lie just
    /// below it in the paper's design).
    pub fn for_params(p: &Params, guard: f64) -> BandRule {
        let report = modal_report(p);
        BandRule {
            resonance: report.operating_resonance(),
            natural_frequencies: report.full.iter().map(|m| m.omega).collect(),
            guard,
        }
    }

    pub fn allows(&self, omega: f64) -> bool {
        omega < self.resonance - self.guard
            && self
                .natural_frequencies
                .iter()
                .all(|w| (omega - w).abs() > self.guard)
    }
}

/// Outcome of one (mass, target) search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RootStatus {
    /// One root in the band.
    Ok,
    /// Several roots in the operating band; the one nearest the reversal to the other band was taken.
    NotUnique,
    /// The velocity never reaches the target inside the band.
    NoRoot,
}

impl RootStatus {
    pub fn name(self) -> &'static str {
        match self {
            RootStatus::Ok => "ok",
            RootStatus::NotUnique => "not-unique",
            RootStatus::NoRoot => "no-root",
        }
    }
}

/// One row of table.csv.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRow {
    pub feed_mass: f64,
    pub target_velocity: f64,
    pub direction: &'static str,
    pub status: &'static str,
    /// ω_ss at the root (rad/s); NaN without a root.
    pub omega: f64,
    /// Standard error of ω from the velocity's standard error and the local slope (rad/s).
    pub omega_uncertainty: f64,
    /// Final bracket (rad/s).
    pub bracket_lo: f64,
    pub bracket_hi: f64,
    /// Velocity measured nearest the root and its standard error (m/s).
    pub velocity_at_root: f64,
    pub velocity_stderr: f64,
    /// dv/dω across the final bracket (m/s per rad/s).
    pub slope: f64,
    /// Simulations run to refine this root.
    pub refinements: u32,
    /// Every bracketed root on the map, `;`-separated (rad/s).
    pub map_roots: String,
    /// Largest velocity in the target's direction anywhere in the usable ω range (m/s).
    pub best_velocity_in_band: f64,
    /// The direction's operating band: first and last map ω of the widest run moving that way.
    pub band_lo: f64,
    pub band_hi: f64,
    /// Roots of the map (`;`-separated, rad/s) between neighbours of which one is uncertain (an
    /// ensemble's point below the certainty level): not solved, since which motion the machine
    /// is on there depends on its start.
    pub uncertain_roots: String,
}

/// Settings of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refine {
    /// Simulations per root at most (0: map bracket only, linear interpolation).
    pub max_iterations: u32,
    /// Stop once the bracket is narrower than this (rad/s).
    pub omega_tol: f64,
}

struct Bracket {
    a: MapPoint,
    b: MapPoint,
}

fn root_of(br: &Bracket, target: f64) -> f64 {
    let (fa, fb) = (br.a.velocity - target, br.b.velocity - target);
    if fa == fb {
        0.5 * (br.a.omega + br.b.omega)
    } else {
        br.a.omega - fa * (br.b.omega - br.a.omega) / (fb - fa)
    }
}

/// Search one feed mass's map (points sorted by ω or not) for `target`.
pub fn find_root(
    feed_mass: f64,
    map: &[MapPoint],
    target: f64,
    band: &BandRule,
    refine: Refine,
    oracle: Option<&dyn VelocityOracle>,
) -> TableRow {
    let mut pts: Vec<MapPoint> = map
        .iter()
        .copied()
        .filter(|p| p.velocity.is_finite() && band.allows(p.omega) && p.certain)
        .collect();
    pts.sort_by(|a, b| a.omega.total_cmp(&b.omega));
    let mut allowed: Vec<MapPoint> = map
        .iter()
        .copied()
        .filter(|p| p.velocity.is_finite() && band.allows(p.omega))
        .collect();
    allowed.sort_by(|a, b| a.omega.total_cmp(&b.omega));
    let crosses =
        |a: &MapPoint, b: &MapPoint| (a.velocity - target >= 0.0) != (b.velocity - target >= 0.0);
    let uncertain_roots: Vec<String> = allowed
        .windows(2)
        .filter(|w| !(w[0].certain && w[1].certain) && crosses(&w[0], &w[1]))
        .map(|w| format!("{:.4}", root_of(&Bracket { a: w[0], b: w[1] }, target)))
        .collect();
    let want = target.signum();
    let best = pts
        .iter()
        .map(|p| p.velocity * want)
        .fold(f64::NEG_INFINITY, f64::max)
        * want;
    // Neighbouring points only count when no excluded ω lies between them: a bracket across a
    // guard band would interpolate through a resonance.
    let contiguous = |a: &MapPoint, b: &MapPoint| {
        !map.iter().any(|p| {
            p.omega > a.omega && p.omega < b.omega && (!band.allows(p.omega) || !p.certain)
        })
    };
    let all_brackets: Vec<Bracket> = pts
        .windows(2)
        .filter(|w| contiguous(&w[0], &w[1]))
        .filter(|w| {
            // f = 0 counts as non-negative, so a map point exactly on the target is one root, not two.
            (w[0].velocity - target >= 0.0) != (w[1].velocity - target >= 0.0)
        })
        .map(|w| Bracket { a: w[0], b: w[1] })
        .collect();
    // The direction's operating band: the widest run of neighbouring usable points moving in the
    // wanted direction. Narrow runs of either sign near the resonance, where the motion is
    // irregular and replicas disagree, are not operating bands.
    let runs_of = |sign: f64| -> Vec<(usize, usize)> {
        let mut runs = Vec::new();
        let mut start: Option<usize> = None;
        for i in 0..pts.len() {
            let ok = pts[i].velocity * sign > 0.0;
            let joined = i > 0 && contiguous(&pts[i - 1], &pts[i]);
            match (ok, start) {
                (true, Some(s)) if !joined => {
                    runs.push((s, i - 1));
                    start = Some(i);
                }
                (true, None) => start = Some(i),
                (false, Some(s)) => {
                    runs.push((s, i - 1));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            runs.push((s, pts.len() - 1));
        }
        runs
    };
    let widest = |runs: Vec<(usize, usize)>| -> Option<(usize, usize)> {
        runs.into_iter().max_by(|x, y| {
            let wx = pts[x.1].omega - pts[x.0].omega;
            let wy = pts[y.1].omega - pts[y.0].omega;
            wx.total_cmp(&wy).then((x.1 - x.0).cmp(&(y.1 - y.0)))
        })
    };
    let own = widest(runs_of(want));
    let other = widest(runs_of(-want));
    let brackets: Vec<Bracket> = match own {
        Some((lo, hi)) => all_brackets
            .iter()
            .filter(|br| {
                let inside = |p: &MapPoint| p.omega >= pts[lo].omega && p.omega <= pts[hi].omega;
                inside(&br.a) || inside(&br.b)
            })
            .map(|br| Bracket { a: br.a, b: br.b })
            .collect(),
        None => vec![],
    };
    // The reversal the controller crosses when it changes direction: between this band and the
    // other direction's band, at the band edge that faces it.
    let reversal = match (own, other) {
        (Some((lo, hi)), Some((olo, ohi))) => {
            if pts[olo].omega > pts[hi].omega {
                let (a, b) = (pts[hi], pts[hi + 1]);
                Some(root_of(&Bracket { a, b }, 0.0))
            } else if pts[ohi].omega < pts[lo].omega {
                let (a, b) = (pts[lo - 1], pts[lo]);
                Some(root_of(&Bracket { a, b }, 0.0))
            } else {
                None
            }
        }
        _ => None,
    };
    let mut row = TableRow {
        feed_mass,
        target_velocity: target,
        direction: Direction::of_velocity(target).name(),
        status: RootStatus::NoRoot.name(),
        omega: f64::NAN,
        omega_uncertainty: f64::NAN,
        bracket_lo: f64::NAN,
        bracket_hi: f64::NAN,
        velocity_at_root: f64::NAN,
        velocity_stderr: f64::NAN,
        slope: f64::NAN,
        refinements: 0,
        map_roots: all_brackets
            .iter()
            .map(|b| format!("{:.4}", root_of(b, target)))
            .collect::<Vec<_>>()
            .join(";"),
        best_velocity_in_band: if best.is_finite() { best } else { f64::NAN },
        band_lo: own.map(|(lo, _)| pts[lo].omega).unwrap_or(f64::NAN),
        band_hi: own.map(|(_, hi)| pts[hi].omega).unwrap_or(f64::NAN),
        uncertain_roots: uncertain_roots.join(";"),
    };
    if brackets.is_empty() {
        return row;
    }
    let distance = |b: &Bracket| match reversal {
        Some(z) => (root_of(b, target) - z).abs(),
        None => 0.0,
    };
    let chosen = (0..brackets.len())
        .min_by(|&i, &j| distance(&brackets[i]).total_cmp(&distance(&brackets[j])))
        .unwrap();
    let status = if brackets.len() == 1 {
        RootStatus::Ok
    } else {
        RootStatus::NotUnique
    };
    let (mut a, mut b) = (brackets[chosen].a, brackets[chosen].b);
    let mut last: Option<MapPoint> = None;
    // Illinois: an end kept twice in a row has its residual halved, so regula falsi keeps
    // shrinking the bracket from both sides.
    let (mut scale_a, mut scale_b) = (1.0, 1.0);
    let mut last_replaced: Option<bool> = None; // Some(true): a was replaced last
    let mut iterations = 0;
    if let Some(oracle) = oracle {
        while iterations < refine.max_iterations && (b.omega - a.omega) > refine.omega_tol {
            let (fa, fb) = (
                (a.velocity - target) * scale_a,
                (b.velocity - target) * scale_b,
            );
            let c_omega = if fa == fb {
                0.5 * (a.omega + b.omega)
            } else {
                a.omega - fa * (b.omega - a.omega) / (fb - fa)
            };
            let (v, se) = oracle.velocity(feed_mass, c_omega);
            iterations += 1;
            if !v.is_finite() {
                break;
            }
            let c = MapPoint {
                omega: c_omega,
                velocity: v,
                stderr: se,
                certain: true,
            };
            last = Some(c);
            let fc = v - target;
            if fc.abs() <= se {
                break; // within the noise of the measurement: more steps would chase noise
            }
            if (fc > 0.0) == (a.velocity - target > 0.0) {
                a = c;
                scale_a = 1.0;
                if last_replaced == Some(true) {
                    scale_b *= 0.5;
                }
                last_replaced = Some(true);
            } else {
                b = c;
                scale_b = 1.0;
                if last_replaced == Some(false) {
                    scale_a *= 0.5;
                }
                last_replaced = Some(false);
            }
        }
    }
    let final_bracket = Bracket { a, b };
    let slope = (b.velocity - a.velocity) / (b.omega - a.omega);
    let (omega, nearest) = match last {
        Some(c) if (c.velocity - target).abs() <= c.stderr => (c.omega, c),
        _ => {
            let r = root_of(&final_bracket, target);
            let w = ((r - a.omega) / (b.omega - a.omega)).clamp(0.0, 1.0);
            let se = a.stderr + w * (b.stderr - a.stderr);
            let v = a.velocity + w * (b.velocity - a.velocity);
            (
                r,
                MapPoint {
                    omega: r,
                    velocity: v,
                    stderr: se,
                    certain: true,
                },
            )
        }
    };
    row.status = status.name();
    row.omega = omega;
    row.slope = slope;
    row.omega_uncertainty = if slope != 0.0 {
        nearest.stderr / slope.abs()
    } else {
        f64::INFINITY
    };
    row.bracket_lo = a.omega.min(b.omega);
    row.bracket_hi = a.omega.max(b.omega);
    row.velocity_at_root = nearest.velocity;
    row.velocity_stderr = nearest.stderr;
    row.refinements = iterations;
    row
}

/// A lookup that cannot give a usable law.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct Unreachable(pub String);

/// Fit both forms of the law to the rows of each target; every target needs a root at two or
/// more feed masses, else the whole lookup fails with a message naming the target.
pub fn build_law(
    rows: &[TableRow],
    targets: &[f64],
    source: &str,
    eccentricity: f64,
    contact: &str,
    dt: f64,
) -> Result<ControlLawFile, Unreachable> {
    let mut curves = Vec::new();
    for &t in targets {
        let mut with_root: Vec<&TableRow> = rows
            .iter()
            .filter(|r| r.target_velocity == t && r.omega.is_finite())
            .collect();
        with_root.sort_by(|a, b| a.feed_mass.total_cmp(&b.feed_mass));
        let all: Vec<&TableRow> = rows.iter().filter(|r| r.target_velocity == t).collect();
        if with_root.len() < 2 {
            let best = all
                .iter()
                .map(|r| r.best_velocity_in_band)
                .filter(|v| v.is_finite())
                .map(|v| v * t.signum())
                .fold(f64::NEG_INFINITY, f64::max);
            let best_txt = if best.is_finite() {
                format!(
                    "the fastest transport to the {} anywhere in the usable ω range is {:.4} m/s",
                    Direction::of_velocity(t).name(),
                    best * t.signum()
                )
            } else {
                "the map has no usable point in the band".into()
            };
            return Err(Unreachable(format!(
                "target {t} m/s is unreachable: the velocity reaches it inside the operating band at {} of {} feed masses (a law needs at least 2); {best_txt}",
                with_root.len(),
                all.len()
            )));
        }
        let m: Vec<f64> = with_root.iter().map(|r| r.feed_mass).collect();
        let w: Vec<f64> = with_root.iter().map(|r| r.omega).collect();
        let linear = LinearFit::fit(&m, &w).map_err(|e| Unreachable(e.to_string()))?;
        curves.push(LawCurve {
            direction: Direction::of_velocity(t),
            velocity: t,
            feed_mass: m,
            omega: w,
            omega_uncertainty: with_root.iter().map(|r| r.omega_uncertainty).collect(),
            linear,
        });
    }
    Ok(ControlLawFile {
        format: LAW_FORMAT,
        source: source.to_string(),
        eccentricity,
        contact: contact.to_string(),
        dt,
        outside_table: "held at the nearest table mass".into(),
        curves,
    })
}
