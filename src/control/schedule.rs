//! Time-varying inputs of a scenario: a value that starts at `initial` and changes at given
//! times, either as a step (`over = 0`) or as a linear ramp over `over` seconds. Used for the
//! ω_ss command of open-loop scenarios, the feed mass (steps only) and the reference velocity the
//! summary compares against.

use serde::{Deserialize, Serialize};

/// Why a schedule is refused; `key` is the dotted key of the value or change at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    #[error("`{key}`: must be {allowed}, got {value}")]
    Value {
        key: String,
        allowed: String,
        value: f64,
    },
    #[error("`{key}.at`: must be a time >= 0 s, got {at}")]
    At { key: String, at: f64 },
    #[error("`{key}.over`: must be a duration >= 0 s, got {over}")]
    Over { key: String, over: f64 },
    #[error("`{key}.over`: {schedule} changes are steps only, got a ramp of {over} s")]
    Ramp {
        key: String,
        schedule: String,
        over: f64,
    },
    #[error("`{key}.at`: changes must be in time order and must not overlap; this one starts at {at} s, before the previous one ends at {previous_end} s")]
    Order {
        key: String,
        at: f64,
        previous_end: f64,
    },
}

/// One change: from whatever the value is at `at`, go to `to`, linearly over `over` seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Change {
    /// Start of the change (s).
    pub at: f64,
    /// Value at the end of the change.
    pub to: f64,
    /// Duration of the ramp (s); 0 is a step.
    #[serde(default)]
    pub over: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    pub initial: f64,
    #[serde(default)]
    pub changes: Vec<Change>,
}

impl Schedule {
    pub fn constant(v: f64) -> Self {
        Self {
            initial: v,
            changes: vec![],
        }
    }

    /// Check the schedule under the scenario key `key`: finite values that satisfy `ok`
    /// (described by `allowed`), changes in time order without overlap, and no ramps when
    /// `steps_only` (a feed mass cannot be poured in gradually by this model).
    pub fn validate(
        &self,
        key: &str,
        allowed: &str,
        ok: fn(f64) -> bool,
        steps_only: bool,
    ) -> Result<(), ScheduleError> {
        let bad_value = |k: String, v: f64| -> Result<(), ScheduleError> {
            if !v.is_finite() || !ok(v) {
                Err(ScheduleError::Value {
                    key: k,
                    allowed: allowed.to_string(),
                    value: v,
                })
            } else {
                Ok(())
            }
        };
        bad_value(format!("{key}.initial"), self.initial)?;
        let mut free_from = f64::NEG_INFINITY;
        for (i, c) in self.changes.iter().enumerate() {
            let k = format!("{key}.changes[{i}]");
            bad_value(format!("{k}.to"), c.to)?;
            if !(c.at.is_finite() && c.at >= 0.0) {
                return Err(ScheduleError::At { key: k, at: c.at });
            }
            if !(c.over.is_finite() && c.over >= 0.0) {
                return Err(ScheduleError::Over {
                    key: k,
                    over: c.over,
                });
            }
            if steps_only && c.over != 0.0 {
                return Err(ScheduleError::Ramp {
                    key: k,
                    schedule: key.to_string(),
                    over: c.over,
                });
            }
            if c.at < free_from {
                return Err(ScheduleError::Order {
                    key: k,
                    at: c.at,
                    previous_end: free_from,
                });
            }
            free_from = c.at + c.over;
        }
        Ok(())
    }

    /// Value at time `t`. A step at `at` takes effect at t = at (right-continuous).
    pub fn value(&self, t: f64) -> f64 {
        let mut v = self.initial;
        for c in &self.changes {
            if t < c.at {
                break;
            }
            if c.over > 0.0 && t < c.at + c.over {
                return v + (c.to - v) * (t - c.at) / c.over;
            }
            v = c.to;
        }
        v
    }

    pub fn min(&self) -> f64 {
        self.changes
            .iter()
            .map(|c| c.to)
            .fold(self.initial, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> Schedule {
        Schedule {
            initial: 133.1,
            changes: vec![
                Change {
                    at: 4.0,
                    to: 138.04,
                    over: 1.0,
                },
                Change {
                    at: 7.0,
                    to: 130.0,
                    over: 0.0,
                },
            ],
        }
    }

    #[test]
    fn steps_and_ramps_are_piecewise_linear() {
        let s = ramp();
        assert_eq!(s.value(0.0), 133.1);
        assert_eq!(s.value(3.999), 133.1);
        assert_eq!(s.value(4.0), 133.1);
        assert!((s.value(4.5) - 0.5 * (133.1 + 138.04)).abs() < 1e-12);
        assert_eq!(s.value(5.0), 138.04);
        assert_eq!(s.value(6.9), 138.04);
        assert_eq!(s.value(7.0), 130.0);
    }

    #[test]
    fn overlapping_or_ramped_mass_changes_are_rejected() {
        let mut s = ramp();
        s.changes[1].at = 4.5;
        let e = s.validate("omega", "> 0", |v| v > 0.0, false).unwrap_err();
        assert!(
            matches!(&e, ScheduleError::Order { key, at, previous_end }
                if key == "omega.changes[1]" && *at == 4.5 && *previous_end == 5.0),
            "{e:?}"
        );
        assert!(e.to_string().starts_with("`omega.changes[1].at`: "), "{e}");
        let e = ramp()
            .validate("feed_mass", ">= 0", |v| v >= 0.0, true)
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("`feed_mass.changes[0].over`: feed_mass changes are steps only"),
            "{e}"
        );
    }
}
