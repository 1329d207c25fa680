//! Every numeric parameter by its dotted key (`eliminators.k_f2`, `feed.friction`, …): the names a
//! study's design axes use. One table, [`NUMERIC_KEYS`], in the order of docs/PARAMETERS.md; a
//! test holds it to the parameter set (each key reads back what it sets, and serialising
//! `Params` names no other numeric key).

use super::params::Params;

/// How a numeric parameter may vary across the instances of one study.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind {
    /// A real number: any value the parameter's validation allows.
    Real,
    /// A whole number that sets the feed's shape (columns × layers): the GPU runs one shape per
    /// batch, so a study may vary it on the CPU only.
    Shape,
}

/// Every numeric parameter, by dotted key, with its kind.
pub const NUMERIC_KEYS: [(&str, KeyKind); 36] = {
    use KeyKind::{Real, Shape};
    [
        ("body.mass", Real),
        ("body.inertia", Real),
        ("body.support_left", Real),
        ("body.support_right", Real),
        ("body.trough_height", Real),
        ("body.hitch_height", Real),
        ("body.k_x", Real),
        ("body.k_y", Real),
        ("body.b_x", Real),
        ("body.b_y", Real),
        ("vibrator.mass", Real),
        ("vibrator.inertia", Real),
        ("vibrator.eccentricity", Real),
        ("eliminators.m1", Real),
        ("eliminators.m2", Real),
        ("eliminators.k_f1", Real),
        ("eliminators.k_f2", Real),
        ("eliminators.b_f1", Real),
        ("eliminators.b_f2", Real),
        ("eliminators.beta1_deg", Real),
        ("eliminators.beta2_deg", Real),
        ("motor.breakover_torque", Real),
        ("motor.breakover_slip", Real),
        ("vibration.amplitude", Real),
        ("vibration.angle_deg", Real),
        ("vibration.amplitude_normal", Real),
        ("vibration.phase_deg", Real),
        ("feed.mass", Real),
        ("feed.columns", Shape),
        ("feed.layers", Shape),
        ("feed.column_spacing", Real),
        ("feed.stiffness", Real),
        ("feed.exponent", Real),
        ("feed.restitution", Real),
        ("feed.friction", Real),
        ("gravity", Real),
    ]
};

/// The parameters that are not numbers, so that an axis on one is refused with the reason rather
/// than as an unknown key.
const NOT_NUMERIC: [(&str, &str); 2] = [
    (
        "feed.contact",
        "the contact law is a choice, not a number; run one study per law",
    ),
    (
        "motor.drive",
        "the drive is a choice, not a number; run one study per drive",
    ),
];

/// What a dotted key names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyLookup {
    Numeric(KeyKind),
    /// A parameter that exists but is not a number, with the reason.
    NotNumeric(&'static str),
    Unknown,
}

/// Look a dotted key up.
pub fn lookup(key: &str) -> KeyLookup {
    if let Some((_, why)) = NOT_NUMERIC.iter().find(|(k, _)| *k == key) {
        return KeyLookup::NotNumeric(why);
    }
    match NUMERIC_KEYS.iter().find(|(k, _)| *k == key) {
        Some((_, kind)) => KeyLookup::Numeric(*kind),
        None => KeyLookup::Unknown,
    }
}

/// The numeric keys nearest to `key` (same last segment, or same table), for "did you mean".
pub fn suggestions(key: &str) -> Vec<&'static str> {
    let last = key.rsplit('.').next().unwrap_or(key);
    let numeric = || NUMERIC_KEYS.iter().map(|(k, _)| *k);
    let same_leaf: Vec<&str> = numeric()
        .filter(|k| k.rsplit('.').next() == Some(last))
        .collect();
    if !same_leaf.is_empty() {
        return same_leaf;
    }
    let nearest = numeric()
        .map(|k| edit_distance(k, key))
        .min()
        .unwrap_or(usize::MAX);
    if nearest <= 2 {
        return numeric()
            .filter(|k| edit_distance(k, key) == nearest)
            .collect();
    }
    let table = key.split('.').next().unwrap_or("");
    numeric()
        .filter(|k| k.contains('.') && k.split('.').next() == Some(table))
        .collect()
}

/// Levenshtein distance (insertions, deletions, substitutions), for typos in keys.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (above + 1)
                .min(row[j] + 1)
                .min(diagonal + usize::from(ca != *cb));
            diagonal = above;
        }
    }
    row[b.len()]
}

impl Params {
    /// The value of a numeric parameter (`None` for a key that is not one).
    pub fn numeric(&self, key: &str) -> Option<f64> {
        let mut copy = self.clone();
        copy.numeric_mut(key).map(|slot| slot.get())
    }

    /// Set a numeric parameter. Shape keys take whole numbers (the caller has checked that the
    /// value is one, ≥ 1); `None` for a key that is not numeric.
    pub fn set_numeric(&mut self, key: &str, value: f64) -> Option<()> {
        self.numeric_mut(key).map(|mut slot| slot.set(value))
    }

    fn numeric_mut(&mut self, key: &str) -> Option<Slot<'_>> {
        let (b, v, e, m, f, vib) = (
            &mut self.body,
            &mut self.vibrator,
            &mut self.eliminators,
            &mut self.motor,
            &mut self.feed,
            &mut self.vibration,
        );
        Some(match key {
            "body.mass" => Slot::Real(&mut b.mass),
            "body.inertia" => Slot::Real(&mut b.inertia),
            "body.support_left" => Slot::Real(&mut b.support_left),
            "body.support_right" => Slot::Real(&mut b.support_right),
            "body.trough_height" => Slot::Real(&mut b.trough_height),
            "body.hitch_height" => Slot::Real(&mut b.hitch_height),
            "body.k_x" => Slot::Real(&mut b.k_x),
            "body.k_y" => Slot::Real(&mut b.k_y),
            "body.b_x" => Slot::Real(&mut b.b_x),
            "body.b_y" => Slot::Real(&mut b.b_y),
            "vibrator.mass" => Slot::Real(&mut v.mass),
            "vibrator.inertia" => Slot::Real(&mut v.inertia),
            "vibrator.eccentricity" => Slot::Real(&mut v.eccentricity),
            "eliminators.m1" => Slot::Real(&mut e.m1),
            "eliminators.m2" => Slot::Real(&mut e.m2),
            "eliminators.k_f1" => Slot::Real(&mut e.k_f1),
            "eliminators.k_f2" => Slot::Real(&mut e.k_f2),
            "eliminators.b_f1" => Slot::Real(&mut e.b_f1),
            "eliminators.b_f2" => Slot::Real(&mut e.b_f2),
            "eliminators.beta1_deg" => Slot::Real(&mut e.beta1_deg),
            "eliminators.beta2_deg" => Slot::Real(&mut e.beta2_deg),
            "motor.breakover_torque" => Slot::Real(&mut m.breakover_torque),
            "motor.breakover_slip" => Slot::Real(&mut m.breakover_slip),
            "vibration.amplitude" => Slot::Real(&mut vib.amplitude),
            "vibration.angle_deg" => Slot::Real(&mut vib.angle_deg),
            "vibration.amplitude_normal" => Slot::Real(&mut vib.amplitude_normal),
            "vibration.phase_deg" => Slot::Real(&mut vib.phase_deg),
            "feed.mass" => Slot::Real(&mut f.mass),
            "feed.columns" => Slot::Whole(&mut f.columns),
            "feed.layers" => Slot::Whole(&mut f.layers),
            "feed.column_spacing" => Slot::Real(&mut f.column_spacing),
            "feed.stiffness" => Slot::Real(&mut f.stiffness),
            "feed.exponent" => Slot::Real(&mut f.exponent),
            "feed.restitution" => Slot::Real(&mut f.restitution),
            "feed.friction" => Slot::Real(&mut f.friction),
            "gravity" => Slot::Real(&mut self.gravity),
            _ => return None,
        })
    }
}

enum Slot<'a> {
    Real(&'a mut f64),
    Whole(&'a mut u32),
}

impl Slot<'_> {
    fn get(&self) -> f64 {
        match self {
            Slot::Real(x) => **x,
            Slot::Whole(n) => **n as f64,
        }
    }

    fn set(&mut self, value: f64) {
        match self {
            Slot::Real(x) => **x = value,
            Slot::Whole(n) => **n = value as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every numeric leaf of the serialised parameter set, by dotted key.
    fn serialised_numeric_keys(p: &Params) -> Vec<String> {
        fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
            match v {
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        let key = if prefix.is_empty() {
                            k.clone()
                        } else {
                            format!("{prefix}.{k}")
                        };
                        walk(&key, v, out);
                    }
                }
                toml::Value::Float(_) | toml::Value::Integer(_) => out.push(prefix.into()),
                _ => {}
            }
        }
        let mut out = Vec::new();
        walk("", &toml::Value::try_from(p).unwrap(), &mut out);
        out.sort();
        out
    }

    #[test]
    fn the_key_table_names_exactly_the_numeric_parameters() {
        let mut table: Vec<String> = NUMERIC_KEYS.iter().map(|(k, _)| k.to_string()).collect();
        table.sort();
        assert_eq!(table, serialised_numeric_keys(&Params::default()));
    }

    #[test]
    fn each_key_sets_the_parameter_it_names() {
        for (key, kind) in NUMERIC_KEYS {
            assert_eq!(lookup(key), KeyLookup::Numeric(kind), "{key}");
            let mut p = Params::default();
            let new = match kind {
                KeyKind::Shape => p.numeric(key).unwrap() + 2.0,
                KeyKind::Real => p.numeric(key).unwrap() * 1.5 + 0.25,
            };
            p.set_numeric(key, new).unwrap();
            assert_eq!(p.numeric(key), Some(new), "{key}");
            // Through serde: the value sits at the place in the file the key names.
            let mut v = toml::Value::try_from(&p).unwrap();
            for part in key.split('.') {
                v = v.get(part).unwrap().clone();
            }
            let read = v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap();
            assert_eq!(read, new, "{key}");
            // And nothing else moved.
            let mut back = p.clone();
            back.set_numeric(key, Params::default().numeric(key).unwrap());
            assert_eq!(back, Params::default(), "{key}");
        }
    }

    #[test]
    fn lookups_tell_numbers_choices_and_unknown_keys_apart() {
        assert_eq!(
            lookup("eliminators.k_f2"),
            KeyLookup::Numeric(KeyKind::Real)
        );
        assert_eq!(lookup("feed.layers"), KeyLookup::Numeric(KeyKind::Shape));
        assert!(matches!(lookup("feed.contact"), KeyLookup::NotNumeric(_)));
        assert!(Params::default().numeric("feed.contact").is_none());
        assert_eq!(lookup("eliminators.kf2"), KeyLookup::Unknown);
        assert_eq!(suggestions("elim.k_f2"), vec!["eliminators.k_f2"]);
        assert_eq!(suggestions("eliminators.kf2"), vec!["eliminators.k_f2"]);
        assert_eq!(suggestions("feed.frction"), vec!["feed.friction"]);
        assert!(suggestions("feed.nothing_like_it").contains(&"feed.stiffness"));
    }
}
