//! The feed-forward controller: its first-order filter, dead zone and rate limit, a mass step
//! followed at the rate limit onto the law, noise held by the dead zone, and setpoints the law
//! lacks refused when it is built.

use crate::control_common;

use approx::{abs_diff_eq, assert_abs_diff_eq};
use control_common::synthetic_law;
use vibromap::control::controller::{
    dead_zone, rate_limit, ControllerConfig, ControllerError, FeedForwardController,
    FirstOrderFilter, MassSource,
};
use vibromap::control::law::{Direction, FitMethod, LawError};

#[test]
fn filter_dead_zone_and_rate_limit_do_what_they_say() {
    let mut f = FirstOrderFilter::new(0.1, 0.0);
    for _ in 0..100 {
        f.update(1.0, 1e-3);
    }
    assert!(
        abs_diff_eq!(f.value, 1.0 - (-1.0f64).exp(), epsilon = 1e-12),
        "after one τ: {}",
        f.value
    );
    assert_eq!(
        FirstOrderFilter::new(0.0, 5.0).update(2.0, 1e-3),
        2.0,
        "τ = 0 passes the input"
    );
    assert_eq!(dead_zone(10.0, 10.4, 0.5), 10.0);
    assert_eq!(dead_zone(10.0, 10.6, 0.5), 10.6);
    assert_eq!(dead_zone(10.0, 9.4, 0.5), 9.4);
    assert_eq!(rate_limit(133.0, 140.0, 0.01), 133.01);
    assert_eq!(rate_limit(133.0, 132.995, 0.01), 132.995);
}

fn config(noise: f64, dead: f64) -> ControllerConfig {
    ControllerConfig {
        law: "unused".into(),
        method: FitMethod::Pchip,
        velocity: 0.1,
        direction: Direction::Right,
        setpoint_changes: vec![],
        mass_filter_tau: 0.1,
        dead_zone: dead,
        rate_limit: 10.0,
        period: 1e-3,
        mass_source: MassSource::Measured,
        measurement_noise: noise,
        force_filter_tau: 0.5,
    }
}

#[test]
fn the_controller_follows_a_mass_step_at_the_rate_limit() {
    let law = synthetic_law();
    let mut c = FeedForwardController::new(config(0.0, 0.5), law.clone(), 10.0, 9.81).unwrap();
    assert_eq!(c.out.omega_cmd, 133.2, "starts on the law");
    let mut prev = c.out.omega_cmd;
    let mut t = 0.0;
    let mut max_step: f64 = 0.0;
    for _ in 0..2000 {
        let w = c.sample(t, 50.0);
        max_step = max_step.max((w - prev).abs());
        prev = w;
        t += 1e-3;
    }
    assert!(
        max_step <= 10.0 * 1e-3 + 1e-12,
        "rate limit broken: {max_step}"
    );
    // The dead zone leaves the law's input up to its width short of the filtered mass.
    assert!(
        c.out.mass_used <= 50.0 && c.out.mass_used >= 49.5,
        "{}",
        c.out.mass_used
    );
    assert_eq!(
        prev,
        law.omega(Direction::Right, 0.1, c.out.mass_used, FitMethod::Pchip)
            .unwrap(),
        "ends on the law"
    );
    assert!(abs_diff_eq!(prev, 131.7, epsilon = 0.03), "{prev}");
    assert_abs_diff_eq!(c.out.mass_filtered, 50.0, epsilon = 1e-6);
}

#[test]
fn the_dead_zone_stops_noise_from_moving_the_command() {
    let law = synthetic_law();
    let run = |dead: f64| {
        let mut c = FeedForwardController::new(config(0.3, dead), law.clone(), 30.0, 9.81).unwrap();
        let mut moves = 0;
        let mut prev = c.out.omega_cmd;
        for i in 0..3000 {
            let w = c.sample(i as f64 * 1e-3, 30.0);
            if w != prev {
                moves += 1;
            }
            prev = w;
        }
        moves
    };
    assert_eq!(run(0.5), 0, "noise inside the dead zone must not move ω_ss");
    assert!(run(0.0) > 100, "without a dead zone the noise moves ω_ss");
}

#[test]
fn a_setpoint_the_law_lacks_is_refused_when_the_controller_is_built() {
    let mut cfg = config(0.0, 0.5);
    cfg.velocity = 0.5;
    let e = FeedForwardController::new(cfg, synthetic_law(), 10.0, 9.81).unwrap_err();
    assert!(
        matches!(
            e,
            ControllerError::Setpoint(LawError::OutsideSpeeds { speed, .. }) if speed == 0.5
        ),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("`controller.velocity`/`direction`: "),
        "{e}"
    );
}
