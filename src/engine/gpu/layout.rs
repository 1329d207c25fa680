//! The structs the host shares with the kernel, one set per precision, and the WGSL
//! declarations of them, generated here (`wgsl`): the kernel never declares them itself.
//!
//! WGSL has no generics, so the kernel is written once against `alias real = …;` and the Rust
//! side is written once as a macro that is expanded for `f32` ([`single`]) and `f64`
//! ([`double`]). Every struct is `#[repr(C)]` + [`bytemuck::Pod`]: reals first, then `u32`
//! words, then explicit padding, so that the WGSL storage/uniform layout rules (alignment =
//! largest member, size rounded up to it, scalar arrays with the scalar's stride) give exactly
//! the `repr(C)` layout. The test at the bottom of this file parses the generated shader of both
//! precisions with naga's WGSL front end and compares every member's offset and each struct's
//! size with `offset_of!`/`size_of` here: it checks the generator against the Rust structs.
//!
//! The state vector's layout is [`super::state`]'s.

use super::abi::{contact_law_code, drive_code};
use crate::engine::averaging::{Averaging, Cells};
use crate::engine::stats::{StatsAccumulator, N_BATCHES};
use crate::model::{Conveyor, Params};
use std::fmt::Write;

/// A field type of a shared struct and its WGSL spelling. Both float types are spelt `real`,
/// the prelude's alias of the precision at hand (each precision's structs are generated into its
/// own source only): naga tells `array<f32, 3>` from `array<real, 3>` apart, so the kernel's
/// `array<real, 3>(…)` could not be stored into a field spelt with the concrete type. The naga
/// test below catches a struct whose floats are not the precision's.
pub trait WgslType {
    fn wgsl() -> String;
}

impl WgslType for f32 {
    fn wgsl() -> String {
        "real".into()
    }
}

impl WgslType for f64 {
    fn wgsl() -> String {
        "real".into()
    }
}

impl WgslType for u32 {
    fn wgsl() -> String {
        "u32".into()
    }
}

impl<T: WgslType, const N: usize> WgslType for [T; N] {
    fn wgsl() -> String {
        format!("array<{}, {N}>", T::wgsl())
    }
}

/// Defines a `#[repr(C)]` Pod struct and the list of its fields with their byte offsets.
macro_rules! gpu_struct {
    ($(#[$meta:meta])* $name:ident { $($(#[$fmeta:meta])* $field:ident : $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty),*
        }

        impl $name {
            /// (field name, byte offset) of every field, in declaration order.
            pub const FIELDS: &'static [(&'static str, usize)] =
                &[$((stringify!($field), std::mem::offset_of!($name, $field))),*];

            /// The struct's WGSL declaration (the shader header's).
            pub fn wgsl() -> String {
                let mut s = format!("struct {} {{\n", stringify!($name));
                $(writeln!(s, "    {}: {},", stringify!($field), <$ty as WgslType>::wgsl()).unwrap();)*
                s.push_str("}\n");
                s
            }
        }
    };
}

macro_rules! define_layouts {
    ($(#[$meta:meta])* $module:ident, $real:ty, $wgsl_name:literal) => {
        $(#[$meta])*
        pub mod $module {
            use super::*;

            /// The kernel's `real`.
            pub type Real = $real;

            /// WGSL name of [`Real`].
            pub const REAL_WGSL: &str = $wgsl_name;

            /// The WGSL declarations of every struct the host shares with the kernel.
            pub fn wgsl() -> String {
                [GpuParams::wgsl(), GpuRun::wgsl(), GpuStats::wgsl()].join("\n")
            }

            gpu_struct! {
                /// Everything one instance needs: the derived constants of `BodyConsts`,
                /// `EliminatorConsts`, `MotorConsts` and `FeedConsts`, the operating point, and the
                /// contact law and drive as flags. Lever arms are not stored: the kernel computes
                /// s_k = (k − arm_centre)·column_spacing, the formula of `Params::column_arm`.
                GpuParams {
                    total_mass: Real,
                    unbalance: Real,
                    rotor_inertia: Real,
                    body_inertia: Real,
                    k_x: Real,
                    k_y: Real,
                    b_x: Real,
                    b_y: Real,
                    l1: Real,
                    l2: Real,
                    hitch: Real,
                    trough_height: Real,
                    m1: Real,
                    m2: Real,
                    k_f1: Real,
                    k_f2: Real,
                    b_f1: Real,
                    b_f2: Real,
                    c1: Real,
                    s1: Real,
                    c2: Real,
                    s2: Real,
                    breakover_torque: Real,
                    breakover_slip: Real,
                    layer_mass: Real,
                    stiffness: Real,
                    exponent: Real,
                    restitution_sq: Real,
                    damping: Real,
                    friction: Real,
                    gravity: Real,
                    arm_centre: Real,
                    column_spacing: Real,
                    omega_ss: Real,
                    phi0: Real,
                    /// Vibration::coefficients of the prescribed drive: x = vib_xs sin θ +
                    /// vib_xc cos θ, y = vib_ys sin θ + vib_yc cos θ (0 for the other drives).
                    vib_xs: Real,
                    vib_xc: Real,
                    vib_ys: Real,
                    vib_yc: Real,
                    /// abi::contact_law_code (CONTACT_*).
                    contact_law: u32,
                    /// abi::drive_code (DRIVE_*).
                    drive: u32,
                    /// 1 when the layer mass is > 0 (`Conveyor::has_feed`).
                    has_feed: u32,
                    pad0: u32,
                }
            }

            gpu_struct! {
                /// The uniform of one dispatch: which steps it integrates and the protocol's counts.
                GpuRun {
                    dt: Real,
                    /// Exactly 1.0; the kernel multiplies by it where an algebraic
                    /// simplification by the shader compiler would break Kahan summation.
                    unit: Real,
                    /// SteadyTolerance (stats.rs) of the steady-state detection.
                    steady_velocity_abs: Real,
                    steady_velocity_rel: Real,
                    steady_amp_rel: Real,
                    /// The precision target (engine::averaging::Averaging): the absolute and the
                    /// relative target of the cells' standard error (with `target` set).
                    tolerance: Real,
                    rel_tolerance: Real,
                    /// Instances in this buffer set; also the stride of the state array (SoA).
                    n_instances: u32,
                    /// Steps already done before this dispatch; the dispatch does steps
                    /// first_step + 1 ..= first_step + step_count (1-based like the CPU loop).
                    first_step: u32,
                    step_count: u32,
                    /// The settling cap: statistics are pushed after steps > n_settle unless
                    /// the instance's steady state was detected earlier (GpuStats::settle_end).
                    n_settle: u32,
                    /// Last step of the protocol (divergence is checked there too).
                    n_total: u32,
                    /// Length of the averaging window (`StatsAccumulator::steps_total`).
                    window_steps: u32,
                    /// FLAG_STATS | FLAG_CHECK.
                    flags: u32,
                    /// SCHEME_IMPLICIT or SCHEME_EXPLICIT.
                    scheme: u32,
                    /// Steps of one steady-state detection window (0: settle for n_settle).
                    settle_window_steps: u32,
                    /// The averaging cells (read only by the kernel with WITH_CELLS): the
                    /// cells' weight (WINDOW_FLAT or WINDOW_TAPER), the rotor turns per cell,
                    /// 1 where a precision target may end the window, and the fewest averaging
                    /// steps before it may (Target::min_count).
                    window: u32,
                    cell_turns: u32,
                    has_target: u32,
                    min_count: u32,
                    /// SteadyTolerance::sub_windows (0: none).
                    steady_sub_windows: u32,
                }
            }

            gpu_struct! {
                /// Mirror of [`StatsAccumulator`] plus Kahan compensations (`*_c`: the negated
                /// low-order part lost by the sum, so sum − c is the better estimate) and the status.
                GpuStats {
                    batch_sum: [Real; N_BATCHES],
                    batch_sum_c: [Real; N_BATCHES],
                    phidot_sum: Real,
                    phidot_sum_c: Real,
                    origin_x: Real,
                    origin_y: Real,
                    sx: Real,
                    sy: Real,
                    sxx: Real,
                    syy: Real,
                    sxy: Real,
                    sx_c: Real,
                    sy_c: Real,
                    sxx_c: Real,
                    syy_c: Real,
                    sxy_c: Real,
                    min: [Real; 4],
                    max: [Real; 4],
                    y_half_min: [Real; 2],
                    y_half_max: [Real; 2],
                    foundation_peak: Real,
                    /// SettleDetector (stats.rs): the current window's velocity sum, x/y
                    /// extremes, and the previous window's mean velocity and amplitudes.
                    settle_velocity_sum: Real,
                    settle_min: [Real; 2],
                    settle_max: [Real; 2],
                    settle_previous: [Real; 3],
                    /// SettleDetector's sub-windows (SteadyTolerance::sub_windows, under a
                    /// precision target): the open sub-window's velocity sum, Σ mean and Σ mean²
                    /// of the window's closed ones, the previous window's standard error.
                    settle_sub_sum: Real,
                    settle_sub_mean_sum: Real,
                    settle_sub_mean_sq: Real,
                    settle_previous_stderr: Real,
                    /// engine::averaging::Cells (the kernel's cells_push, with WITH_CELLS): the
                    /// rotor angle of the step before, the open cell's weighted sums of velocity
                    /// and weight (Kahan pairs: a cell holds thousands of steps) and its y
                    /// extremes, the first cell's mean (the origin of the sums that follow),
                    /// Σ y, Σ y², Σ y·y_prev, Σ j·y over the closed cells, the last one's y, and
                    /// Σ a, Σ j·a of their half peak-to-peak y.
                    cell_last_phi: Real,
                    cell_wv: Real,
                    cell_wv_c: Real,
                    cell_w: Real,
                    cell_w_c: Real,
                    cell_y_min: Real,
                    cell_y_max: Real,
                    cell_origin: Real,
                    cell_sum_y: Real,
                    cell_sum_yy: Real,
                    cell_sum_lag: Real,
                    cell_sum_jy: Real,
                    cell_y_last: Real,
                    cell_sum_amp: Real,
                    cell_sum_jamp: Real,
                    count: u32,
                    /// STATUS_OK or STATUS_DIVERGED.
                    status: u32,
                    /// Step at which divergence was detected (0 if none).
                    diverged_step: u32,
                    /// Column solves, active-set passes and fallbacks to projected
                    /// Gauss–Seidel of the implicit scheme (feed.rs ColumnWork's counters).
                    solves: u32,
                    passes: u32,
                    fallbacks: u32,
                    /// 1 when a loop of the kernel ended early: the driver's loop limit
                    /// (llvmpipe) cut the dispatch short and the results are void.
                    loop_cut: u32,
                    /// Steps in the current detection window; windows closed so far.
                    settle_count: u32,
                    settle_windows: u32,
                    /// Step after which averaging began when steady state was detected before
                    /// the cap (0: not detected).
                    settle_end: u32,
                    /// Steps in the open sub-window; sub-windows closed in this window.
                    settle_sub_count: u32,
                    settle_subs: u32,
                    /// Cells: 1 once the window's first turn has begun, the turns completed in
                    /// the open cell, the closed cells.
                    cell_open: u32,
                    cell_turns: u32,
                    cell_m: u32,
                    /// 1 where the precision target was met: the window ended at that step
                    /// (StatsAccumulator::target_met).
                    target_met: u32,
                }
            }

            impl GpuParams {
                /// Derive every constant with the CPU model's own constructors.
                pub fn new(params: &Params, omega_ss: f64, phi0: f64) -> Self {
                    let c = Conveyor::new(params);
                    let b = &c.body;
                    let e = &b.elim;
                    let f = &c.feed;
                    let arm_centre = (params.feed.columns as f64 - 1.0) / 2.0;
                    let spacing = params.feed.column_spacing;
                    debug_assert!(f
                        .arms
                        .iter()
                        .enumerate()
                        .all(|(k, &a)| a == (k as f64 - arm_centre) * spacing));
                    let r = |v: f64| v as Real;
                    Self {
                        total_mass: r(b.total_mass),
                        unbalance: r(b.unbalance),
                        rotor_inertia: r(b.rotor_inertia),
                        body_inertia: r(b.body_inertia),
                        k_x: r(b.k_x),
                        k_y: r(b.k_y),
                        b_x: r(b.b_x),
                        b_y: r(b.b_y),
                        l1: r(b.l1),
                        l2: r(b.l2),
                        hitch: r(b.hitch),
                        trough_height: r(b.trough_height),
                        m1: r(e.m1),
                        m2: r(e.m2),
                        k_f1: r(e.k_f1),
                        k_f2: r(e.k_f2),
                        b_f1: r(e.b_f1),
                        b_f2: r(e.b_f2),
                        c1: r(e.c1),
                        s1: r(e.s1),
                        c2: r(e.c2),
                        s2: r(e.s2),
                        breakover_torque: r(c.motor.breakover_torque),
                        breakover_slip: r(c.motor.breakover_slip),
                        layer_mass: r(f.layer_mass),
                        stiffness: r(f.stiffness),
                        exponent: r(f.exponent),
                        restitution_sq: r(f.restitution_sq),
                        damping: r(f.damping),
                        friction: r(f.friction),
                        gravity: r(f.gravity),
                        arm_centre: r(arm_centre),
                        column_spacing: r(spacing),
                        omega_ss: r(omega_ss),
                        phi0: r(phi0),
                        vib_xs: r(c.vibration.coefficients[0]),
                        vib_xc: r(c.vibration.coefficients[1]),
                        vib_ys: r(c.vibration.coefficients[2]),
                        vib_yc: r(c.vibration.coefficients[3]),
                        contact_law: contact_law_code(f.law),
                        drive: drive_code(c.drive),
                        has_feed: u32::from(c.has_feed()),
                        pad0: 0,
                    }
                }
            }

            impl GpuStats {
                /// The state of `StatsAccumulator::new`: empty sums, min = +∞, max = −∞.
                pub fn new() -> Self {
                    let mut s: Self = bytemuck::Zeroable::zeroed();
                    s.min = [Real::INFINITY; 4];
                    s.max = [Real::NEG_INFINITY; 4];
                    s.y_half_min = [Real::INFINITY; 2];
                    s.y_half_max = [Real::NEG_INFINITY; 2];
                    s.settle_min = [Real::INFINITY; 2];
                    s.settle_max = [Real::NEG_INFINITY; 2];
                    s.cell_y_min = Real::INFINITY;
                    s.cell_y_max = Real::NEG_INFINITY;
                    s
                }

                /// Back to the f64 accumulator of the CPU path (compensated sums folded in), so
                /// that `StatsAccumulator::finish` computes every statistic: the accumulator of
                /// `StatsAccumulator::with_averaging` for a window of `steps_total` steps of
                /// `dt` under `averaging`, with the kernel's cells (where it has them) and
                /// whether its target was met.
                pub fn to_accumulator(
                    &self,
                    steps_total: u64,
                    averaging: &Averaging,
                    dt: f64,
                ) -> StatsAccumulator {
                    let k = |s: Real, c: Real| s as f64 - c as f64;
                    let mut a = StatsAccumulator::with_averaging(steps_total, averaging, dt);
                    if let Some(c) = a.cells.as_mut() {
                        self.fill_cells(c);
                    }
                    a.target_met = a.target.is_some() && self.target_met != 0;
                    a.count = self.count as u64;
                    for b in 0..N_BATCHES {
                        a.batch_sum[b] = k(self.batch_sum[b], self.batch_sum_c[b]);
                    }
                    a.phidot_sum = k(self.phidot_sum, self.phidot_sum_c);
                    a.origin = [self.origin_x as f64, self.origin_y as f64];
                    a.sx = k(self.sx, self.sx_c);
                    a.sy = k(self.sy, self.sy_c);
                    a.sxx = k(self.sxx, self.sxx_c);
                    a.syy = k(self.syy, self.syy_c);
                    a.sxy = k(self.sxy, self.sxy_c);
                    for i in 0..4 {
                        a.min[i] = self.min[i] as f64;
                        a.max[i] = self.max[i] as f64;
                    }
                    for h in 0..2 {
                        a.y_half_min[h] = self.y_half_min[h] as f64;
                        a.y_half_max[h] = self.y_half_max[h] as f64;
                    }
                    a.foundation_peak = self.foundation_peak as f64;
                    a
                }

                /// The kernel's cells into `c` (whose window and cell length are the run's).
                /// The open cell's extremes come back as the kernel keeps them (±REAL_UNBOUNDED
                /// after a cell closed, where the CPU has ±∞); the step before the window's
                /// first has no angle (NaN, as the CPU's).
                fn fill_cells(&self, c: &mut Cells) {
                    c.open = self.cell_open != 0;
                    c.turns = self.cell_turns;
                    c.last_phi = if self.count == 0 {
                        f64::NAN
                    } else {
                        self.cell_last_phi as f64
                    };
                    c.wv = self.cell_wv as f64 - self.cell_wv_c as f64;
                    c.w = self.cell_w as f64 - self.cell_w_c as f64;
                    c.y_min = self.cell_y_min as f64;
                    c.y_max = self.cell_y_max as f64;
                    c.m = self.cell_m;
                    c.origin = self.cell_origin as f64;
                    c.sum_y = self.cell_sum_y as f64;
                    c.sum_yy = self.cell_sum_yy as f64;
                    c.sum_lag = self.cell_sum_lag as f64;
                    c.sum_jy = self.cell_sum_jy as f64;
                    c.y_last = self.cell_y_last as f64;
                    c.sum_amp = self.cell_sum_amp as f64;
                    c.sum_jamp = self.cell_sum_jamp as f64;
                }
            }

            impl Default for GpuStats {
                fn default() -> Self {
                    Self::new()
                }
            }
        }
    };
}

define_layouts!(
    /// The f32 layouts (`alias real = f32;`).
    single,
    f32,
    "f32"
);
define_layouts!(
    /// The f64 layouts (`alias real = f64;`, needs `wgpu::Features::SHADER_F64`).
    double,
    f64,
    "f64"
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::gpu::{shader_source, Precision};
    use wgpu::naga;

    /// (member name, offset) of every member and the size of struct `name` in the parsed module.
    fn wgsl_struct(module: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
        for (_, ty) in module.types.iter() {
            if ty.name.as_deref() == Some(name) {
                if let naga::TypeInner::Struct { members, span } = &ty.inner {
                    let m = members
                        .iter()
                        .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                        .collect();
                    return (m, *span);
                }
            }
        }
        panic!("struct {name} not found in the WGSL module");
    }

    fn compare(
        module: &naga::Module,
        name: &str,
        rust: &[(&str, usize)],
        rust_size: usize,
        precision: &str,
    ) {
        let (wgsl, size) = wgsl_struct(module, name);
        let wgsl_names: Vec<&str> = wgsl.iter().map(|(n, _)| n.as_str()).collect();
        let rust_names: Vec<&str> = rust.iter().map(|(n, _)| *n).collect();
        assert_eq!(
            wgsl_names, rust_names,
            "{precision} {name}: member names/order differ"
        );
        for ((n, wo), (_, ro)) in wgsl.iter().zip(rust) {
            assert_eq!(
                *wo as usize, *ro,
                "{precision} {name}.{n}: WGSL offset {wo} vs Rust offset {ro}"
            );
        }
        assert_eq!(
            size as usize, rust_size,
            "{precision} {name}: WGSL size {size} vs Rust size {rust_size}"
        );
    }

    #[test]
    fn wgsl_and_rust_layouts_agree_for_both_precisions() {
        for (precision, columns, layers) in [
            (Precision::F32, 5, 4),
            (Precision::F64, 5, 4),
            (Precision::F64, 8, 8),
        ] {
            let src = shader_source(precision, columns, layers);
            let module = naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| {
                panic!(
                    "{precision:?} shader does not parse:\n{}",
                    e.emit_to_string(&src)
                )
            });
            let p = format!("{precision:?}");
            // The same three structs from the module of the precision at hand.
            macro_rules! compare_structs {
                ($m:ident) => {{
                    use $m::*;
                    compare(
                        &module,
                        "GpuParams",
                        GpuParams::FIELDS,
                        std::mem::size_of::<GpuParams>(),
                        &p,
                    );
                    compare(
                        &module,
                        "GpuRun",
                        GpuRun::FIELDS,
                        std::mem::size_of::<GpuRun>(),
                        &p,
                    );
                    compare(
                        &module,
                        "GpuStats",
                        GpuStats::FIELDS,
                        std::mem::size_of::<GpuStats>(),
                        &p,
                    );
                }};
            }
            match precision {
                Precision::F32 => compare_structs!(single),
                Precision::F64 => compare_structs!(double),
            }
        }
    }

    /// Every generated form: both precisions, unrolled (sums in storage) and loop form (a
    /// private copy of the sums), the generic kernel and one with every batch code fixed.
    #[test]
    fn both_variants_pass_naga_validation_with_f64_capability() {
        use crate::engine::gpu::abi::{self, BatchCodes};
        use crate::engine::gpu::{shader_source_form, KernelForm};
        let fixed = BatchCodes {
            scheme: abi::SCHEME_IMPLICIT,
            drive: abi::DRIVE_MOTOR,
            contact_law: abi::CONTACT_PAPER,
            has_feed: 1,
            linear_elastic: 1,
        };
        for precision in [Precision::F32, Precision::F64] {
            for unrolled in [true, false] {
                for (codes, cells) in [
                    (BatchCodes::VARIES, false),
                    (fixed, false),
                    (BatchCodes::VARIES, true),
                    (fixed, true),
                ] {
                    let form = KernelForm {
                        unrolled,
                        averaging: true,
                        cells,
                        codes,
                    };
                    let src = shader_source_form(precision, 5, 4, form);
                    let module = naga::front::wgsl::parse_str(&src).expect("parses");
                    let caps =
                        naga::valid::Capabilities::default() | naga::valid::Capabilities::FLOAT64;
                    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
                        .validate(&module)
                        .unwrap_or_else(|e| {
                            panic!("{precision:?} {form:?}: {}", e.emit_to_string(&src))
                        });
                    let private = src.contains("let sums = &private_sums;");
                    assert_eq!(private, !unrolled, "{form:?}: the sums' storage");
                }
            }
        }
    }

    #[test]
    fn accumulator_round_trip_keeps_the_empty_state() {
        use crate::engine::averaging::Window;
        let flat = Averaging::default();
        let a = single::GpuStats::new().to_accumulator(100, &flat, 1e-3);
        assert_eq!(a, StatsAccumulator::new(100));
        let a = double::GpuStats::new().to_accumulator(100, &flat, 1e-3);
        assert_eq!(a, StatsAccumulator::new(100));
        // With cells and a target: the empty cells of `with_averaging` (Debug, so that the
        // NaN angle of "no step yet" compares equal).
        let cells = Averaging {
            window: Window::Taper,
            tolerance: 1e-4,
            t_min: 0.05,
            cell_turns: 3,
            ..flat
        };
        let want = format!("{:?}", StatsAccumulator::with_averaging(100, &cells, 1e-3));
        let a = single::GpuStats::new().to_accumulator(100, &cells, 1e-3);
        assert_eq!(format!("{a:?}"), want);
        let a = double::GpuStats::new().to_accumulator(100, &cells, 1e-3);
        assert_eq!(format!("{a:?}"), want);
        // A met target comes back only where the run has one.
        let mut met = double::GpuStats::new();
        met.target_met = 1;
        assert!(met.to_accumulator(100, &cells, 1e-3).target_met);
        assert!(!met.to_accumulator(100, &flat, 1e-3).target_met);
    }
}
