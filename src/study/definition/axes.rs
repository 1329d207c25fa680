//! A study's axes as written: `[axes]` read by `AxesVisitor` (the operating axes by name, every
//! other key, quoted or nested, a design axis) and each axis's values (`Axis`: a list, a range
//! with steps, or a sampled interval), with the messages that name the axis.

use crate::study::StudyError;
use serde::{Deserialize, Serialize};

/// One axis of the grid: an explicit list, or `{ from, to, steps }` evenly spaced (ends included);
/// a sampled design axis (`sampling = "sobol"` …) is the range `{ from, to }` alone. Read by
/// `AxisVisitor`: unknown keys in the range form are refused (with a suggestion for the likely
/// typos), and the message names the axis.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Axis {
    List(Vec<f64>),
    Range { from: f64, to: f64, steps: u32 },
    Interval { from: f64, to: f64 },
}

impl<'de> Deserialize<'de> for Axis {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Axis, D::Error> {
        d.deserialize_any(AxisVisitor { key: "axis".into() })
    }
}

impl Axis {
    /// Number of values, known before any is computed.
    pub fn len(&self) -> u64 {
        match self {
            Axis::List(v) => v.len() as u64,
            Axis::Range { steps, .. } => *steps as u64,
            // Sampled: the count is the study's `samples`.
            Axis::Interval { .. } => 0,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn values(&self) -> Vec<f64> {
        match self {
            Axis::List(v) => v.clone(),
            Axis::Range { from, to, steps } => match steps {
                0 => vec![],
                1 => vec![*from],
                n => (0..*n)
                    .map(|i| from + (to - from) * i as f64 / (*n - 1) as f64)
                    .collect(),
            },
            Axis::Interval { .. } => vec![],
        }
    }

    /// Check the axis; call only once its length is known to be within [`MAX_INSTANCES`].
    /// `distinct` refuses a value given twice (an axis of a grid); a column of
    /// `sampling = "points"` may repeat values, since only its points must differ.
    pub(crate) fn validate(
        &self,
        key: &str,
        allowed: &str,
        ok: fn(f64) -> bool,
        distinct: bool,
    ) -> Result<(), StudyError> {
        if let Axis::Interval { .. } = self {
            return Err(StudyError::at(
                format!("axes.{key}"),
                "an axis range needs `from`, `to` and `steps`; missing `steps`",
            ));
        }
        if let Axis::Range { from, to, steps } = self {
            if *steps == 0 {
                return Err(StudyError::at(
                    format!("axes.{key}.steps"),
                    "must be at least 1",
                ));
            }
            if !(from.is_finite() && to.is_finite()) {
                return Err(StudyError::at(
                    format!("axes.{key}"),
                    "`from` and `to` must be finite",
                ));
            }
            if *steps == 1 && from != to {
                return Err(StudyError::at(
                    format!("axes.{key}"),
                    format!("steps = 1 gives the single value `from` = {from}, so `to` = {to} would be ignored; use steps >= 2 for a range, or to = from (or a list [{from}]) for one value"),
                ));
            }
        }
        let v = self.values();
        if v.is_empty() {
            return Err(StudyError::at(
                format!("axes.{key}"),
                "the axis is empty; give at least one value or leave the axis out to use the default",
            ));
        }
        if let Some(bad) = v.iter().find(|x| !x.is_finite() || !ok(**x)) {
            return Err(StudyError::at(
                format!("axes.{key}"),
                format!("every value must be {allowed}, got {bad}"),
            ));
        }
        // Identical values would run identical instances (same φ0) that points.csv then counts
        // as replicas, shrinking the standard error with no new information.
        if !distinct {
            return Ok(());
        }
        let mut sorted = v.clone();
        sorted.sort_by(f64::total_cmp);
        let mut i = 0;
        while i < sorted.len() {
            let mut j = i + 1;
            while j < sorted.len() && sorted[j] == sorted[i] {
                j += 1;
            }
            if j - i > 1 {
                let how = match self {
                    Axis::Range { steps, .. } => {
                        format!(" (from = to with steps = {steps}, or a range too fine to tell its values apart)")
                    }
                    Axis::List(_) | Axis::Interval { .. } => String::new(),
                };
                return Err(StudyError::at(
                    format!("axes.{key}"),
                    format!(
                        "the value {} appears {} times{how}; every value of an axis must be distinct (identical instances would be counted as replicas); remove the duplicates, and use `replicas` for repeated runs",
                        if sorted[i] == 0.0 { 0.0 } else { sorted[i] },
                        j - i
                    ),
                ));
            }
            i = j;
        }
        Ok(())
    }
}

/// Reads one axis, naming it (`key`) in every message.
struct AxisVisitor {
    key: String,
}

impl<'de> serde::de::DeserializeSeed<'de> for AxisVisitor {
    type Value = Axis;

    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Axis, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for AxisVisitor {
    type Value = Axis;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "`axes.{}`: an axis must be a list of numbers or {{ from = …, to = …, steps = … }}",
            self.key
        )
    }

    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Axis, A::Error> {
        // Grow as the file's own values arrive: the size is bounded by the file.
        let mut v = Vec::new();
        while let Some(x) = seq.next_element::<f64>()? {
            v.push(x);
        }
        Ok(Axis::List(v))
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Axis, A::Error> {
        use serde::de::Error;
        let key = &self.key;
        let (mut from, mut to, mut steps) = (None, None, None);
        while let Some(k) = map.next_key::<String>()? {
            match k.as_str() {
                "from" => from = Some(map.next_value::<f64>()?),
                "to" => to = Some(map.next_value::<f64>()?),
                "steps" => steps = Some(map.next_value::<u32>()?),
                other => {
                    let hint = match other {
                        "step" | "n" | "num" | "count" | "points" | "number" | "len" => {
                            "; did you mean `steps` (the number of values, both ends included)?"
                        }
                        "start" | "min" | "begin" | "lo" | "low" => "; did you mean `from`?",
                        "stop" | "end" | "max" | "hi" | "high" | "until" => "; did you mean `to`?",
                        _ => "",
                    };
                    return Err(A::Error::custom(format!(
                        "`axes.{key}`: unknown key `{other}` in an axis range, which takes `from`, `to` and `steps` only{hint}"
                    )));
                }
            }
        }
        if let (Some(from), Some(to), None) = (from, to, steps) {
            return Ok(Axis::Interval { from, to });
        }
        let missing: Vec<&str> = [
            ("from", from.is_none()),
            ("to", to.is_none()),
            ("steps", steps.is_none()),
        ]
        .iter()
        .filter(|(_, m)| *m)
        .map(|(n, _)| *n)
        .collect();
        if !missing.is_empty() {
            return Err(A::Error::custom(format!(
                "`axes.{key}`: an axis range needs `from`, `to` and `steps`; missing `{}`",
                missing.join("`, `")
            )));
        }
        Ok(Axis::Range {
            from: from.unwrap(),
            to: to.unwrap(),
            steps: steps.unwrap(),
        })
    }
}

/// The tables of the parameter set: an axis key that starts with one may be written as a dotted
/// TOML key (`eliminators.k_f2 = […]`, a nested table) or quoted (`"eliminators.k_f2" = […]`).
const PARAM_TABLES: [&str; 6] = [
    "body",
    "vibrator",
    "eliminators",
    "motor",
    "vibration",
    "feed",
];

/// The `[axes]` table: the operating axes by name, every other key a design axis (a numeric
/// parameter by its dotted key, docs/PARAMETERS.md). `feed.mass` and `vibrator.eccentricity` are
/// the operating axes `feed_mass` and `eccentricity` under their parameter names.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Axes {
    /// ω_ss (rad/s).
    pub omega: Option<Axis>,
    /// Feed mass (kg).
    pub feed_mass: Option<Axis>,
    /// Vibrator eccentricity (m).
    pub eccentricity: Option<Axis>,
    /// Design axes, in the file's order.
    pub design: Vec<(String, Axis)>,
}

impl Axes {
    fn put(&mut self, key: String, axis: Axis) -> Result<(), StudyError> {
        let slot = match key.as_str() {
            "omega" => &mut self.omega,
            "feed_mass" | "feed.mass" => &mut self.feed_mass,
            "eccentricity" | "vibrator.eccentricity" => &mut self.eccentricity,
            _ => {
                if self.design.iter().any(|(k, _)| *k == key) {
                    return Err(StudyError::at(
                        format!("axes.{key}"),
                        "the axis is given twice",
                    ));
                }
                self.design.push((key, axis));
                return Ok(());
            }
        };
        if slot.is_some() {
            return Err(StudyError::at(
                format!("axes.{key}"),
                "the axis is given twice (`feed.mass` is `feed_mass`, `vibrator.eccentricity` is `eccentricity`)",
            ));
        }
        *slot = Some(axis);
        Ok(())
    }
}

impl Serialize for Axes {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(None)?;
        for (k, a) in [
            ("omega", &self.omega),
            ("feed_mass", &self.feed_mass),
            ("eccentricity", &self.eccentricity),
        ] {
            if let Some(a) = a {
                m.serialize_entry(k, a)?;
            }
        }
        for (k, a) in &self.design {
            m.serialize_entry(k, a)?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for Axes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Axes, D::Error> {
        d.deserialize_map(AxesVisitor { prefix: None })
    }
}

/// Reads `[axes]`, or one parameter table nested in it (`prefix`).
struct AxesVisitor {
    prefix: Option<String>,
}

impl<'de> serde::de::DeserializeSeed<'de> for AxesVisitor {
    type Value = Axes;

    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Axes, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> serde::de::Visitor<'de> for AxesVisitor {
    type Value = Axes;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match &self.prefix {
            None => write!(f, "`axes`: a table of axes"),
            Some(p) => write!(f, "`axes.{p}`: a table of axes"),
        }
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Axes, A::Error> {
        use serde::de::Error;
        let mut axes = Axes::default();
        while let Some(k) = map.next_key::<String>()? {
            let key = match &self.prefix {
                Some(p) => format!("{p}.{k}"),
                None => k.clone(),
            };
            if self.prefix.is_none() && PARAM_TABLES.contains(&k.as_str()) {
                let inner = map.next_value_seed(AxesVisitor { prefix: Some(key) })?;
                for (k, a) in inner.into_pairs() {
                    axes.put(k, a).map_err(A::Error::custom)?;
                }
                continue;
            }
            let axis = map.next_value_seed(AxisVisitor { key: key.clone() })?;
            axes.put(key, axis).map_err(A::Error::custom)?;
        }
        Ok(axes)
    }
}

impl Axes {
    /// Every axis with the key it was read under (the operating axes by their own names).
    fn into_pairs(self) -> Vec<(String, Axis)> {
        let mut out = Vec::new();
        for (k, a) in [
            ("feed.mass", self.feed_mass),
            ("vibrator.eccentricity", self.eccentricity),
        ] {
            if let Some(a) = a {
                out.push((k.to_string(), a));
            }
        }
        out.extend(self.design);
        out
    }
}
