//! A study's design axes: any numeric parameter by its dotted key (`eliminators.k_f2`), checked
//! against the parameter's own validation, and the design points they span — a grid (every
//! combination, the first axis outermost) or a deterministic sample of the box (`sobol`:
//! Owen-scrambled Sobol' points; `latin-hypercube`: one point per stratum of every axis), both
//! fixed by the seed so that shards and resumed runs see the same points.

use crate::model::param_keys::{self, KeyKind, KeyLookup};
use crate::model::DriveKind;
use crate::model::Params;
use crate::rng::SplitMix64;
use crate::study::{Axis, StudyError};
use serde::{Deserialize, Serialize};

/// How the design axes are turned into design points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// Every combination of the axes' values.
    #[default]
    Grid,
    /// `samples` Owen-scrambled Sobol' points in the box of the axes' ranges.
    Sobol,
    /// `samples` points, one in each of `samples` equal strata of every axis.
    LatinHypercube,
    /// The points as listed: every axis is a list of the same length, and design point i takes
    /// the i-th value of each (what `vibromap optimize` writes for a generation's candidates).
    Points,
}

impl Sampling {
    pub fn name(self) -> &'static str {
        match self {
            Sampling::Grid => "grid",
            Sampling::Sobol => "sobol",
            Sampling::LatinHypercube => "latin-hypercube",
            Sampling::Points => "points",
        }
    }
}

/// The design axes as the study file wrote them and the design points they give. Empty for a
/// study of the operating space only (one design: the study's `params`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DesignSpace {
    /// Dotted keys, in the file's order; they name the columns of results.csv and points.csv.
    pub keys: Vec<String>,
    /// The axes as written, one per key (kept so that a study read back can be checked).
    pub axes: Vec<Axis>,
    pub sampling: Sampling,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// One row per design point, one value per key.
    pub points: Vec<Vec<f64>>,
}

/// The seed of a sampled design space that does not give one.
pub const DEFAULT_SEED: u64 = 1;

/// The most design points a sampled study may ask for.
pub const MAX_SAMPLES: u32 = 1_000_000;

impl DesignSpace {
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Number of design points (1 without design axes: the study's own parameters).
    pub fn len(&self) -> usize {
        self.points.len().max(1)
    }

    /// The values of design point `d` (empty without design axes).
    pub fn point(&self, d: usize) -> &[f64] {
        self.points.get(d).map_or(&[], |p| p.as_slice())
    }

    /// `base` with design point `d` applied.
    pub fn apply(&self, base: &Params, d: usize) -> Params {
        let mut p = base.clone();
        for (key, value) in self.keys.iter().zip(self.point(d)) {
            p.set_numeric(key, *value)
                .expect("design keys are numeric parameters (checked on resolve)");
        }
        p
    }

    /// The design points' count before any is computed, for the study's size check.
    pub fn count(axes: &[(String, Axis)], sampling: Sampling, samples: Option<u32>) -> u128 {
        match sampling {
            Sampling::Grid => axes.iter().map(|(_, a)| a.len() as u128).product(),
            Sampling::Points => axes.first().map_or(0, |(_, a)| a.len() as u128),
            _ => samples.unwrap_or(0) as u128,
        }
    }

    /// Check the design axes against the parameters they set and build the points. `base` is the
    /// study's resolved `params`; `cpu_only` says whether the study is bound to the CPU (a shape
    /// axis needs it). Every error names `axes.<key>` and says what to do.
    pub fn resolve(
        axes: Vec<(String, Axis)>,
        sampling: Sampling,
        samples: Option<u32>,
        seed: Option<u64>,
        base: &Params,
        cpu_only: bool,
    ) -> Result<DesignSpace, StudyError> {
        if axes.is_empty() {
            if sampling != Sampling::Grid || samples.is_some() || seed.is_some() {
                return Err(StudyError::at(
                    "sampling",
                    format!(
                        "`{}`{} samples design axes, but the study has none; add an axis such as `\"eliminators.k_f2\" = {{ from = 290000.0, to = 350000.0 }}` under [axes], or remove `sampling`, `samples` and `seed`",
                        sampling.name(),
                        if samples.is_some() || seed.is_some() { " with `samples`/`seed`" } else { "" }
                    ),
                ));
            }
            return Ok(DesignSpace::default());
        }
        for (key, axis) in &axes {
            check_key(key, axis, sampling, base, cpu_only)?;
        }
        let points = match sampling {
            Sampling::Grid => {
                if samples.is_some() || seed.is_some() {
                    // Two keys in one: the message reads "`samples`/`seed`: …".
                    return Err(StudyError::at(
                        "samples`/`seed",
                        "a grid takes every combination of its axes' values; set `sampling = \"sobol\"` or `\"latin-hypercube\"` to sample the design space, or remove `samples` and `seed`",
                    ));
                }
                grid(&axes)
            }
            Sampling::Points => {
                if samples.is_some() || seed.is_some() {
                    return Err(StudyError::at(
                        "samples`/`seed",
                        "`sampling = \"points\"` takes the points as listed; remove `samples` and `seed`",
                    ));
                }
                let n = axes[0].1.len();
                if let Some((k, a)) = axes.iter().find(|(_, a)| a.len() != n) {
                    return Err(StudyError::at(
                        format!("axes.{k}"),
                        format!(
                            "`sampling = \"points\"` pairs the i-th values of every axis, so each needs the same count; `{}` has {n}, this one {}",
                            axes[0].0,
                            a.len()
                        ),
                    ));
                }
                let columns: Vec<Vec<f64>> = axes.iter().map(|(_, a)| a.values()).collect();
                let points: Vec<Vec<f64>> = (0..n as usize)
                    .map(|i| columns.iter().map(|c| c[i]).collect())
                    .collect();
                // Identical points would run identical instances that points.csv then counts as
                // replicas of one point; a value repeated in one column is fine.
                let mut order: Vec<usize> = (0..points.len()).collect();
                order.sort_by(|&a, &b| {
                    points[a]
                        .iter()
                        .zip(&points[b])
                        .map(|(x, y)| x.total_cmp(y))
                        .find(|o| o.is_ne())
                        .unwrap_or(std::cmp::Ordering::Equal)
                        .then(a.cmp(&b))
                });
                if let Some(w) = order.windows(2).find(|w| points[w[0]] == points[w[1]]) {
                    return Err(StudyError::at(
                        format!("axes.{}", axes[0].0),
                        format!(
                            "design points {} and {} are the same point ({}); every point of `sampling = \"points\"` must differ in at least one axis (identical instances would be counted as replicas); remove one, and use `replicas` for repeated runs",
                            w[0],
                            w[1],
                            axes.iter()
                                .zip(&points[w[0]])
                                .map(|((k, _), v)| format!("{k} = {v}"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
                points
            }
            Sampling::Sobol | Sampling::LatinHypercube => {
                let n = samples.ok_or_else(|| {
                    StudyError::at(
                        "samples",
                        format!(
                            "`sampling = \"{}\"` needs the number of design points, e.g. `samples = 64`",
                            sampling.name()
                        ),
                    )
                })?;
                if n == 0 || n > MAX_SAMPLES {
                    return Err(StudyError::at(
                        "samples",
                        format!("must lie in 1..={MAX_SAMPLES}, got {n}"),
                    ));
                }
                let seed = seed.unwrap_or(DEFAULT_SEED);
                let boxes: Vec<(f64, f64)> = axes
                    .iter()
                    .map(|(_, a)| match a {
                        Axis::Range { from, to, .. } | Axis::Interval { from, to } => (*from, *to),
                        Axis::List(_) => unreachable!("refused by check_key"),
                    })
                    .collect();
                if sampling == Sampling::Sobol && seed > u64::from(u32::MAX) {
                    // The scrambling takes 32 bits: a folded larger seed would repeat the
                    // samples of a smaller one (4294967296 gave seed 1's).
                    return Err(StudyError::at(
                        "seed",
                        format!(
                            "Sobol' sampling takes a seed in 0..={}, got {seed}; use a smaller seed (the Latin hypercube takes any 64-bit seed)",
                            u32::MAX
                        ),
                    ));
                }
                if sampling == Sampling::Sobol {
                    sobol(&boxes, n, seed)
                } else {
                    latin_hypercube(&boxes, n, seed)
                }
            }
        };
        // Each design point as a whole must be a valid machine (e.g. the drive's own checks).
        let keys: Vec<String> = axes.iter().map(|(k, _)| k.clone()).collect();
        let space = DesignSpace {
            keys,
            axes: axes.into_iter().map(|(_, a)| a).collect(),
            sampling,
            // A grid with either was refused above.
            samples,
            seed,
            points,
        };
        for d in 0..space.points.len() {
            if let Err(e) = space.apply(base, d).validate() {
                return Err(StudyError::at(
                    "axes",
                    format!(
                        "design point {d} ({}) is not a valid machine: `{}`: {}",
                        space.describe(d),
                        e.key,
                        e.message
                    ),
                ));
            }
        }
        Ok(space)
    }

    /// "key = value, …" for design point `d`.
    pub fn describe(&self, d: usize) -> String {
        self.keys
            .iter()
            .zip(self.point(d))
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Whether a key sets the feed's shape (a CPU-only axis).
    pub fn has_shape_axis(&self) -> bool {
        self.keys
            .iter()
            .any(|k| param_keys::lookup(k) == KeyLookup::Numeric(KeyKind::Shape))
    }
}

/// One design axis: its key must name a numeric parameter, its form must suit the sampling and
/// every value (for a sampled range: both ends; the allowed sets are intervals) must pass the
/// parameter's validation.
/// Why a design axis on `key` would change nothing under `drive`, if it would: every design
/// point would then be the same machine, computed again.
fn ignored_by_the_drive(key: &str, drive: DriveKind) -> Option<String> {
    let group = key.split('.').next().unwrap_or("");
    let name = drive.name();
    match (drive, group) {
        (DriveKind::Motor | DriveKind::Kinematic, "vibration") => Some(format!(
            "the `[vibration]` table is used only by `motor.drive = \"prescribed\"`, and this study's drive is \"{name}\", so every design point would be the same machine; set `drive = \"prescribed\"` under [params.motor], or vary a parameter the {name} drive uses"
        )),
        (DriveKind::Kinematic, "motor") => Some(format!(
            "the {name} drive prescribes φ̇ and drops the motor equation, so the motor's characteristic changes nothing; use `motor.drive = \"motor\"` to vary it"
        )),
        (DriveKind::Prescribed, "body" | "vibrator" | "eliminators" | "motor") => Some("under `motor.drive = \"prescribed\"` the trough follows the `[vibration]` table and the machine (body, vibrator, eliminators, motor) drops out, so every design point would be the same; vary a `vibration.*` or `feed.*` parameter, or use the motor drive".to_string()),
        _ => None,
    }
}

fn check_key(
    key: &str,
    axis: &Axis,
    sampling: Sampling,
    base: &Params,
    cpu_only: bool,
) -> Result<(), StudyError> {
    let kind = match param_keys::lookup(key) {
        KeyLookup::Numeric(kind) => kind,
        KeyLookup::NotNumeric(why) => {
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("not a numeric parameter ({why})"),
            ))
        }
        KeyLookup::Unknown => {
            let near = param_keys::suggestions(key);
            let hint = if near.is_empty() {
                "the keys are those of docs/PARAMETERS.md, e.g. `eliminators.k_f2`, `feed.friction`"
                    .to_string()
            } else {
                format!("did you mean `{}`?", near.join("`, `"))
            };
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("unknown axis; an axis is `omega`, `feed_mass`, `eccentricity` or the dotted key of a numeric parameter; {hint}"),
            ));
        }
    };
    if let Some(why) = ignored_by_the_drive(key, base.motor.drive) {
        return Err(StudyError::at(format!("axes.{key}"), why));
    }
    if kind == KeyKind::Shape && !cpu_only {
        return Err(StudyError::at(
            format!("axes.{key}"),
            "the feed's shape (columns × layers) is fixed per GPU batch, so it may be an axis only of a CPU study; set `backend = \"cpu\"`, or run one study per shape",
        ));
    }
    let values: Vec<f64> = match (sampling, axis) {
        (Sampling::Grid, Axis::Interval { from, to }) => {
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("a grid axis needs `steps` (e.g. {{ from = {from}, to = {to}, steps = 5 }}), or set `sampling = \"sobol\"` to sample the range"),
            ))
        }
        (Sampling::Grid, _) | (Sampling::Points, Axis::List(_)) => {
            axis.validate(key, "a finite number", |_| true, sampling == Sampling::Grid)?;
            axis.values()
        }
        (Sampling::Points, _) => {
            return Err(StudyError::at(
                format!("axes.{key}"),
                "`sampling = \"points\"` takes each axis as a list of values, the i-th of each forming design point i",
            ))
        }
        (_, Axis::List(_)) => {
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!(
                    "`sampling = \"{}\"` samples a range: write the axis as {{ from = …, to = … }}, not a list",
                    sampling.name()
                ),
            ))
        }
        (_, Axis::Range { .. } | Axis::Interval { .. }) if kind == KeyKind::Shape => {
            return Err(StudyError::at(
                format!("axes.{key}"),
                "a shape axis takes whole numbers and cannot be sampled; give its values as a list in a grid study",
            ))
        }
        (_, Axis::Range { from, to, .. } | Axis::Interval { from, to }) => {
            if !(from.is_finite() && to.is_finite()) || from >= to {
                return Err(StudyError::at(
                    format!("axes.{key}"),
                    format!("a sampled range needs finite `from` < `to`, got {from} and {to}"),
                ));
            }
            vec![*from, *to]
        }
    };
    for v in values {
        if kind == KeyKind::Shape && !(v >= 1.0 && v.fract() == 0.0 && v <= u32::MAX as f64) {
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("every value must be a whole number >= 1, got {v}"),
            ));
        }
        let mut p = base.clone();
        p.set_numeric(key, v).expect("a numeric key");
        if let Err(e) = p.validate() {
            if e.key == key {
                return Err(StudyError::at(format!("axes.{key}"), e.message));
            }
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("the value {v} makes `{}` invalid: {}", e.key, e.message),
            ));
        }
    }
    Ok(())
}

/// Every combination, the first axis outermost.
fn grid(axes: &[(String, Axis)]) -> Vec<Vec<f64>> {
    let mut points = vec![Vec::new()];
    for (_, axis) in axes {
        let values = axis.values();
        points = points
            .into_iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push(*v);
                    q
                })
            })
            .collect();
    }
    points
}

/// Owen-scrambled Sobol' points (Burley's hash-based scrambling): point i's coordinate j depends
/// on (i, j, seed) only, so the sample is reproducible anywhere.
fn sobol(boxes: &[(f64, f64)], n: u32, seed: u64) -> Vec<Vec<f64>> {
    // The scrambling takes a 32-bit seed; larger ones are refused by `resolve`.
    let seed32 = seed as u32;
    (0..n)
        .map(|i| {
            boxes
                .iter()
                .enumerate()
                .map(|(j, (lo, hi))| {
                    let u = sobol_burley::sample(i, j as u32, seed32) as f64;
                    lo + (hi - lo) * u
                })
                .collect()
        })
        .collect()
}

/// One point in each of `n` equal strata of every axis: the strata are matched by an
/// independent random permutation per axis, the position inside a stratum is uniform.
fn latin_hypercube(boxes: &[(f64, f64)], n: u32, seed: u64) -> Vec<Vec<f64>> {
    let n = n as usize;
    let mut rng = SplitMix64::new(seed);
    let columns: Vec<Vec<f64>> = boxes
        .iter()
        .map(|(lo, hi)| {
            let mut strata: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                strata.swap(i, rng.below(i as u64 + 1) as usize);
            }
            strata
                .into_iter()
                .map(|s| lo + (hi - lo) * (s as f64 + rng.unit()) / n as f64)
                .collect()
        })
        .collect();
    (0..n)
        .map(|i| columns.iter().map(|c| c[i]).collect())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn range(from: f64, to: f64) -> Axis {
        Axis::Interval { from, to }
    }

    fn resolve(
        axes: Vec<(&str, Axis)>,
        s: Sampling,
        n: Option<u32>,
    ) -> Result<DesignSpace, StudyError> {
        DesignSpace::resolve(
            axes.into_iter().map(|(k, a)| (k.to_string(), a)).collect(),
            s,
            n,
            None,
            &Params::default(),
            false,
        )
    }

    #[test]
    fn a_grid_takes_every_combination_with_the_first_axis_outermost() {
        let d = resolve(
            vec![
                ("eliminators.k_f2", Axis::List(vec![3.0e5, 3.2e5])),
                ("feed.friction", Axis::List(vec![0.3, 0.4, 0.5])),
            ],
            Sampling::Grid,
            None,
        )
        .unwrap();
        assert_eq!(d.points.len(), 6);
        assert_eq!(d.points[0], vec![3.0e5, 0.3]);
        assert_eq!(d.points[2], vec![3.0e5, 0.5]);
        assert_eq!(d.points[3], vec![3.2e5, 0.3]);
        let p = d.apply(&Params::default(), 5);
        assert_eq!((p.eliminators.k_f2, p.feed.friction), (3.2e5, 0.5));
    }

    /// Every stratum of every axis holds exactly one point, and the points are reproducible.
    #[test]
    fn a_latin_hypercube_fills_each_stratum_once_and_repeats_with_its_seed() {
        let boxes = [(0.0, 1.0), (10.0, 20.0), (-1.0, 1.0)];
        let n = 37;
        let pts = latin_hypercube(&boxes, n, 7);
        for (j, (lo, hi)) in boxes.iter().enumerate() {
            let mut strata: Vec<usize> = pts
                .iter()
                .map(|p| ((p[j] - lo) / (hi - lo) * n as f64).floor() as usize)
                .collect();
            strata.sort();
            assert_eq!(strata, (0..n as usize).collect::<Vec<_>>(), "axis {j}");
        }
        assert_eq!(pts, latin_hypercube(&boxes, n, 7));
        assert_ne!(pts, latin_hypercube(&boxes, n, 8));
    }

    /// The first 2^k Sobol' points put exactly one point in each of the 2^k cells of width
    /// 2^-k along every axis (the (0, m, s)-net property each coordinate keeps under Owen
    /// scrambling); a pseudo-random sample almost never does.
    #[test]
    fn sobol_points_are_stratified_in_every_coordinate() {
        let boxes = [(0.0, 1.0); 5];
        let pts = sobol(&boxes, 64, 3);
        for j in 0..5 {
            let mut cells: Vec<usize> = pts.iter().map(|p| (p[j] * 64.0) as usize).collect();
            cells.sort();
            assert_eq!(cells, (0..64).collect::<Vec<_>>(), "axis {j}");
        }
        assert_eq!(pts, sobol(&boxes, 64, 3));
        assert_ne!(pts, sobol(&boxes, 64, 4));
    }

    #[test]
    fn sampled_points_lie_in_the_ranges() {
        let d = resolve(
            vec![
                ("eliminators.k_f2", range(2.9e5, 3.5e5)),
                ("feed.friction", range(0.3, 0.5)),
            ],
            Sampling::Sobol,
            Some(16),
        )
        .unwrap();
        assert_eq!(d.points.len(), 16);
        assert!(d
            .points
            .iter()
            .all(|p| (2.9e5..3.5e5).contains(&p[0]) && (0.3..0.5).contains(&p[1])));
    }

    /// Points may share a value in one column (two optimiser candidates on one face of the box),
    /// but not be the same point.
    #[test]
    fn points_may_repeat_a_value_in_a_column_but_not_a_whole_point() {
        let k = |v: Vec<f64>| ("eliminators.k_f2", Axis::List(v));
        let m = |v: Vec<f64>| ("eliminators.m2", Axis::List(v));
        let ok = resolve(
            vec![k(vec![3e5, 3e5, 3.2e5]), m(vec![15.0, 16.0, 15.0])],
            Sampling::Points,
            None,
        )
        .unwrap();
        assert_eq!(ok.points.len(), 3);
        let e = resolve(
            vec![k(vec![3e5, 3.2e5, 3e5]), m(vec![15.0, 16.0, 15.0])],
            Sampling::Points,
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`axes.eliminators.k_f2`: design points 0 and 2 are the same point (eliminators.k_f2 = 300000, eliminators.m2 = 15)"),
            "{e}"
        );
        // A grid axis still takes each value once.
        let e = resolve(vec![k(vec![3e5, 3e5])], Sampling::Grid, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("the value 300000 appears 2 times"), "{e}");
    }

    #[test]
    fn bad_design_axes_are_refused_with_the_reason() {
        let err = |axes, s, n| resolve(axes, s, n).unwrap_err().to_string();
        let e = err(
            vec![("eliminators.kf2", Axis::List(vec![1.0]))],
            Sampling::Grid,
            None,
        );
        assert!(
            e.contains("`axes.eliminators.kf2`: unknown axis")
                && e.contains("did you mean `eliminators.k_f2`?"),
            "{e}"
        );
        let e = err(
            vec![("feed.contact", Axis::List(vec![1.0]))],
            Sampling::Grid,
            None,
        );
        assert!(e.contains("not a numeric parameter"), "{e}");
        let e = err(
            vec![("feed.layers", Axis::List(vec![2.0, 3.0]))],
            Sampling::Grid,
            None,
        );
        assert!(e.contains("backend = \"cpu\""), "{e}");
        let e = err(
            vec![("eliminators.k_f2", Axis::List(vec![-1.0]))],
            Sampling::Grid,
            None,
        );
        assert!(e.contains("`axes.eliminators.k_f2`: must be > 0"), "{e}");
        let e = err(
            vec![("feed.friction", Axis::List(vec![0.3]))],
            Sampling::Sobol,
            Some(4),
        );
        assert!(e.contains("not a list"), "{e}");
        let e = err(
            vec![("feed.friction", range(0.3, 0.5))],
            Sampling::Sobol,
            None,
        );
        assert!(e.contains("`samples`"), "{e}");
        let e = err(
            vec![("feed.friction", range(0.3, 0.5))],
            Sampling::Grid,
            None,
        );
        assert!(e.contains("needs `steps`"), "{e}");
        let e = err(vec![], Sampling::Sobol, Some(4));
        assert!(e.contains("the study has none"), "{e}");
        // A shape axis is fine on the CPU, with whole numbers only.
        let cpu = |v: Vec<f64>| {
            DesignSpace::resolve(
                vec![("feed.layers".into(), Axis::List(v))],
                Sampling::Grid,
                None,
                None,
                &Params::default(),
                true,
            )
        };
        assert_eq!(cpu(vec![2.0, 3.0]).unwrap().points.len(), 2);
        assert!(cpu(vec![2.5])
            .unwrap_err()
            .to_string()
            .contains("whole number"));
    }
}
