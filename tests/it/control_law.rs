//! The control law file: interpolation between speeds, masses held at the table's ends, other
//! speeds refused, both fit methods, the TOML round trip and unknown keys refused.

use crate::control_common;

use approx::assert_abs_diff_eq;
use control_common::synthetic_law;
use vibromap::control::law::{ControlLaw, Direction, FitMethod, LawError};

#[test]
fn the_law_interpolates_between_speeds_clamps_masses_and_refuses_other_speeds() {
    let law = synthetic_law();
    assert_eq!(
        law.omega(Direction::Right, 0.1, 30.0, FitMethod::Pchip)
            .unwrap(),
        132.6
    );
    assert_abs_diff_eq!(
        law.omega(Direction::Right, 0.15, 30.0, FitMethod::Pchip)
            .unwrap(),
        132.1,
        epsilon = 1e-12
    );
    assert_eq!(
        law.omega(Direction::Right, 0.1, 80.0, FitMethod::Pchip)
            .unwrap(),
        131.7,
        "held at the last table mass"
    );
    let lin = law
        .omega(Direction::Left, 0.1, 10.0, FitMethod::Linear)
        .unwrap();
    assert_abs_diff_eq!(lin, law.file.curves[2].linear.eval(10.0), epsilon = 1e-12);
    let e = law
        .omega(Direction::Left, 0.3, 10.0, FitMethod::Pchip)
        .unwrap_err();
    assert!(
        matches!(e, LawError::OutsideSpeeds { speed, .. } if speed == 0.3),
        "{e:?}"
    );
    assert!(e.to_string().contains("0.3 m/s is outside them"), "{e}");
    // The file round-trips.
    let again = ControlLaw::from_toml_str(&law.to_toml_string()).unwrap();
    assert_eq!(again.file, law.file);
    let e = ControlLaw::from_toml_str(
        &law.to_toml_string()
            .replace("format = 1", "format = 1\nextra = 2"),
    )
    .unwrap_err();
    assert!(
        matches!(&e, LawError::Toml(m) if m.contains("extra")),
        "{e:?}"
    );
}
