//! The contract between the host and the kernel: every code and protocol constant that
//! `shaders/conveyor.wgsl` uses, defined once here (or, for the CPU's own constants, named here
//! from their one source in `model/` and `engine/`) and emitted into the generated shader
//! header by [`header`]. The WGSL never spells one of these numbers itself: a code it does not
//! know reaches a `switch`'s `default:` arm, which poisons the instance
//! ([`STATUS_UNKNOWN_CODE`]) instead of running some other branch.

use super::layout::state_len;
use crate::engine::protocol::{CHECK_EVERY, FEED_BOUND, RUNAWAY_DISPLACEMENT};
use crate::engine::stats::N_BATCHES;
use crate::model::body::{ALPHA, F1, F2, PHI, X, Y};
use crate::model::column_solve::{max_passes, AT_HI, AT_LO, FALLBACK_SWEEPS, FREE};
use crate::model::conveyor::{IMPLICIT_PASSES, IMPLICIT_SKIP_TOLERANCE};
use crate::model::feed::RATE_GUESS_TOLERANCE;
use crate::model::{ContactLaw, DriveKind, Scheme};
use std::fmt::Write;

/// Workgroup size of the kernel (`@workgroup_size(WORKGROUP_SIZE)`).
pub const WORKGROUP_SIZE: u32 = 64;

/// Status word of an instance: still running / finished normally.
pub const STATUS_OK: u32 = 0;
/// Status word of an instance that left the physical range (see `has_diverged` in the kernel).
pub const STATUS_DIVERGED: u32 = 1;
/// Status word of an instance whose run reached code the host said it would not (the settle
/// pipeline at an averaging step): its result is refused, never used.
pub const STATUS_POISONED: u32 = 2;
/// Status word of an instance whose parameters or run carried a contact-law, drive or scheme
/// code the kernel does not know (a variant added on the Rust side only): refused, never used.
pub const STATUS_UNKNOWN_CODE: u32 = 3;

/// `GpuRun::flags`: accumulate statistics after the settling steps.
pub const FLAG_STATS: u32 = 1;
/// `GpuRun::flags`: check for divergence every CHECK_EVERY steps and at the last step.
pub const FLAG_CHECK: u32 = 2;

/// `GpuRun::scheme`: Scheme::Implicit (the kernel's `conveyor_step_implicit`).
pub const SCHEME_IMPLICIT: u32 = 0;
/// `GpuRun::scheme`: Scheme::Explicit (the kernel's `conveyor_step_symplectic_euler`).
pub const SCHEME_EXPLICIT: u32 = 1;

/// `GpuParams::contact_law`: ContactLaw::Paper, Eq. (8).
pub const CONTACT_PAPER: u32 = 0;
/// `GpuParams::contact_law`: ContactLaw::SpringDashpot.
pub const CONTACT_SPRING_DASHPOT: u32 = 1;

/// `GpuParams::drive`: DriveKind::Motor (Kloss).
pub const DRIVE_MOTOR: u32 = 0;
/// `GpuParams::drive`: DriveKind::Kinematic (φ̇ = ω_ss).
pub const DRIVE_KINEMATIC: u32 = 1;
/// `GpuParams::drive`: DriveKind::Prescribed (the trough on its orbit).
pub const DRIVE_PRESCRIBED: u32 = 2;

/// Reals of the body's part of the state (q and v) before the feed's layers
/// (`layout::state_len`).
pub const STATE_FEED_OFFSET: u32 = 12;

/// The kernel's code for a scheme; None for the schemes the kernel does not implement
/// (ImplicitCoupled and Rk4 exist to validate the CPU's choice only).
pub fn scheme_code(scheme: Scheme) -> Option<u32> {
    match scheme {
        Scheme::Implicit => Some(SCHEME_IMPLICIT),
        Scheme::Explicit => Some(SCHEME_EXPLICIT),
        Scheme::ImplicitCoupled | Scheme::Rk4 => None,
    }
}

/// The kernel's code for a contact law. Exhaustive on purpose: a new law does not compile
/// until it has a code, and the kernel poisons a code it has no `case` for.
pub fn contact_law_code(law: ContactLaw) -> u32 {
    match law {
        ContactLaw::Paper => CONTACT_PAPER,
        ContactLaw::SpringDashpot => CONTACT_SPRING_DASHPOT,
    }
}

/// The kernel's code for a drive (exhaustive, as [`contact_law_code`]).
pub fn drive_code(drive: DriveKind) -> u32 {
    match drive {
        DriveKind::Motor => DRIVE_MOTOR,
        DriveKind::Kinematic => DRIVE_KINEMATIC,
        DriveKind::Prescribed => DRIVE_PRESCRIBED,
    }
}

/// The generated header of the kernel for one feed shape: every constant above and the CPU
/// model's constants the kernel shares, as WGSL `const` declarations. `averaging` false gives
/// the settle pipeline (WITH_AVERAGING = false).
pub fn header(columns: u32, layers: u32, averaging: bool) -> String {
    let u = [
        ("N_COLUMNS", columns),
        ("N_LAYERS", layers),
        ("STATE_LEN", state_len((columns * layers) as usize) as u32),
        ("STATE_FEED_OFFSET", STATE_FEED_OFFSET),
        ("N_BATCHES", N_BATCHES as u32),
        ("WORKGROUP_SIZE", WORKGROUP_SIZE),
        ("X", X as u32),
        ("Y", Y as u32),
        ("ALPHA", ALPHA as u32),
        ("PHI", PHI as u32),
        ("F1", F1 as u32),
        ("F2", F2 as u32),
        ("SCHEME_IMPLICIT", SCHEME_IMPLICIT),
        ("SCHEME_EXPLICIT", SCHEME_EXPLICIT),
        ("CONTACT_PAPER", CONTACT_PAPER),
        ("CONTACT_SPRING_DASHPOT", CONTACT_SPRING_DASHPOT),
        ("DRIVE_MOTOR", DRIVE_MOTOR),
        ("DRIVE_KINEMATIC", DRIVE_KINEMATIC),
        ("DRIVE_PRESCRIBED", DRIVE_PRESCRIBED),
        ("FLAG_STATS", FLAG_STATS),
        ("FLAG_CHECK", FLAG_CHECK),
        ("STATUS_OK", STATUS_OK),
        ("STATUS_DIVERGED", STATUS_DIVERGED),
        ("STATUS_POISONED", STATUS_POISONED),
        ("STATUS_UNKNOWN_CODE", STATUS_UNKNOWN_CODE),
        ("CHECK_EVERY", CHECK_EVERY as u32),
        ("FREE", FREE as u32),
        ("AT_LO", AT_LO as u32),
        ("AT_HI", AT_HI as u32),
        ("COLUMN_MAX_PASSES", max_passes(layers as usize) as u32),
        ("FALLBACK_SWEEPS", FALLBACK_SWEEPS as u32),
        ("IMPLICIT_PASSES", IMPLICIT_PASSES as u32),
    ];
    let mut s = String::new();
    for (name, value) in u {
        writeln!(s, "const {name}: u32 = {value}u;").unwrap();
    }
    // Abstract floats: they take the precision of `real` where they are used.
    writeln!(s, "const RATE_GUESS_TOLERANCE = {RATE_GUESS_TOLERANCE:e};").unwrap();
    writeln!(
        s,
        "const IMPLICIT_SKIP_TOLERANCE = {IMPLICIT_SKIP_TOLERANCE:e};"
    )
    .unwrap();
    writeln!(s, "const RUNAWAY_DISPLACEMENT = {RUNAWAY_DISPLACEMENT:?};").unwrap();
    writeln!(s, "const FEED_BOUND = {FEED_BOUND:?};").unwrap();
    writeln!(s, "const WITH_AVERAGING: bool = {averaging};").unwrap();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const KERNEL: &str = include_str!("../../../shaders/conveyor.wgsl");

    #[test]
    fn codes_of_one_kind_are_distinct() {
        fn distinct(codes: &[u32]) -> bool {
            codes
                .iter()
                .enumerate()
                .all(|(i, a)| codes[i + 1..].iter().all(|b| a != b))
        }
        assert!(distinct(&ContactLaw::ALL.map(contact_law_code)));
        assert!(distinct(&DriveKind::ALL.map(drive_code)));
        assert!(distinct(&[SCHEME_IMPLICIT, SCHEME_EXPLICIT]));
        assert!(distinct(&[
            STATUS_OK,
            STATUS_DIVERGED,
            STATUS_POISONED,
            STATUS_UNKNOWN_CODE
        ]));
        assert_eq!(FLAG_STATS & FLAG_CHECK, 0, "flags are bits");
    }

    #[test]
    fn the_header_declares_every_constant_once_and_the_kernel_defines_none_of_them() {
        let h = header(5, 4, true);
        for line in h.lines() {
            let name = line
                .strip_prefix("const ")
                .and_then(|l| l.split([':', ' ']).next())
                .expect("a const declaration");
            assert_eq!(
                h.matches(&format!("const {name}:")).count()
                    + h.matches(&format!("const {name} =")).count(),
                1,
                "{name} declared once"
            );
            // The kernel (which the header is prepended to) must not define it again.
            assert!(
                !KERNEL.contains(&format!("const {name}:"))
                    && !KERNEL.contains(&format!("const {name} =")),
                "shaders/conveyor.wgsl defines {name} itself; it has one Rust source in abi.rs"
            );
        }
        assert!(h.contains("const STATE_LEN: u32 = 75u;"));
        assert!(h.contains("const WITH_AVERAGING: bool = true;"));
    }
}
