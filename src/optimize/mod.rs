//! `vibromap optimize`'s definition and judgement: the optimisation file (design variables with
//! bounds, the operating set each design is judged on as a study without design axes, the
//! objective, the constraints, the algorithm and its budget), each generation's candidates as a
//! study file (`sampling = "points"`: one design point per candidate), and the score of each
//! candidate from the design metrics of `study::figures::designs`. The search itself is [`cmaes`]; the
//! driver that runs each generation as a durable study is `cli::optimize`.

pub mod bracket;
pub mod cmaes;
pub mod error;
pub mod report;

use crate::study::figures::designs::MassMetrics;
use crate::study::Study;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Why an optimisation file is refused: the key at fault and what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct OptimizeError {
    pub key: String,
    pub message: String,
}

fn refuse(key: impl Into<String>, message: impl Into<String>) -> OptimizeError {
    OptimizeError {
        key: format!("`{}`", key.into()),
        message: message.into(),
    }
}

/// One design variable: a numeric parameter by its dotted key, searched between `from` and `to`
/// (on a log scale with `log = true`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variable {
    pub from: f64,
    pub to: f64,
    #[serde(default)]
    pub log: bool,
}

impl Variable {
    /// The parameter value at `u` in [0, 1].
    pub fn value(&self, u: f64) -> f64 {
        // The bounds exactly (exp(ln 10) is not 10): a candidate on the box's face is the bound.
        if u <= 0.0 {
            return self.from;
        }
        if u >= 1.0 {
            return self.to;
        }
        if self.log {
            (self.from.ln() + u * (self.to.ln() - self.from.ln())).exp()
        } else {
            self.from + u * (self.to - self.from)
        }
    }
}

/// What to make as large (or as small) as possible: one metric, or a weighted sum of metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Goal {
    One(String),
    Weighted(BTreeMap<String, f64>),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Objective {
    #[serde(default)]
    pub maximize: Option<Goal>,
    #[serde(default)]
    pub minimize: Option<Goal>,
    /// The reversal frequency aimed at (rad/s), for the metric `reversal_distance_max`.
    #[serde(default)]
    pub reversal_target: Option<f64>,
}

/// A bound on a metric: `min`, `max` or both.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bound {
    #[serde(default)]
    pub min: Option<f64>,
    #[serde(default)]
    pub max: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Algorithm {
    /// Only `cma-es` (the default).
    #[serde(default = "Algorithm::default_name")]
    pub name: AlgorithmName,
    /// Candidates per generation (default 4 + ⌊3 ln n⌋).
    #[serde(default)]
    pub population: Option<usize>,
    /// Initial step in the normalised box [0, 1]ⁿ (default 0.3).
    #[serde(default = "Algorithm::default_sigma0")]
    pub sigma0: f64,
    /// Generations to run (the budget is generations × population designs).
    pub generations: u32,
    #[serde(default = "Algorithm::default_seed")]
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlgorithmName {
    CmaEs,
    /// The Owen-scrambled Sobol' sequence (points g·λ … (g+1)·λ − 1 in generation g), as a design
    /// study would sample the box: no search, the baseline CMA-ES is compared with.
    Sobol,
}

impl AlgorithmName {
    /// The name in messages and the report.
    pub fn label(self) -> &'static str {
        match self {
            AlgorithmName::CmaEs => "CMA-ES",
            AlgorithmName::Sobol => "Sobol' sampling",
        }
    }
}

/// The search a file asks for, at its start ([`Optimize::search`]).
#[derive(Debug, Clone)]
pub enum Search {
    CmaEs(Box<cmaes::CmaEs>),
    Sobol {
        n: usize,
        lambda: usize,
        seed: u32,
        generation: u32,
    },
}

impl Search {
    /// The next generation's candidates in the unit cube.
    pub fn ask(&self) -> Vec<cmaes::Candidate> {
        match self {
            Search::CmaEs(es) => es.ask(),
            Search::Sobol {
                n,
                lambda,
                seed,
                generation,
            } => (0..*lambda)
                .map(|k| {
                    let i = (*generation as usize * lambda + k) as u32;
                    let x: Vec<f64> = (0..*n)
                        .map(|j| sobol_burley::sample(i, j as u32, *seed) as f64)
                        .collect();
                    cmaes::Candidate {
                        y: nalgebra::DVector::zeros(*n),
                        x_sampled: nalgebra::DVector::from_vec(x.clone()),
                        x,
                        repair: 0.0,
                    }
                })
                .collect(),
        }
    }

    /// Tell the search how the candidates of [`Search::ask`] ranked, best first.
    pub fn tell(&mut self, ranked: &[&cmaes::Candidate]) {
        match self {
            Search::CmaEs(es) => es.tell(ranked),
            Search::Sobol { generation, .. } => *generation += 1,
        }
    }
}

impl Algorithm {
    fn default_name() -> AlgorithmName {
        AlgorithmName::CmaEs
    }
    fn default_sigma0() -> f64 {
        0.3
    }
    fn default_seed() -> u64 {
        1
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct OptimizeFile {
    name: Option<String>,
    variables: BTreeMap<String, Variable>,
    operating: toml::Table,
    objective: Objective,
    #[serde(default)]
    constraints: BTreeMap<String, Bound>,
    algorithm: Algorithm,
    /// The best design's own map: the operating set with this ω axis instead (default: the
    /// operating set's).
    #[serde(default)]
    best_omega: Option<toml::Value>,
    /// Refine each design's band edges and reversal by a bracketing search in ω after the
    /// operating grid ([`bracket`]); without it the grid alone is used.
    #[serde(default)]
    bracket: Option<bracket::Bracket>,
}

/// The metrics a design is judged by, each over every feed mass and eccentricity of the
/// operating set ([`Metrics::of`]).
pub const METRICS: [(&str, &str); 13] = [
    (
        "right_band_width_min",
        "the narrowest right band (rad/s; 0 where a mass has none)",
    ),
    (
        "left_band_width_min",
        "the narrowest left band (rad/s; 0 where a mass has none)",
    ),
    ("band_width_min", "the narrower of the two above (rad/s)"),
    (
        "right_peak_velocity_min",
        "the smallest peak |v| of the right bands (m/s)",
    ),
    (
        "left_peak_velocity_min",
        "the smallest peak |v| of the left bands (m/s)",
    ),
    ("reversal_omega_mean", "the mean reversal frequency (rad/s)"),
    (
        "reversal_spread",
        "the reversal's range over the feed masses (rad/s)",
    ),
    (
        "reversal_distance_max",
        "the largest |reversal − objective.reversal_target| (rad/s)",
    ),
    (
        "left_margin_to_resonance_min",
        "the smallest distance of a left band to the resonance (rad/s)",
    ),
    ("amp_max", "the largest trough amplitude inside a band (m)"),
    (
        "foundation_force_max",
        "the largest foundation force inside a band (N)",
    ),
    (
        "unsettled_share",
        "the share of the operating points that did not settle (default constraint: max = 0)",
    ),
    (
        "diverged_share",
        "the share of the operating points that diverged (default constraint: max = 0)",
    ),
];

/// A design's metrics, by the names of [`METRICS`], and its failed points.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    pub values: BTreeMap<&'static str, f64>,
    pub points: usize,
    pub unsettled: usize,
    pub diverged: usize,
}

impl Metrics {
    /// The metrics of one design from its rows of `study::figures::designs::metrics` (one per feed mass
    /// and eccentricity). A missing band counts as width 0 and peak 0; a missing reversal as NaN.
    pub fn of(rows: &[&MassMetrics], reversal_target: Option<f64>) -> Metrics {
        let min = |f: &dyn Fn(&MassMetrics) -> f64| {
            rows.iter().map(|r| f(r)).fold(f64::INFINITY, f64::min)
        };
        let max_of = |f: &dyn Fn(&MassMetrics) -> Option<f64>| {
            rows.iter().filter_map(|r| f(r)).fold(f64::NAN, f64::max)
        };
        let total: usize = rows.iter().map(|r| r.points).sum();
        let share = |f: fn(&MassMetrics) -> usize| {
            if total == 0 {
                1.0
            } else {
                rows.iter().map(|r| f(r)).sum::<usize>() as f64 / total as f64
            }
        };
        let right_w = min(&|r| r.right.as_ref().map_or(0.0, |b| b.width()));
        let left_w = min(&|r| r.left.as_ref().map_or(0.0, |b| b.width()));
        let revs: Vec<f64> = rows.iter().filter_map(|r| r.reversal_omega).collect();
        let all_revs = revs.len() == rows.len() && !rows.is_empty();
        let rev_mean = if all_revs {
            revs.iter().sum::<f64>() / revs.len() as f64
        } else {
            f64::NAN
        };
        let rev_spread = if all_revs {
            revs.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
                - revs.iter().cloned().fold(f64::INFINITY, f64::min)
        } else {
            f64::NAN
        };
        let rev_dist = match reversal_target {
            Some(t) if all_revs => revs.iter().map(|r| (r - t).abs()).fold(0.0, f64::max),
            _ => f64::NAN,
        };
        let margin = if rows.iter().all(|r| r.left.is_some()) && !rows.is_empty() {
            min(&|r| r.left_margin_to_resonance().unwrap_or(f64::NAN))
        } else {
            f64::NAN
        };
        let amp = max_of(&|r| {
            [r.right.as_ref(), r.left.as_ref()]
                .into_iter()
                .flatten()
                .map(|b| b.amp_max)
                .reduce(f64::max)
        });
        let force = max_of(&|r| {
            [r.right.as_ref(), r.left.as_ref()]
                .into_iter()
                .flatten()
                .map(|b| b.foundation_force_max)
                .reduce(f64::max)
        });
        let values = BTreeMap::from([
            ("right_band_width_min", right_w),
            ("left_band_width_min", left_w),
            ("band_width_min", right_w.min(left_w)),
            (
                "right_peak_velocity_min",
                min(&|r| r.right.as_ref().map_or(0.0, |b| b.peak_velocity.abs())),
            ),
            (
                "left_peak_velocity_min",
                min(&|r| r.left.as_ref().map_or(0.0, |b| b.peak_velocity.abs())),
            ),
            ("reversal_omega_mean", rev_mean),
            ("reversal_spread", rev_spread),
            ("reversal_distance_max", rev_dist),
            ("left_margin_to_resonance_min", margin),
            ("amp_max", amp),
            ("foundation_force_max", force),
            ("unsettled_share", share(|r| r.unsettled)),
            ("diverged_share", share(|r| r.diverged)),
        ]);
        Metrics {
            values,
            points: rows.iter().map(|r| r.points).sum(),
            unsettled: rows.iter().map(|r| r.unsettled).sum(),
            diverged: rows.iter().map(|r| r.diverged).sum(),
        }
    }
}

/// The verdict on one candidate: feasible or not, its objective (to be maximised), and by how
/// much it misses the constraints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    pub objective: f64,
    pub feasible: bool,
    /// 0 when feasible: the sum of each constraint's miss relative to its bound (to 1 for a
    /// bound of 0), 1 for a metric that could not be computed.
    pub violation: f64,
}

/// A checked optimisation.
#[derive(Debug, Clone)]
pub struct Optimize {
    pub name: String,
    pub variables: Vec<(String, Variable)>,
    /// The operating set as the file gave it (the study each generation extends).
    pub operating: toml::Table,
    /// The operating set resolved, for its checks and its base parameters.
    pub base: Study,
    pub objective: Objective,
    pub constraints: Vec<(String, Bound)>,
    pub algorithm: Algorithm,
    pub best_omega: Option<toml::Value>,
    pub bracket: Option<bracket::Bracket>,
}

/// The largest generation a file may ask for, and the largest population.
pub const MAX_GENERATIONS: u32 = 10_000;
pub const MAX_POPULATION: usize = 10_000;

fn metric_known(key: &str) -> bool {
    METRICS.iter().any(|(k, _)| *k == key)
}

fn unknown_metric(key: &str, name: &str) -> OptimizeError {
    refuse(
        key,
        format!(
            "unknown metric `{name}`; the metrics are {}",
            METRICS
                .iter()
                .map(|(k, _)| format!("`{k}`"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    )
}

impl Optimize {
    pub fn from_toml_str(text: &str, name_hint: &str) -> Result<Optimize, OptimizeError> {
        let f: OptimizeFile = toml::from_str(text).map_err(|e| OptimizeError {
            key: "the file".into(),
            message: crate::model::params::format_toml_error(&e),
        })?;
        if f.operating
            .get("axes")
            .and_then(|a| a.as_table())
            .is_none_or(|a| !a.contains_key("omega"))
        {
            return Err(refuse(
                "operating.axes.omega",
                "the operating set needs an ω axis (the bands and the reversal are read from v(ω)), e.g. omega = { from = 128.0, to = 160.0, steps = 33 }",
            ));
        }
        for key in ["sampling", "samples", "seed", "name"] {
            if f.operating.contains_key(key) {
                return Err(refuse(
                    format!("operating.{key}"),
                    "the design points are the optimiser's: leave sampling, samples and seed out of the operating set (and name the optimisation at the top)",
                ));
            }
        }
        let base = Study::from_toml_str(
            &toml::to_string(&f.operating).unwrap_or_default(),
            name_hint,
        )
        .map_err(|e| refuse("operating", e.to_string()))?;
        if !base.design.is_empty() {
            return Err(refuse(
                "operating.axes",
                format!(
                    "the operating set has design axes ({}); put the parameters to search under [variables] instead",
                    base.design.keys.join(", ")
                ),
            ));
        }
        if f.variables.is_empty() {
            return Err(refuse("variables", "give at least one design variable, e.g. \"eliminators.k_f2\" = { from = 2.9e5, to = 3.5e5 }"));
        }
        for (k, v) in &f.variables {
            let key = format!("variables.{k}");
            if !(v.from.is_finite() && v.to.is_finite() && v.from < v.to) {
                return Err(refuse(
                    key,
                    format!(
                        "needs finite bounds with from < to, got from = {}, to = {}",
                        v.from, v.to
                    ),
                ));
            }
            if v.log && v.from <= 0.0 {
                return Err(refuse(
                    key,
                    format!("a log-scale variable needs from > 0, got {}", v.from),
                ));
            }
            // The same checks as a design axis of a study: a numeric parameter that the drive
            // uses, valid at both bounds.
            let mut probe = without_axes(&f.operating);
            probe.insert("sampling".into(), toml::Value::String("sobol".into()));
            probe.insert("samples".into(), toml::Value::Integer(2));
            let mut axes = toml::Table::new();
            let mut range = toml::Table::new();
            range.insert("from".into(), toml::Value::Float(v.from));
            range.insert("to".into(), toml::Value::Float(v.to));
            axes.insert(k.clone(), toml::Value::Table(range));
            axes.insert(
                "omega".into(),
                toml::Value::Array(vec![toml::Value::Float(130.0)]),
            );
            probe.insert("axes".into(), toml::Value::Table(axes));
            let probe = toml::to_string(&probe).unwrap_or_default();
            Study::from_toml_str(&probe, name_hint).map_err(|e| refuse(key, e.to_string()))?;
        }
        let goal = match (&f.objective.maximize, &f.objective.minimize) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(refuse("objective", "give one of `maximize` or `minimize`: a metric name, or a table of metric = weight"))
            }
            (Some(g), None) | (None, Some(g)) => g,
        };
        let names: Vec<&String> = match goal {
            Goal::One(m) => vec![m],
            Goal::Weighted(w) => {
                if w.is_empty() {
                    return Err(refuse("objective", "the weighted sum has no metric"));
                }
                if let Some((k, v)) = w.iter().find(|(_, v)| !v.is_finite()) {
                    return Err(refuse(
                        format!("objective.{k}"),
                        format!("the weight must be finite, got {v}"),
                    ));
                }
                w.keys().collect()
            }
        };
        if let Some(t) = f
            .objective
            .reversal_target
            .filter(|t| !t.is_finite() || *t <= 0.0)
        {
            return Err(refuse(
                "objective.reversal_target",
                format!("must be a finite frequency > 0 rad/s, got {t}"),
            ));
        }
        for m in names {
            if !metric_known(m) {
                return Err(unknown_metric("objective", m));
            }
            if m == "reversal_distance_max" && f.objective.reversal_target.is_none() {
                return Err(refuse("objective.reversal_target", "`reversal_distance_max` needs the reversal frequency aimed at, e.g. reversal_target = 135.5"));
            }
        }
        for (k, b) in &f.constraints {
            if !metric_known(k) {
                return Err(unknown_metric(&format!("constraints.{k}"), k));
            }
            if b.min.is_none() && b.max.is_none()
                || [b.min, b.max].iter().flatten().any(|v| !v.is_finite())
            {
                return Err(refuse(
                    format!("constraints.{k}"),
                    "give a finite `min`, `max` or both",
                ));
            }
            if let (Some(lo), Some(hi)) = (b.min, b.max) {
                if lo > hi {
                    return Err(refuse(
                        format!("constraints.{k}"),
                        format!(
                            "`min` {lo} is above `max` {hi}: no design could meet it; swap them"
                        ),
                    ));
                }
            }
        }
        let a = f.algorithm;
        if !(a.sigma0.is_finite() && a.sigma0 > 0.0 && a.sigma0 <= 1.0) {
            return Err(refuse(
                "algorithm.sigma0",
                format!(
                    "the initial step in the normalised box must lie in (0, 1], got {}",
                    a.sigma0
                ),
            ));
        }
        if a.name == AlgorithmName::Sobol && a.seed > u64::from(u32::MAX) {
            return Err(refuse(
                "algorithm.seed",
                format!(
                    "Sobol' sampling takes a seed in 0..={}, got {}; use a smaller seed",
                    u32::MAX,
                    a.seed
                ),
            ));
        }
        if a.generations == 0 || a.generations > MAX_GENERATIONS {
            return Err(refuse(
                "algorithm.generations",
                format!("must lie in 1..={MAX_GENERATIONS}, got {}", a.generations),
            ));
        }
        if let Some(p) = a.population {
            if !(4..=MAX_POPULATION).contains(&p) {
                return Err(refuse(
                    "algorithm.population",
                    format!(
                        "must lie in 4..={MAX_POPULATION} (CMA-ES ranks the better half), got {p}"
                    ),
                ));
            }
        }
        if let Some(b) = f.bracket {
            if !(1..=bracket::MAX_ROUNDS).contains(&b.rounds) {
                return Err(refuse(
                    "bracket.rounds",
                    format!(
                        "must lie in 1..={} (each round is one batch over the generation), got {}",
                        bracket::MAX_ROUNDS,
                        b.rounds
                    ),
                ));
            }
            if !(b.tolerance.is_finite() && b.tolerance > 0.0) {
                return Err(refuse(
                    "bracket.tolerance",
                    format!(
                        "must be a width in ω > 0 rad/s, e.g. 0.02, got {}",
                        crate::model::shown(b.tolerance)
                    ),
                ));
            }
        }
        // An unsettled or diverged point makes a design infeasible unless the file allows it.
        let mut constraints = f.constraints;
        for k in ["unsettled_share", "diverged_share"] {
            constraints.entry(k.into()).or_insert(Bound {
                min: None,
                max: Some(0.0),
            });
        }
        let name = f.name.unwrap_or_else(|| name_hint.to_string());
        crate::study::check_plain_name(&name).map_err(|e| refuse("name", e.to_string()))?;
        Ok(Optimize {
            name,
            variables: f.variables.into_iter().collect(),
            operating: f.operating,
            base,
            objective: f.objective,
            constraints: constraints.into_iter().collect(),
            algorithm: a,
            best_omega: f.best_omega,
            bracket: f.bracket,
        })
    }

    pub fn population(&self) -> usize {
        self.algorithm
            .population
            .unwrap_or_else(|| cmaes::default_population(self.variables.len()))
    }

    /// The search, at its start.
    pub fn search(&self) -> Search {
        match self.algorithm.name {
            AlgorithmName::CmaEs => Search::CmaEs(Box::new(cmaes::CmaEs::new(
                vec![0.5; self.variables.len()],
                self.algorithm.sigma0,
                self.population(),
                self.algorithm.seed,
            ))),
            AlgorithmName::Sobol => Search::Sobol {
                n: self.variables.len(),
                lambda: self.population(),
                seed: self.algorithm.seed as u32,
                generation: 0,
            },
        }
    }

    /// The parameter values of a point of the unit cube.
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.variables
            .iter()
            .zip(u)
            .map(|((_, v), u)| v.value(*u))
            .collect()
    }

    /// The study file of one generation: the operating set, with one design point per candidate.
    pub fn generation_study(&self, name: &str, designs: &[Vec<f64>]) -> String {
        let mut t = self.operating.clone();
        t.insert("name".into(), toml::Value::String(name.into()));
        t.insert("sampling".into(), toml::Value::String("points".into()));
        let axes = t
            .entry("axes")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .expect("checked: axes is a table");
        for (i, (k, _)) in self.variables.iter().enumerate() {
            axes.insert(
                k.clone(),
                toml::Value::Array(designs.iter().map(|d| toml::Value::Float(d[i])).collect()),
            );
        }
        toml::to_string(&t).expect("a TOML table serialises")
    }

    /// The best design's own study: the operating set on the best design's parameters, with the
    /// `best_omega` axis where given.
    pub fn best_study(&self, name: &str, design: &[f64]) -> String {
        let mut t = self.operating.clone();
        t.insert("name".into(), toml::Value::String(name.into()));
        let params = t
            .entry("params")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .expect("params is a table");
        for ((k, _), v) in self.variables.iter().zip(design) {
            let (table, leaf) = k.split_once('.').expect("a parameter key is dotted");
            params
                .entry(table)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .expect("a parameter table")
                .insert(leaf.into(), toml::Value::Float(*v));
        }
        if let Some(w) = &self.best_omega {
            if let Some(axes) = t.get_mut("axes").and_then(|a| a.as_table_mut()) {
                axes.insert("omega".into(), w.clone());
            }
        }
        toml::to_string(&t).expect("a TOML table serialises")
    }

    /// Judge one design by its metrics.
    pub fn score(&self, m: &Metrics) -> Score {
        let value = |k: &str| m.values.get(k).copied().unwrap_or(f64::NAN);
        let (goal, sign) = match (&self.objective.maximize, &self.objective.minimize) {
            (Some(g), _) => (g, 1.0),
            (None, Some(g)) => (g, -1.0),
            (None, None) => unreachable!("checked in from_toml_str"),
        };
        let objective = sign
            * match goal {
                Goal::One(k) => value(k),
                Goal::Weighted(w) => w.iter().map(|(k, wt)| wt * value(k)).sum(),
            };
        let mut violation = 0.0;
        for (k, b) in &self.constraints {
            let v = value(k);
            for (bound, miss) in [
                (b.min, b.min.map(|lo| lo - v)),
                (b.max, b.max.map(|hi| v - hi)),
            ] {
                if let (Some(bound), Some(miss)) = (bound, miss) {
                    if miss.is_nan() {
                        violation += 1.0;
                    } else if miss > 0.0 {
                        violation += miss / if bound == 0.0 { 1.0 } else { bound.abs() };
                    }
                }
            }
        }
        if !objective.is_finite() {
            violation += 1.0;
        }
        Score {
            objective,
            feasible: violation == 0.0,
            violation,
        }
    }
}

fn without_axes(t: &toml::Table) -> toml::Table {
    let mut t = t.clone();
    t.remove("axes");
    t
}

/// The rank order of a generation (best first): feasible candidates by objective, with the
/// squared distance their sample lay outside the box as a penalty scaled to the generation's
/// objectives, then infeasible ones by violation (plus the same penalty). Ties keep the
/// candidates' order, so the order is a function of the scores alone.
pub fn rank(scores: &[Score], repairs: &[f64]) -> Vec<usize> {
    let scale = scores
        .iter()
        .filter(|s| s.feasible)
        .map(|s| s.objective.abs())
        .fold(1.0, f64::max);
    let key = |i: usize| -> (bool, f64) {
        let s = scores[i];
        if s.feasible {
            (false, -s.objective + scale * repairs[i])
        } else {
            (true, s.violation + repairs[i])
        }
    };
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1))
    });
    order
}

#[cfg(test)]
mod tests {

    /// The Sobol' baseline asks for consecutive points of the scrambled sequence: over two
    /// generations of 4 the 8 points fall one in each eighth of every coordinate (the
    /// stratification of the first 2^k points), which repeating a generation's points would not.
    #[test]
    fn the_sobol_baseline_walks_the_sequence_one_generation_after_another() {
        let mut s = Search::Sobol {
            n: 3,
            lambda: 4,
            seed: 5,
            generation: 0,
        };
        let mut xs = Vec::new();
        for _ in 0..2 {
            let c = s.ask();
            assert!(c.iter().all(|c| c.repair == 0.0 && c.x.len() == 3));
            s.tell(&c.iter().collect::<Vec<_>>());
            xs.extend(c.into_iter().map(|c| c.x));
        }
        for j in 0..3 {
            let mut cells: Vec<usize> = xs.iter().map(|x| (x[j] * 8.0) as usize).collect();
            cells.sort();
            assert_eq!(cells, (0..8).collect::<Vec<_>>(), "coordinate {j}: {xs:?}");
        }
    }
    use super::*;

    const FILE: &str = r#"
name = "t"
[variables]
"eliminators.k_f2" = { from = 2.9e5, to = 3.5e5 }
"eliminators.m2" = { from = 10.0, to = 16.0, log = true }
[operating]
replicas = 1
contact = "spring-dashpot"
t_settle = 0.02
t_average = 0.02
[operating.axes]
omega = { from = 130.0, to = 140.0, steps = 5 }
feed_mass = [10.0, 20.0]
[objective]
maximize = "band_width_min"
[constraints]
amp_max = { max = 3e-3 }
[algorithm]
population = 6
generations = 3
"#;

    #[test]
    fn a_valid_file_resolves_and_a_generation_is_a_study_of_its_candidates() {
        let o = Optimize::from_toml_str(FILE, "x").unwrap();
        assert_eq!(o.population(), 6);
        let designs = vec![
            o.values(&[0.0, 0.0]),
            o.values(&[1.0, 1.0]),
            o.values(&[0.5, 0.5]),
        ];
        assert_eq!(designs[0], vec![2.9e5, 10.0]);
        assert!(
            (designs[2][1] - (10.0f64 * 16.0).sqrt()).abs() < 1e-12,
            "log midpoint"
        );
        let s = Study::from_toml_str(&o.generation_study("t-gen-000", &designs), "g").unwrap();
        assert_eq!(s.design.len(), 3);
        assert_eq!(s.design.point(1), &[3.5e5, 16.0][..]);
        assert_eq!(s.len(), 3 * 5 * 2);
        let b = Study::from_toml_str(&o.best_study("t-best", &designs[1]), "b").unwrap();
        assert!(b.design.is_empty());
        assert_eq!(b.params.eliminators.k_f2, 3.5e5);
        assert_eq!(b.params.eliminators.m2, 16.0);
    }

    #[test]
    fn bad_files_name_the_key() {
        let e = |from: &str, to: &str| {
            Optimize::from_toml_str(&FILE.replace(from, to), "x")
                .unwrap_err()
                .to_string()
        };
        assert!(e("band_width_min", "band_wdth").contains("unknown metric `band_wdth`"));
        assert!(e("from = 10.0, to = 16.0", "from = 16.0, to = 10.0")
            .contains("`variables.eliminators.m2`"));
        assert!(
            e("\"eliminators.m2\"", "\"eliminators.mm2\"").contains("variables.eliminators.mm2")
        );
        assert!(e("generations = 3", "generations = 0").contains("`algorithm.generations`"));
        assert!(e("population = 6", "population = 2").contains("`algorithm.population`"));
        assert!(e("omega = {", "omegax = {").contains("operating"));
        assert!(e("amp_max = { max = 3e-3 }", "amp_max = {}").contains("`constraints.amp_max`"));
        assert!(e(
            "amp_max = { max = 3e-3 }",
            "amp_max = { min = 4e-3, max = 3e-3 }"
        )
        .contains("`min` 0.004 is above `max` 0.003"));
        assert!(e("maximize", "minimize = \"amp_max\"\nmaximize")
            .contains("one of `maximize` or `minimize`"));
    }

    #[test]
    fn feasible_candidates_rank_first_by_objective_then_the_rest_by_violation() {
        let s = |objective, violation: f64| Score {
            objective,
            feasible: violation == 0.0,
            violation,
        };
        let scores = [
            s(1.0, 0.0),
            s(9.0, 0.5),
            s(3.0, 0.0),
            s(2.0, 0.1),
            s(3.0, 0.0),
        ];
        assert_eq!(rank(&scores, &[0.0; 5]), vec![2, 4, 0, 3, 1]);
        // A repaired sample loses to an unrepaired one of the same objective.
        assert_eq!(
            rank(&scores, &[0.0, 0.0, 0.01, 0.0, 0.0]),
            vec![4, 2, 0, 3, 1]
        );
    }
}
