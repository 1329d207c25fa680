//! What became of one instance (or one operating point): `ok`, `unsettled` or `diverged` — the
//! `status` column of results.csv and points.csv and the keys of the manifest's `status_counts`.
//! The one place that turns [`Stats`] into a status, so no caller compares strings.

use crate::engine::Stats;
use serde::{Deserialize, Serialize};

/// An instance's outcome. Serialised (CSV, JSON) as its lower-case [`Status::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
/// Variants in the order of their names, so that `Ord` sorts as the manifest's `status_counts`.
pub enum Status {
    /// Left the runaway bounds or produced a non-finite state; its statistics mean nothing.
    Diverged,
    /// Settled and averaged.
    Ok,
    /// Averaged, but the two halves of the window disagree (`settled = false`).
    Unsettled,
}

impl Status {
    /// Every status, in the order of their names.
    pub const ALL: [Status; 3] = [Status::Diverged, Status::Ok, Status::Unsettled];

    /// The status of a run (or of replicas combined): divergence first, then settling.
    pub fn of(s: &Stats) -> Status {
        if s.diverged {
            Status::Diverged
        } else if !s.settled {
            Status::Unsettled
        } else {
            Status::Ok
        }
    }

    /// The name written in results.csv, points.csv and the manifest.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Unsettled => "unsettled",
            Status::Diverged => "diverged",
        }
    }
}

impl std::fmt::Display for Status {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// So that `row.status == "ok"` still reads naturally in tests and scripts.
impl PartialEq<&str> for Status {
    fn eq(&self, other: &&str) -> bool {
        self.name() == *other
    }
}

impl PartialEq<str> for Status {
    fn eq(&self, other: &str) -> bool {
        self.name() == other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divergence_wins_over_settling_and_names_round_trip_through_csv() {
        let mut s = Stats::diverged();
        s.settled = true;
        assert_eq!(Status::of(&s), Status::Diverged);
        s.diverged = false;
        assert_eq!(Status::of(&s), Status::Ok);
        s.settled = false;
        assert_eq!(Status::of(&s), Status::Unsettled);
        let mut w = csv::Writer::from_writer(Vec::new());
        for st in Status::ALL {
            w.serialize((st,)).unwrap();
        }
        let text = String::from_utf8(w.into_inner().unwrap()).unwrap();
        assert_eq!(text, "diverged\nok\nunsettled\n");
        let back: Vec<(Status,)> = csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(text.as_bytes())
            .deserialize()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(back.iter().map(|b| b.0).collect::<Vec<_>>(), Status::ALL);
        let mut sorted = Status::ALL;
        sorted.sort();
        assert!(
            sorted.windows(2).all(|w| w[0].name() < w[1].name()),
            "Ord follows the names"
        );
    }
}
