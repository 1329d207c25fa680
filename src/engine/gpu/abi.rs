//! The contract between the host and the kernel: every code and protocol constant that
//! the kernel (`shaders/*.wgsl`) uses, defined once here (or, for the CPU's own constants, named here
//! from their one source in `model/` and `engine/`) and emitted into the generated shader
//! header by [`header`]. The WGSL never spells one of these numbers itself: a code it does not
//! know reaches a `switch`'s `default:` arm, which poisons the instance
//! ([`STATUS_UNKNOWN_CODE`]) instead of running some other branch.

use crate::engine::averaging::{Window, MAX_CELL_CORRELATION, MIN_CELLS};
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

/// `GpuRun::window`: Window::Flat (every step of a cell weighs the same).
pub const WINDOW_FLAT: u32 = 0;
/// `GpuRun::window`: Window::Taper (the kernel's `taper_weight`).
pub const WINDOW_TAPER: u32 = 1;

/// A field of [`BatchCodes`] that the instances of a batch do not share: the kernel reads each
/// instance's own word.
pub const CODE_VARIES: u32 = u32::MAX;

/// The codes every instance of a batch shares, fixed as constants of the kernel the batch runs
/// on (docs/GPU.md "Batch constants"). A `switch` on a constant keeps one arm, so the compiler
/// drops the code of the schemes, drives and contact laws the batch does not use. That matters
/// on SIMD hardware that runs both sides of a branch under a mask: llvmpipe (Mesa 22.3) runs
/// every arm of every `switch` for every lane, and a card's compiler carries the dead arms'
/// code and registers. A field the instances do not share is [`CODE_VARIES`], and the kernel
/// reads it from `run` or `params` as before: the same operations on the same values either
/// way (a driver may still compile them differently: equal to round-off, docs/GPU.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BatchCodes {
    /// `GpuRun::scheme` (one per run).
    pub scheme: u32,
    /// `GpuParams::drive`.
    pub drive: u32,
    /// `GpuParams::contact_law`.
    pub contact_law: u32,
    /// `GpuParams::has_feed` (0 or 1).
    pub has_feed: u32,
    /// 1 where `GpuParams::exponent` is exactly 1 (feed_elastic_force's linear branch, no
    /// `pow`), 0 where it is not.
    pub linear_elastic: u32,
}

impl BatchCodes {
    /// Nothing fixed: the kernel reads every code (the probes, and `--batch-constants off`).
    pub const VARIES: BatchCodes = BatchCodes {
        scheme: CODE_VARIES,
        drive: CODE_VARIES,
        contact_law: CODE_VARIES,
        has_feed: CODE_VARIES,
        linear_elastic: CODE_VARIES,
    };

    /// What `self` and `other` share: each field kept where they agree, else CODE_VARIES.
    pub fn shared_with(self, other: BatchCodes) -> BatchCodes {
        let pick = |a: u32, b: u32| if a == b { a } else { CODE_VARIES };
        BatchCodes {
            scheme: pick(self.scheme, other.scheme),
            drive: pick(self.drive, other.drive),
            contact_law: pick(self.contact_law, other.contact_law),
            has_feed: pick(self.has_feed, other.has_feed),
            linear_elastic: pick(self.linear_elastic, other.linear_elastic),
        }
    }

    /// The codes all of `instances` share under `scheme`; [`Self::VARIES`] for none.
    pub fn shared(scheme: u32, instances: impl IntoIterator<Item = BatchCodes>) -> BatchCodes {
        let mut it = instances.into_iter();
        let Some(first) = it.next() else {
            return BatchCodes::VARIES;
        };
        let all = it.fold(first, BatchCodes::shared_with);
        BatchCodes { scheme, ..all }
    }
}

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

/// The kernel's code for an averaging window's weight (exhaustive, as [`contact_law_code`]).
pub fn window_code(window: Window) -> u32 {
    match window {
        Window::Flat => WINDOW_FLAT,
        Window::Taper => WINDOW_TAPER,
    }
}

/// The constants of the generated header of the kernel for one feed shape: every constant
/// above and the CPU model's constants the kernel shares, as WGSL `const` declarations.
/// `averaging` false gives the settle pipeline (WITH_AVERAGING = false); `cells` true the
/// kernel that cuts the averaging window into cells and may stop on a precision target
/// (WITH_CELLS, `engine::averaging`; false: the fixed flat window, whose kernel has no cells
/// code to run). The rest of the header (the structs, the state's layout) is generated by
/// `layout` and `state`; `shader` assembles it.
pub fn header(
    columns: u32,
    layers: u32,
    averaging: bool,
    cells: bool,
    codes: BatchCodes,
) -> String {
    let u = [
        ("N_COLUMNS", columns),
        ("N_LAYERS", layers),
        ("LAYERS_TOTAL", columns * layers),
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
        ("WINDOW_FLAT", WINDOW_FLAT),
        ("WINDOW_TAPER", WINDOW_TAPER),
        ("MIN_CELLS", MIN_CELLS),
        ("CODE_VARIES", CODE_VARIES),
        ("BATCH_SCHEME", codes.scheme),
        ("BATCH_DRIVE", codes.drive),
        ("BATCH_CONTACT_LAW", codes.contact_law),
        ("BATCH_HAS_FEED", codes.has_feed),
        ("BATCH_LINEAR_ELASTIC", codes.linear_elastic),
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
    writeln!(s, "const MAX_CELL_CORRELATION = {MAX_CELL_CORRELATION:?};").unwrap();
    writeln!(s, "const WITH_AVERAGING: bool = {averaging};").unwrap();
    writeln!(s, "const WITH_CELLS: bool = {};", averaging && cells).unwrap();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(distinct(&[Window::Flat, Window::Taper].map(window_code)));
        assert!(distinct(&[
            STATUS_OK,
            STATUS_DIVERGED,
            STATUS_POISONED,
            STATUS_UNKNOWN_CODE
        ]));
        assert_eq!(FLAG_STATS & FLAG_CHECK, 0, "flags are bits");
        assert!(ContactLaw::ALL
            .map(contact_law_code)
            .iter()
            .all(|&c| c != CODE_VARIES));
        assert!(DriveKind::ALL
            .map(drive_code)
            .iter()
            .all(|&c| c != CODE_VARIES));
    }

    #[test]
    fn a_batch_shares_a_code_only_where_every_instance_has_it() {
        let one = |drive, contact_law, has_feed, linear_elastic| BatchCodes {
            scheme: CODE_VARIES,
            drive,
            contact_law,
            has_feed,
            linear_elastic,
        };
        let a = one(DRIVE_MOTOR, CONTACT_PAPER, 1, 1);
        let b = one(DRIVE_MOTOR, CONTACT_SPRING_DASHPOT, 1, 0);
        let shared = BatchCodes::shared(SCHEME_EXPLICIT, [a, a, b, a]);
        assert_eq!(
            shared,
            BatchCodes {
                scheme: SCHEME_EXPLICIT,
                drive: DRIVE_MOTOR,
                contact_law: CODE_VARIES,
                has_feed: 1,
                linear_elastic: CODE_VARIES,
            }
        );
        assert_eq!(
            BatchCodes::shared(SCHEME_IMPLICIT, [a]),
            BatchCodes {
                scheme: SCHEME_IMPLICIT,
                ..a
            }
        );
        assert_eq!(BatchCodes::shared(SCHEME_IMPLICIT, []), BatchCodes::VARIES);
        let header = header(5, 4, true, false, shared);
        assert!(header.contains(&format!("const BATCH_CONTACT_LAW: u32 = {CODE_VARIES}u;")));
        assert!(header.contains(&format!("const BATCH_DRIVE: u32 = {DRIVE_MOTOR}u;")));
    }
}
