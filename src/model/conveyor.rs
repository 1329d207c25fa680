//! The whole conveyor: body + motor + eliminators + feed assembled into one set of equations of
//! motion, and the time-stepping scheme of the reference integrator.
//!
//! The scheme is semi-implicit (symplectic) Euler: all velocities are advanced with the
//! accelerations of the current state, then all positions with the new velocities. It is the
//! scheme the GPU kernel mirrors; RK4 exists only to measure the choice (docs/VALIDATION.md).

use super::body::{BodyConsts, BodyState, Drive, ALPHA, F1, F2, PHI, X, Y};
use super::column_solve::{COMPILED_LAYERS, RUNTIME_LAYERS};
use super::feed::{ColumnWork, FeedConsts, FeedState, TroughSurface};
use super::lane::Lane;
use super::motor::MotorConsts;
use super::params::{DriveKind, Params};
use super::vibration::Vibration;
use std::f64::consts::TAU;

/// Full state of one conveyor instance (or of a lane group's instances side by side).
#[derive(Debug, Clone, PartialEq)]
pub struct State<L = f64> {
    pub body: BodyState<L>,
    pub feed: FeedState<L>,
}

impl State {
    /// The state as one vector in the order q, v, η, η̇, ξ, ξ̇, reaction (3), for RK4's stages.
    /// The GPU's state buffers keep this order without ξ (`engine::gpu::state`, whose test pins
    /// it).
    pub fn flatten(&self) -> Vec<f64> {
        let f = &self.feed;
        let mut y = Vec::with_capacity(15 + 4 * f.eta.len());
        y.extend_from_slice(&self.body.q);
        y.extend_from_slice(&self.body.v);
        y.extend_from_slice(&f.eta);
        y.extend_from_slice(&f.eta_dot);
        y.extend_from_slice(&f.xi);
        y.extend_from_slice(&f.xi_dot);
        y.extend_from_slice(&f.reaction);
        y
    }
}

/// Time-stepping scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// The default: the feed's set-valued laws (normal law at δ̇ = 0, Coulomb friction at zero
    /// slip) solved implicitly in the end-of-step velocities, column by column, to convergence;
    /// the body by semi-implicit Euler with the feed's reaction from that solve. The trough's
    /// end-of-step velocity in the column solve is predicted with the previous step's reaction,
    /// and once more with the trial's own where that moves it by more than
    /// IMPLICIT_SKIP_TOLERANCE (impacts, lift-offs).
    Implicit,
    /// As `implicit`, but the body and all columns are iterated to a common fixed point (the
    /// fully coupled step); for validating the prediction only.
    ImplicitCoupled,
    /// Semi-implicit (symplectic) Euler with every force explicit: v ← v + a(q, v) dt, then
    /// q ← q + v dt. The scheme before the implicit one, kept for comparison.
    #[serde(alias = "symplectic-euler")]
    Explicit,
    /// Classical Runge–Kutta 4 with explicit forces, four evaluations per step (comparison only).
    Rk4,
}

impl Scheme {
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Implicit => "implicit",
            Scheme::ImplicitCoupled => "implicit-coupled",
            Scheme::Explicit => "explicit",
            Scheme::Rk4 => "rk4",
        }
    }

    /// What a manifest written before the implicit scheme existed ran.
    pub fn legacy() -> Self {
        Scheme::Explicit
    }
}

/// The control input over one step: ω_ss at the start and the end of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveInput<L = f64> {
    pub omega_ss: L,
    pub omega_ss_next: L,
}

impl<L: Lane> DriveInput<L> {
    /// The same input in every lane.
    pub fn splat(input: DriveInput) -> Self {
        Self {
            omega_ss: L::splat(input.omega_ss),
            omega_ss_next: L::splat(input.omega_ss_next),
        }
    }
}

impl DriveInput {
    pub fn constant(omega_ss: f64) -> Self {
        Self {
            omega_ss,
            omega_ss_next: omega_ss,
        }
    }
}

/// Accelerations of every coordinate (scratch space reused between steps).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Accelerations<L: Lane = f64> {
    pub body: [L; 6],
    pub eta: Vec<L>,
    pub xi: Vec<L>,
    /// Scratch and counters of the implicit column solve.
    pub column: ColumnWork<L>,
}

/// One conveyor's constants, or a lane group's (every instance's in its lane; the drive, the
/// feed's law and shape and the skip tolerance shared).
#[derive(Debug, Clone, PartialEq)]
pub struct Conveyor<L = f64> {
    pub body: BodyConsts<L>,
    pub motor: MotorConsts<L>,
    pub feed: FeedConsts<L>,
    pub drive: DriveKind,
    /// The trough's motion under `DriveKind::Prescribed` (unused by the other drives).
    pub vibration: Vibration,
    /// IMPLICIT_SKIP_TOLERANCE; a negative value makes Scheme::Implicit take both passes in
    /// every step (0 gives the same results: it skips only where the second pass would repeat
    /// the first exactly).
    pub skip_tolerance: f64,
}

impl Conveyor {
    pub fn new(p: &Params) -> Self {
        Self {
            body: BodyConsts::new(p),
            motor: MotorConsts::new(p),
            feed: FeedConsts::new(p),
            drive: p.motor.drive,
            vibration: Vibration::new(p),
            skip_tolerance: IMPLICIT_SKIP_TOLERANCE,
        }
    }

    /// The protocol's initial state: body at rest at equilibrium, vibrator at φ0 turning at ω_ss,
    /// every layer at rest touching and unloaded. Under the prescribed drive the trough is on
    /// its orbit at phase φ0 instead, and the layers are at rest touching it, unloaded.
    pub fn initial_state(&self, omega_ss: f64, phi0: f64) -> State {
        let mut body = BodyState::default();
        body.q[PHI] = phi0;
        body.v[PHI] = omega_ss;
        let mut feed = FeedState::at_rest(self.feed.layers_total());
        if self.drive == DriveKind::Prescribed {
            let r = self.vibration.displacement(phi0);
            let u = self.vibration.velocity(phi0, omega_ss);
            body.q[X] = r[0];
            body.q[Y] = r[1];
            body.v[X] = u[0];
            body.v[Y] = u[1];
            feed.eta.iter_mut().for_each(|eta| *eta = r[1]);
        }
        State { body, feed }
    }

    /// Evaluate every acceleration at state `s`. `phi_ddot` is used by the kinematic drive only.
    #[inline]
    pub fn accelerations(&self, s: &State, omega_ss: f64, phi_ddot: f64, out: &mut Accelerations) {
        let b = &s.body;
        let (phi_sin, phi_cos) = b.q[PHI].sin_cos();
        let (mut gen_force, drive) =
            self.body_forces_without_feed(s, omega_ss, phi_ddot, phi_sin, phi_cos);
        if self.has_feed() {
            let surface = TroughSurface {
                y: b.q[Y],
                vy: b.v[Y],
                alpha: b.q[ALPHA],
                valpha: b.v[ALPHA],
                vx: b.v[X],
            };
            let feed = self
                .feed
                .forces(&s.feed, surface, &mut out.eta, &mut out.xi);
            add_reaction(&mut gen_force, feed);
        }
        out.body = self.body.solve(phi_sin, phi_cos, &gen_force, drive);
    }

    /// Advance `s` by one step of length `dt`.
    pub fn step(
        &self,
        scheme: Scheme,
        s: &mut State,
        scratch: &mut Accelerations,
        dt: f64,
        input: DriveInput,
    ) {
        if self.drive == DriveKind::Prescribed {
            self.step_prescribed(scheme, s, scratch, dt, input);
            wrap_angle(&mut s.body.q[PHI]);
            return;
        }
        match scheme {
            Scheme::Implicit => self.step_implicit(s, scratch, dt, input),
            Scheme::ImplicitCoupled => self.step_implicit_coupled(s, scratch, dt, input),
            Scheme::Explicit => self.step_symplectic_euler(s, scratch, dt, input),
            Scheme::Rk4 => self.step_rk4(s, dt, input),
        }
        wrap_angle(&mut s.body.q[PHI]);
    }

    #[inline]
    fn step_symplectic_euler(
        &self,
        s: &mut State,
        acc: &mut Accelerations,
        dt: f64,
        input: DriveInput,
    ) {
        let phi_ddot = (input.omega_ss_next - input.omega_ss) / dt;
        self.accelerations(s, input.omega_ss, phi_ddot, acc);
        self.advance_body(&mut s.body, &acc.body, dt, input);
        if self.has_feed() {
            advance_feed_explicit(&mut s.feed, acc, dt);
        }
    }

    /// Scheme::ImplicitCoupled.
    fn step_implicit_coupled(
        &self,
        s: &mut State,
        acc: &mut Accelerations,
        dt: f64,
        input: DriveInput,
    ) {
        let phi_ddot = (input.omega_ss_next - input.omega_ss) / dt;
        let (phi_sin, phi_cos) = s.body.q[PHI].sin_cos();
        let (base, drive) =
            self.body_forces_without_feed(s, input.omega_ss, phi_ddot, phi_sin, phi_cos);
        let body_acc = |reaction: [f64; 3]| {
            let mut g = base;
            add_reaction(&mut g, reaction);
            self.body.solve(phi_sin, phi_cos, &g, drive)
        };
        let mut reaction = [0.0; 3];
        if self.has_feed() {
            let b = s.body;
            let trough_at = |a: &[f64; 6]| TroughSurface {
                y: b.q[Y],
                alpha: b.q[ALPHA],
                vy: b.v[Y] + a[Y] * dt,
                valpha: b.v[ALPHA] + a[ALPHA] * dt,
                vx: b.v[X] + a[X] * dt,
            };
            // Trial passes predict the trough with the latest reaction and change nothing,
            // to the fixed point; the last pass commits.
            let mut guess = s.feed.reaction;
            for _ in 0..COUPLING_ITERATIONS {
                let trial = self.feed.implicit_step(
                    &mut s.feed,
                    trough_at(&body_acc(guess)),
                    dt,
                    &mut acc.column,
                    false,
                );
                let change = (0..3)
                    .map(|i| (trial[i] - guess[i]).abs())
                    .fold(0.0, f64::max);
                let size = trial.iter().map(|r| r.abs()).fold(1.0, f64::max);
                guess = trial;
                if change <= 1e-12 * size {
                    break;
                }
            }
            reaction = self.feed.implicit_step(
                &mut s.feed,
                trough_at(&body_acc(guess)),
                dt,
                &mut acc.column,
                true,
            );
            s.feed.reaction = reaction;
        }
        acc.body = body_acc(reaction);
        self.advance_body(&mut s.body, &acc.body, dt, input);
    }

    /// One step under the prescribed trough vibration (docs/MODEL-NOTES.md): the phase advances
    /// by ω dt, the trough moves to its orbit's point at the new phase with the step's mean
    /// velocity (so that q⁺ = q + v⁺ dt holds for the trough as for the layers), and the feed
    /// steps on that trough with the scheme's feed step (Implicit and ImplicitCoupled: the
    /// implicit column step with the end-of-step trough velocity, one pass, since the feed does
    /// not act back; Explicit: forces at the start of the step, symplectic Euler). RK4 is
    /// refused by `Timing::validate`.
    fn step_prescribed(
        &self,
        scheme: Scheme,
        s: &mut State,
        acc: &mut Accelerations,
        dt: f64,
        input: DriveInput,
    ) {
        let b = &mut s.body;
        let theta = b.q[PHI] + 0.5 * (input.omega_ss + input.omega_ss_next) * dt;
        let r = self.vibration.displacement(theta);
        let v = [(r[0] - b.q[X]) / dt, (r[1] - b.q[Y]) / dt];
        if self.has_feed() {
            match scheme {
                Scheme::Explicit | Scheme::Rk4 => {
                    let surface = TroughSurface {
                        y: b.q[Y],
                        vy: b.v[Y],
                        alpha: 0.0,
                        valpha: 0.0,
                        vx: b.v[X],
                    };
                    s.feed.reaction = self
                        .feed
                        .forces(&s.feed, surface, &mut acc.eta, &mut acc.xi);
                    advance_feed_explicit(&mut s.feed, acc, dt);
                }
                Scheme::Implicit | Scheme::ImplicitCoupled => {
                    let surface = TroughSurface {
                        y: b.q[Y],
                        vy: v[1],
                        alpha: 0.0,
                        valpha: 0.0,
                        vx: v[0],
                    };
                    s.feed.reaction =
                        self.feed
                            .implicit_step(&mut s.feed, surface, dt, &mut acc.column, true);
                }
            }
        }
        acc.body = [0.0; 6];
        b.q[X] = r[0];
        b.q[Y] = r[1];
        b.v[X] = v[0];
        b.v[Y] = v[1];
        b.q[PHI] = theta;
        b.v[PHI] = input.omega_ss_next;
    }

    fn step_rk4(&self, s: &mut State, dt: f64, input: DriveInput) {
        let phi_ddot = (input.omega_ss_next - input.omega_ss) / dt;
        let omega_mid = 0.5 * (input.omega_ss + input.omega_ss_next);
        let y0 = s.flatten();
        let mut tmp = s.clone();
        let mut acc = self.scratch();
        let mut deriv = |y: &[f64], omega: f64| -> Vec<f64> {
            unflatten(y, &mut tmp);
            self.accelerations(&tmp, omega, phi_ddot, &mut acc);
            derivative(&tmp, &acc, self.has_feed())
        };
        let axpy = |a: &[f64], h: f64, d: &[f64]| -> Vec<f64> {
            a.iter().zip(d).map(|(x, k)| x + h * k).collect()
        };
        let k1 = deriv(&y0, input.omega_ss);
        let k2 = deriv(&axpy(&y0, 0.5 * dt, &k1), omega_mid);
        let k3 = deriv(&axpy(&y0, 0.5 * dt, &k2), omega_mid);
        let k4 = deriv(&axpy(&y0, dt, &k3), input.omega_ss_next);
        let y1: Vec<f64> = (0..y0.len())
            .map(|i| y0[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
            .collect();
        unflatten(&y1, s);
    }

    /// Mean horizontal displacement ξ over all layers.
    pub fn feed_mean_displacement(&self, s: &State) -> f64 {
        mean(&s.feed.xi)
    }
}

impl<L: Lane> Conveyor<L> {
    /// A lane group's constants with every lane `c`'s.
    pub fn splat(c: &Conveyor) -> Self {
        Self {
            body: BodyConsts::splat(&c.body),
            motor: MotorConsts::splat(&c.motor),
            feed: FeedConsts::splat(&c.feed),
            drive: c.drive,
            vibration: c.vibration,
            skip_tolerance: c.skip_tolerance,
        }
    }

    /// Lane `i` becomes `c`'s instance; `c` must share the group's drive, feed law and shape and
    /// skip tolerance.
    pub fn set_lane(&mut self, i: usize, c: &Conveyor) {
        assert!(
            c.drive == self.drive && c.skip_tolerance == self.skip_tolerance,
            "a lane group's instances share the drive and the skip tolerance"
        );
        self.body.set_lane(i, &c.body);
        self.motor.set_lane(i, &c.motor);
        self.feed.set_lane(i, &c.feed);
    }

    /// Whether the conveyor carries feed (every lane of a group alike).
    pub fn has_feed(&self) -> bool {
        L::all(self.feed.layer_mass.lgt(L::splat(0.0)))
    }

    pub fn scratch(&self) -> Accelerations<L> {
        let n = self.feed.layers_total();
        Accelerations {
            body: [L::splat(0.0); 6],
            eta: vec![L::splat(0.0); n],
            xi: vec![L::splat(0.0); n],
            column: ColumnWork::new(self.feed.columns, self.feed.layers),
        }
    }

    /// The semi-implicit Euler update of the body shared by every first-order scheme: velocities
    /// with the accelerations, positions with the new velocities.
    #[inline]
    fn advance_body(&self, b: &mut BodyState<L>, acc: &[L; 6], dt: L, input: DriveInput<L>) {
        for i in 0..6 {
            b.v[i] += acc[i] * dt;
            b.q[i] += b.v[i] * dt;
        }
        if self.drive == DriveKind::Kinematic {
            // Exact in exact arithmetic already; this keeps round-off from accumulating in φ̇.
            b.v[PHI] = input.omega_ss_next;
        }
    }

    /// The body's generalised forces without the feed, and what row 4 is given.
    #[inline]
    fn body_forces_without_feed(
        &self,
        s: &State<L>,
        omega_ss: L,
        phi_ddot: L,
        phi_sin: L,
        phi_cos: L,
    ) -> ([L; 6], Drive<L>) {
        let b = &s.body;
        let susp = self.body.suspension_forces(b);
        let unb = self.body.unbalance_forces(phi_sin, phi_cos, b.v[PHI]);
        let elim = self
            .body
            .elim
            .forces([b.q[F1], b.q[F2]], [b.v[F1], b.v[F2]]);
        let drive = match self.drive {
            DriveKind::Motor => Drive::Torque(self.motor.torque(omega_ss, b.v[PHI])),
            // The prescribed trough never reaches the body equations (`step_prescribed`);
            // here it is a kinematic rotor.
            DriveKind::Kinematic | DriveKind::Prescribed => Drive::Prescribed(phi_ddot),
        };
        (
            [
                susp[0] + unb[0],
                susp[1] + unb[1],
                susp[2],
                L::splat(0.0),
                elim[0],
                elim[1],
            ],
            drive,
        )
    }

    /// Scheme::Implicit, for one instance or a lane group (each lane exactly its instance's
    /// scalar step: where some lanes need the second pass and others not, the second pass runs
    /// for the group and each lane commits what its own step would have).
    #[inline(always)]
    pub fn step_implicit(
        &self,
        s: &mut State<L>,
        acc: &mut Accelerations<L>,
        dt: L,
        input: DriveInput<L>,
    ) {
        // The default feed's layer count compiled in (the same operations, bit for bit; see
        // `column_solve::COMPILED_LAYERS` for why it pays).
        if self.feed.layers == COMPILED_LAYERS {
            self.step_implicit_with_layers::<COMPILED_LAYERS>(s, acc, dt, input)
        } else {
            self.step_implicit_with_layers::<RUNTIME_LAYERS>(s, acc, dt, input)
        }
    }

    /// [`Conveyor::step_implicit`] compiled for `N` layers per column, or for the count read at
    /// run time with `column_solve::RUNTIME_LAYERS` (what `step_implicit` picks; public for the
    /// test that the two forms agree bit for bit).
    #[inline(always)]
    pub fn step_implicit_with_layers<const N: usize>(
        &self,
        s: &mut State<L>,
        acc: &mut Accelerations<L>,
        dt: L,
        input: DriveInput<L>,
    ) {
        let phi_ddot = (input.omega_ss_next - input.omega_ss) / dt;
        let (phi_sin, phi_cos) = s.body.q[PHI].sin_cos();
        let (base, drive) =
            self.body_forces_without_feed(s, input.omega_ss, phi_ddot, phi_sin, phi_cos);
        let body_acc = |reaction: [L; 3]| {
            let mut g = base;
            add_reaction(&mut g, reaction);
            self.body.solve(phi_sin, phi_cos, &g, drive)
        };
        let mut reaction = [L::splat(0.0); 3];
        if self.has_feed() {
            let b = s.body;
            let trough_at = |a: &[L; 6]| TroughSurface {
                y: b.q[Y],
                alpha: b.q[ALPHA],
                vy: b.v[Y] + a[Y] * dt,
                valpha: b.v[ALPHA] + a[ALPHA] * dt,
                vx: b.v[X] + a[X] * dt,
            };
            // The trial pass predicts the trough with the previous step's reaction. If its
            // own reaction moves that prediction by at most `skip_tolerance` under every
            // column, its forces are committed as they are (a column solve at a trough
            // velocity within the tolerance of the corrected one); otherwise a second pass
            // solves at the corrected prediction and commits (docs/MODEL-NOTES.md).
            let predicted = trough_at(&body_acc(s.feed.reaction));
            let trial = self.feed.implicit_step_with_layers::<N>(
                &mut s.feed,
                predicted,
                dt,
                &mut acc.column,
                false,
            );
            let corrected = trough_at(&body_acc(trial));
            let commit = self
                .surface_velocity_change(&predicted, &corrected)
                .lle(L::splat(self.skip_tolerance));
            // (A second pass for every lane goes through second_pass_where too, not through a
            // committing implicit_step: one copy of the feed step fewer in the inlined lane
            // step, and the same bits, since committing a trial equals a committing pass.)
            if L::all(commit) {
                self.feed
                    .commit_trial_with_layers::<N>(&mut s.feed, dt, &acc.column);
                reaction = trial;
                acc.column.trials_committed += L::LANES as u64;
            } else {
                acc.column.trials_committed += L::count(commit) as u64;
                reaction = self.feed.second_pass_where::<N>(
                    L::not(commit),
                    &mut s.feed,
                    corrected,
                    trial,
                    dt,
                    &mut acc.column,
                );
            }
            s.feed.reaction = reaction;
        }
        acc.body = body_acc(reaction);
        self.advance_body(&mut s.body, &acc.body, dt, input);
    }

    /// The largest change of the trough surface's velocity under any column between two
    /// predictions: |Δv_y + s_k Δα̇| over the column arms s_k, and |Δv_x − h Δα̇|.
    #[inline]
    fn surface_velocity_change(&self, a: &TroughSurface<L>, b: &TroughSurface<L>) -> L {
        let (dvy, dva, dvx) = (b.vy - a.vy, b.valpha - a.valpha, b.vx - a.vx);
        let normal = self
            .feed
            .arms
            .iter()
            .map(|&arm| (dvy + arm * dva).abs())
            .fold(L::splat(0.0), |acc, x| acc.max(x));
        normal.max((dvx - self.feed.trough_height * dva).abs())
    }

    /// Mean horizontal velocity ξ̇ over all layers (the instantaneous transport velocity).
    #[inline]
    pub fn feed_mean_velocity(&self, s: &State<L>) -> L {
        lane_mean(&s.feed.xi_dot)
    }
}

/// The semi-implicit Euler update of every layer with the explicit feed accelerations.
#[inline]
fn advance_feed_explicit(f: &mut FeedState, acc: &Accelerations, dt: f64) {
    for i in 0..f.eta.len() {
        f.eta_dot[i] += acc.eta[i] * dt;
        f.eta[i] += f.eta_dot[i] * dt;
        f.xi_dot[i] += acc.xi[i] * dt;
        f.xi[i] += f.xi_dot[i] * dt;
    }
}

/// Add the feed's reaction on (x, y, α) to the body's generalised forces.
#[inline]
fn add_reaction<L: Lane>(gen_force: &mut [L; 6], reaction: [L; 3]) {
    gen_force[X] += reaction[0];
    gen_force[Y] += reaction[1];
    gen_force[ALPHA] += reaction[2];
}

/// Largest number of body–feed fixed-point iterations of Scheme::ImplicitCoupled.
const COUPLING_ITERATIONS: usize = 50;

/// Column solves per step of Scheme::Implicit at most: one trial with the previous step's
/// reaction, one with the trial's (the first two iterations of the coupled fixed point) when
/// the trial's own reaction moves the trough prediction by more than IMPLICIT_SKIP_TOLERANCE.
pub const IMPLICIT_PASSES: usize = 2;

/// Largest change of the trough surface's predicted velocity (m/s) under any column for which
/// Scheme::Implicit commits its trial pass instead of solving again (docs/MODEL-NOTES.md).
pub const IMPLICIT_SKIP_TOLERANCE: f64 = 1e-6;

/// The mean of `v` (0 if empty), summed in order from −0 as `Iterator::sum` does.
#[inline(always)]
fn lane_mean<L: Lane>(v: &[L]) -> L {
    if v.is_empty() {
        return L::splat(0.0);
    }
    let mut sum = L::splat(-0.0);
    for &x in v {
        sum += x;
    }
    sum / L::splat(v.len() as f64)
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Keep φ in [0, 2π) so that its sine and cosine lose no precision over long runs.
#[inline]
pub fn wrap_angle<L: Lane>(phi: &mut L) {
    let (p, tau) = (*phi, L::splat(TAU));
    *phi = L::select(
        p.lge(tau),
        p - tau,
        L::select(p.llt(L::splat(0.0)), p + tau, p),
    );
}

fn unflatten(y: &[f64], s: &mut State) {
    let n = s.feed.eta.len();
    s.body.q.copy_from_slice(&y[0..6]);
    s.body.v.copy_from_slice(&y[6..12]);
    s.feed.eta.copy_from_slice(&y[12..12 + n]);
    s.feed.eta_dot.copy_from_slice(&y[12 + n..12 + 2 * n]);
    s.feed.xi.copy_from_slice(&y[12 + 2 * n..12 + 3 * n]);
    s.feed.xi_dot.copy_from_slice(&y[12 + 3 * n..12 + 4 * n]);
    s.feed.reaction.copy_from_slice(&y[12 + 4 * n..15 + 4 * n]);
}

fn derivative(s: &State, acc: &Accelerations, has_feed: bool) -> Vec<f64> {
    let n = s.feed.eta.len();
    let mut d = Vec::with_capacity(12 + 4 * n);
    d.extend_from_slice(&s.body.v);
    d.extend_from_slice(&acc.body);
    if has_feed {
        d.extend_from_slice(&s.feed.eta_dot);
        d.extend_from_slice(&acc.eta);
        d.extend_from_slice(&s.feed.xi_dot);
        d.extend_from_slice(&acc.xi);
    } else {
        d.resize(12 + 4 * n, 0.0);
    }
    // The implicit step's reaction is no state of the explicit schemes.
    d.extend_from_slice(&[0.0; 3]);
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps of Scheme::Implicit from rest at an operating point; returns the state and how many
    /// steps committed their trial pass.
    fn run(c: &Conveyor, steps: usize) -> (State, u64) {
        let mut s = c.initial_state(133.2, 0.3);
        let mut scratch = c.scratch();
        for _ in 0..steps {
            c.step(
                Scheme::Implicit,
                &mut s,
                &mut scratch,
                3.2e-5,
                DriveInput::constant(133.2),
            );
        }
        (s, scratch.column.trials_committed)
    }

    #[test]
    fn the_second_pass_runs_where_the_reaction_jumps_and_only_there() {
        let mut p = Params::default();
        p.feed.mass = 20.0;
        let c = Conveyor::new(&p);
        let steps = 5000;
        let (_, committed) = run(&c, steps);
        let fraction = committed as f64 / steps as f64;
        assert!(
            (0.8..1.0).contains(&fraction),
            "{committed} of {steps} steps took one pass"
        );
        let mut always_two = c.clone();
        always_two.skip_tolerance = -1.0;
        let (two, none) = run(&always_two, steps);
        assert_eq!(
            none, 0,
            "a negative skip_tolerance always takes the second pass"
        );
        // Where the trial moves the prediction by exactly nothing (the feed in flight), its commit
        // is the second pass's computation: skip_tolerance = 0 changes nothing, bit for bit.
        let mut exact = c.clone();
        exact.skip_tolerance = 0.0;
        let (zero, some) = run(&exact, steps);
        assert!(some > 0);
        assert_eq!(zero, two);
        // Over 0.16 s the one-pass commits leave the state within the size of their tolerance
        // (1e-6 m/s per step) of the two-pass trajectory, far from chaos' amplification.
        let (one, _) = run(&c, steps);
        let dv = (0..6)
            .map(|i| (one.body.v[i] - two.body.v[i]).abs())
            .fold(0.0, f64::max);
        assert!(dv > 0.0 && dv < 1e-3, "body velocities differ by {dv}");
    }
}
