//! The point-mass theory of vibratory conveying (Sloot & Kruyt 1996, Powder Technology 87;
//! Gaberson 1972), integrated event by event. It is written independently of vibromap's
//! layered feed: nothing here uses `vibromap::model`.
//!
//! A point mass on a horizontal trough surface whose displacement is
//! x_t = xs sin ωt + xc cos ωt, y_t = ys sin ωt + yc cos ωt. Phases:
//! * **stick**: moves with the trough while |ẍ_t| ≤ μ (g + ÿ_t);
//! * **slide** with sign s of the relative velocity u = ẋ − ẋ_t: u̇ = −ẍ_t − μ s (g + ÿ_t),
//!   integrated in closed form;
//! * **flight** once the normal force m (g + ÿ_t) would become negative: a parabola;
//! * **landing**: plastic impact (the relative normal velocity w < 0 is destroyed, normal impulse
//!   P = −m w) with the friction impulse μP acting against the relative tangential velocity, which
//!   it stops if it can.
//!
//! Events are found by scanning at a fine step and refining each sign change by bisection to
//! round-off; every phase between events is exact.
//!
//! It is the reference of tests/conveying.rs and the point-mass curve of
//! `vibromap conveying-chart`.

/// One trough motion and the friction coefficient.
#[derive(Debug, Clone, Copy)]
pub struct Trough {
    /// [xs, xc, ys, yc] (m).
    pub coefficients: [f64; 4],
    pub omega: f64,
    pub friction: f64,
    pub gravity: f64,
}

/// Straight-line vibration of amplitude `a` at `beta_deg` from the surface: x = A cos β sin ωt,
/// y = A sin β sin ωt.
pub fn linear(a: f64, beta_deg: f64, omega: f64, friction: f64, gravity: f64) -> Trough {
    let b = beta_deg.to_radians();
    Trough {
        coefficients: [a * b.cos(), 0.0, a * b.sin(), 0.0],
        omega,
        friction,
        gravity,
    }
}

/// The amplitude of a linear vibration at `beta_deg` with throw number Γ = A ω² sin β / g.
pub fn amplitude_for_throw(gamma: f64, beta_deg: f64, omega: f64, gravity: f64) -> f64 {
    gamma * gravity / (omega * omega * beta_deg.to_radians().sin())
}

impl Trough {
    fn harmonic(&self, s: f64, c: f64, t: f64) -> [f64; 3] {
        let (sn, cs) = (self.omega * t).sin_cos();
        let w = self.omega;
        [
            s * sn + c * cs,
            w * (s * cs - c * sn),
            -w * w * (s * sn + c * cs),
        ]
    }
    /// x_t, ẋ_t, ẍ_t.
    pub fn x(&self, t: f64) -> [f64; 3] {
        self.harmonic(self.coefficients[0], self.coefficients[1], t)
    }
    /// y_t, ẏ_t, ÿ_t.
    pub fn y(&self, t: f64) -> [f64; 3] {
        self.harmonic(self.coefficients[2], self.coefficients[3], t)
    }
    /// Normal force per unit mass needed to keep the mass on the surface: g + ÿ_t.
    fn normal(&self, t: f64) -> f64 {
        self.gravity + self.y(t)[2]
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Stick,
    Slide(f64),
    Flight,
}

/// What happened over a run: the mean velocity and the fraction of time in each phase.
#[derive(Debug, Clone, Copy)]
pub struct Outcome {
    /// Mean horizontal velocity over the averaged periods (m/s).
    pub velocity: f64,
    /// The same over the first and the second half of the averaged periods (periodicity check).
    pub velocity_halves: [f64; 2],
    pub stick_fraction: f64,
    pub slide_fraction: f64,
    pub flight_fraction: f64,
}

/// The first t in (t0, t1] where `f` turns positive (f(t0) ≤ 0 assumed), by a scan at step
/// `h` and bisection; None when it stays ≤ 0.
fn first_positive(f: &dyn Fn(f64) -> f64, t0: f64, t1: f64, h: f64) -> Option<f64> {
    let mut a = t0;
    while a < t1 {
        let b = (a + h).min(t1);
        if f(b) > 0.0 {
            let (mut lo, mut hi) = (a, b);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if f(mid) > 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return Some(hi);
        }
        a = b;
    }
    None
}

/// Integrate from rest on the trough at t = 0 for `periods` periods and average the horizontal
/// velocity over the last `average` of them.
pub fn run(tr: &Trough, periods: usize, average: usize) -> Outcome {
    assert!(average >= 2 && average <= periods);
    let period = std::f64::consts::TAU / tr.omega;
    let h = period / 4000.0;
    let t_end = periods as f64 * period;
    let t_avg = (periods - average) as f64 * period;
    let t_mid = (periods - average / 2) as f64 * period;
    let mu = tr.friction;
    let g = tr.gravity;

    // State at the start of the current phase: time, relative horizontal velocity u, relative
    // horizontal displacement ∫u (x − x_t up to a constant), and for flight the absolute
    // position/velocity of the mass.
    let mut t = 0.0;
    let mut u = 0.0;
    let mut x_rel = 0.0;
    let mut phase = if tr.normal(0.0) <= 0.0 {
        Phase::Flight
    } else if tr.x(0.0)[2].abs() <= mu * tr.normal(0.0) {
        Phase::Stick
    } else {
        Phase::Slide(-tr.x(0.0)[2].signum())
    };
    let mut fly_y = [0.0; 2]; // y, ẏ of the mass at the start of a flight
    let mut fly_vx = 0.0; // absolute ẋ of the mass in flight
    let mut fly_t0 = 0.0; // start of the flight
    if phase == Phase::Flight {
        fly_y = [tr.y(0.0)[0], tr.y(0.0)[1]];
        fly_vx = tr.x(0.0)[1];
    }
    let mut marks = [f64::NAN; 3]; // x_rel at t_avg, t_mid, t_end
    let mut time_in = [0.0f64; 3];

    // x_rel over a phase from (t, u, x_rel) to time s.
    let advance = |phase: Phase, t: f64, u: f64, fly_vx: f64, s: f64| -> (f64, f64) {
        let tau = s - t;
        let (x0, x1) = (tr.x(t), tr.x(s));
        let (y0, y1) = (tr.y(t), tr.y(s));
        match phase {
            Phase::Stick => (0.0, 0.0),
            Phase::Slide(sg) => {
                let du = -(x1[1] - x0[1]) - mu * sg * (g * tau + y1[1] - y0[1]);
                let dx = u * tau
                    - (x1[0] - x0[0] - x0[1] * tau)
                    - mu * sg * (0.5 * g * tau * tau + y1[0] - y0[0] - y0[1] * tau);
                (u + du, dx)
            }
            Phase::Flight => (fly_vx - x1[1], fly_vx * tau - (x1[0] - x0[0])),
        }
    };

    let mut guard = 0usize;
    while t < t_end {
        guard += 1;
        assert!(guard < 10_000_000, "event loop does not advance");
        // The end of the current phase and what follows.
        let (end, next): (f64, Option<Phase>) = match phase {
            Phase::Stick => {
                let slip = |s: f64| tr.x(s)[2].abs() - mu * tr.normal(s);
                match first_positive(&slip, t, t_end, h) {
                    Some(s) => {
                        if tr.normal(s) <= 0.0 {
                            (s, Some(Phase::Flight))
                        } else {
                            (s, Some(Phase::Slide(-tr.x(s)[2].signum())))
                        }
                    }
                    None => (t_end, None),
                }
            }
            Phase::Slide(sg) => {
                let (t0, u0) = (t, u);
                let reverse = |s: f64| -sg * advance(Phase::Slide(sg), t0, u0, 0.0, s).0;
                let lift = |s: f64| -tr.normal(s);
                let a = first_positive(&reverse, t, t_end, h);
                let b = first_positive(&lift, t, t_end, h);
                match (a, b) {
                    (Some(a), Some(b)) if b <= a => (b, Some(Phase::Flight)),
                    (Some(a), _) => (a, Some(Phase::Stick)), // re-decided below
                    (None, Some(b)) => (b, Some(Phase::Flight)),
                    (None, None) => (t_end, None),
                }
            }
            Phase::Flight => {
                let (t0, y0, vy0) = (t, fly_y[0], fly_y[1]);
                let gap = move |s: f64| {
                    let tau = s - t0;
                    tr.y(s)[0] - (y0 + vy0 * tau - 0.5 * g * tau * tau)
                };
                // The gap opens with zero slope and curvature; start the scan a little later.
                let start = (t + 1e-9 * period).min(t_end);
                match first_positive(&gap, start, t_end, h) {
                    Some(s) => (s, Some(Phase::Stick)), // landing, re-decided below
                    None => (t_end, None),
                }
            }
        };
        // Record marks crossed inside this phase.
        for (k, &tm) in [t_avg, t_mid, t_end].iter().enumerate() {
            if marks[k].is_nan() && tm <= end {
                marks[k] = x_rel + advance(phase, t, u, fly_vx, tm).1;
            }
        }
        let idx = match phase {
            Phase::Stick => 0,
            Phase::Slide(_) => 1,
            Phase::Flight => 2,
        };
        let counted = (end.min(t_end) - t.max(t_avg)).max(0.0);
        time_in[idx] += counted;
        let (u_end, dx) = advance(phase, t, u, fly_vx, end);
        let prev = phase;
        x_rel += dx;
        t = end;
        u = u_end;
        let Some(mut nx) = next else { break };
        if prev == Phase::Flight {
            // Plastic landing: the normal impulse per mass is P/m = −w, the relative normal
            // velocity; the friction impulse μP/m acts against the relative tangential velocity.
            let vy_mass = fly_y[1] - g * (t - fly_t0);
            let w = vy_mass - tr.y(t)[1];
            let p_over_m = (-w).max(0.0);
            if u.abs() <= mu * p_over_m {
                u = 0.0;
                nx = Phase::Stick;
            } else {
                u -= u.signum() * mu * p_over_m;
                nx = Phase::Slide(u.signum());
            }
            if tr.normal(t) <= 0.0 {
                nx = Phase::Flight;
            }
        }
        if nx == Phase::Stick && (u == 0.0 || prev != Phase::Flight) {
            // At zero relative velocity: stick if friction can hold, else slide the way the
            // trough's acceleration pulls.
            let n = tr.normal(t);
            let ax = tr.x(t)[2];
            u = 0.0;
            nx = if n <= 0.0 {
                Phase::Flight
            } else if ax.abs() <= mu * n {
                Phase::Stick
            } else {
                Phase::Slide(-ax.signum())
            };
        }
        if nx == Phase::Flight {
            fly_t0 = t;
            fly_y = [tr.y(t)[0], tr.y(t)[1]];
            fly_vx = u + tr.x(t)[1];
        }
        phase = nx;
    }
    let span = t_end - t_avg;
    let half = 0.5 * span;
    Outcome {
        velocity: (marks[2] - marks[0]) / span,
        velocity_halves: [(marks[1] - marks[0]) / half, (marks[2] - marks[1]) / half],
        stick_fraction: time_in[0] / span,
        slide_fraction: time_in[1] / span,
        flight_fraction: time_in[2] / span,
    }
}
