//! The synthetic control law shared by the law-file and controller tests.

use vibromap::control::law::{ControlLaw, ControlLawFile, Direction, LawCurve, LAW_FORMAT};
use vibromap::control::regression::LinearFit;

/// Two speeds to the right (0.1, 0.2 m/s) and one to the left, on three feed masses.
pub fn synthetic_law() -> ControlLaw {
    let curve = |v: f64, w: [f64; 3]| LawCurve {
        direction: Direction::of_velocity(v),
        velocity: v,
        feed_mass: vec![10.0, 30.0, 50.0],
        omega: w.to_vec(),
        omega_uncertainty: vec![0.01; 3],
        linear: LinearFit::fit(&[10.0, 30.0, 50.0], &w).unwrap(),
    };
    ControlLaw::new(ControlLawFile {
        format: LAW_FORMAT,
        source: "synthetic".into(),
        eccentricity: 0.086,
        contact: "spring-dashpot".into(),
        dt: 1e-5,
        outside_table: "held".into(),
        curves: vec![
            curve(0.1, [133.2, 132.6, 131.7]),
            curve(0.2, [132.2, 131.6, 130.7]),
            curve(-0.1, [138.0, 138.1, 138.3]),
        ],
    })
    .unwrap()
}
