//! The command line's names and help texts of the library's option enums (`clap::ValueEnum`),
//! kept here so that `model`, `linear`, `study` and `control` do not know the command line. The
//! names are the ones the files use (each enum's `name()`, its serde spelling); the help texts
//! are the variants' doc comments in one line, as the derive printed them. A variant added to an
//! enum fails to compile here until it is given a name and a help text.

use crate::engine::averaging::Window;
use crate::engine::gpu::Precision;
use crate::linear::sampler::Sampler;
use crate::linear::warm_start::Start;
use crate::model::{ContactLaw, DriveKind, Scheme};
use crate::study::Backend;
use clap::builder::PossibleValue;
use clap::ValueEnum;

impl ValueEnum for Scheme {
    fn value_variants<'a>() -> &'a [Self] {
        &[
            Scheme::Implicit,
            Scheme::ImplicitCoupled,
            Scheme::Explicit,
            Scheme::Rk4,
        ]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Scheme::Implicit => v.help(
                "The default: the feed's set-valued laws (normal law at δ̇ = 0, Coulomb friction at zero slip) solved implicitly in the end-of-step velocities, column by column, to convergence; the body by semi-implicit Euler with the feed's reaction from that solve. The trough's end-of-step velocity in the column solve is predicted with the previous step's reaction, and once more with the trial's own where that moves it by more than IMPLICIT_SKIP_TOLERANCE (impacts, lift-offs)",
            ),
            Scheme::ImplicitCoupled => v.help(
                "As `implicit`, but the body and all columns are iterated to a common fixed point (the fully coupled step); for validating the prediction only",
            ),
            // The name the scheme had before the implicit one existed.
            Scheme::Explicit => v.alias("symplectic-euler").help(
                "Semi-implicit (symplectic) Euler with every force explicit: v ← v + a(q, v) dt, then q ← q + v dt. The scheme before the implicit one, kept for comparison",
            ),
            Scheme::Rk4 => v.help(
                "Classical Runge–Kutta 4 with explicit forces, four evaluations per step (comparison only)",
            ),
        })
    }
}

impl ValueEnum for Precision {
    fn value_variants<'a>() -> &'a [Self] {
        &[Precision::F32, Precision::F64]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(PossibleValue::new(self.name()))
    }
}

impl ValueEnum for ContactLaw {
    fn value_variants<'a>() -> &'a [Self] {
        &[ContactLaw::Paper, ContactLaw::SpringDashpot]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            ContactLaw::Paper => v.help(
                "Eq. (8): F = k_s δ^p c_R with c_R = 1 in compression, R² in restitution, (1+R²)/2 at δ̇ = 0",
            ),
            ContactLaw::SpringDashpot => v.help(
                "F = max(0, k_s δ^p + c δ̇) with c from the restitution coefficient (well-posed alternative)",
            ),
        })
    }
}

impl ValueEnum for DriveKind {
    fn value_variants<'a>() -> &'a [Self] {
        &[
            DriveKind::Motor,
            DriveKind::Kinematic,
            DriveKind::Prescribed,
        ]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            DriveKind::Motor => v.help(
                "Induction motor with Kloss's static characteristic, Eq. (11); ω_ss is the control value",
            ),
            DriveKind::Kinematic => v.help("Prescribed φ̇ = ω_ss(t); the motor equation is dropped"),
            DriveKind::Prescribed => v.help(
                "A prescribed trough vibration (the `[vibration]` table) at ω_ss: the trough moves harmonically without rotation; motor, eliminators and suspension drop out and the feed does not act back (conveying theory's setting, docs/MODEL-NOTES.md)",
            ),
        })
    }
}

impl ValueEnum for Start {
    fn value_variants<'a>() -> &'a [Self] {
        &[Start::Rest, Start::Warm]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Start::Rest => v.help(
                "Body at rest at its unloaded equilibrium, feed touching and unloaded (the first protocol)",
            ),
            Start::Warm => {
                v.help("The linear body's periodic steady state with the feed resting on it (this module)")
            }
        })
    }
}

impl ValueEnum for Sampler {
    fn value_variants<'a>() -> &'a [Self] {
        &[Sampler::Phase, Sampler::Perturbed, Sampler::Rest]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Sampler::Phase => v.help("The start (`--start`), the rotor angle of run r of K at 2πr/K"),
            Sampler::Perturbed => v.help(
                "The phase start, the body's response scaled by U[0.5, 1.5], every layer lifted by U[0, 1 mm] above the one under it and its velocities offset by U[±0.1 m/s] (seeded by --sampler-seed)",
            ),
            Sampler::Rest => v.help("The cold start (`--start rest`), the rotor angle spread over one turn"),
        })
    }
}

impl ValueEnum for Window {
    fn value_variants<'a>() -> &'a [Self] {
        &[Window::Flat, Window::Taper]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Window::Flat => v.help("Every step of a cell of whole rotor turns counts the same"),
            Window::Taper => v.help(
                "Each cell weighted by exp(−1/(s(1−s))) of the rotor's progress s through it (a weighted Birkhoff average)",
            ),
        })
    }
}

impl ValueEnum for Backend {
    fn value_variants<'a>() -> &'a [Self] {
        &[Backend::Auto, Backend::Gpu, Backend::Cpu]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        Some(match self {
            Backend::Auto => PossibleValue::new("auto")
                .help("A hardware GPU if there is one, else all CPU cores"),
            Backend::Gpu => PossibleValue::new("gpu"),
            Backend::Cpu => PossibleValue::new("cpu"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The command line's names are the files' names: each value parses back through serde.
    #[test]
    fn every_possible_value_is_the_serde_name() {
        fn check<T: ValueEnum + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug>() {
            for v in T::value_variants() {
                let name = v.to_possible_value().unwrap().get_name().to_string();
                let back: T = serde_json::from_value(serde_json::Value::String(name.clone()))
                    .unwrap_or_else(|e| panic!("`{name}`: {e}"));
                assert_eq!(&back, v, "`{name}`");
                assert_eq!(T::from_str(&name, false).unwrap(), *v);
            }
        }
        check::<Scheme>();
        check::<ContactLaw>();
        check::<DriveKind>();
        check::<Start>();
        check::<Backend>();
        assert_eq!(
            Scheme::from_str("symplectic-euler", false).unwrap(),
            Scheme::Explicit
        );
    }
}
