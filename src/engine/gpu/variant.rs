//! The two precisions as one generic engine: [`Variant`] ties a precision to its host structs
//! (`layout::single`, `layout::double`) and converts between them and the f64 world (the
//! protocol's [`Plan`], the instances' parameters, the statistics read back).

use super::abi::{BatchCodes, CODE_VARIES};
use super::layout;
use super::{CodeOverride, GpuInstance, Plan, Precision, SolverCounts};
use crate::engine::stats::StatsAccumulator;
use bytemuck::Pod;

/// A precision variant: its host structs and their conversions.
pub(super) trait Variant {
    type Real: Pod;
    type Params: Pod;
    type Run: Pod;
    type Stats: Pod;
    const PRECISION: Precision;
    fn real(v: f64) -> Self::Real;
    fn to_f64(r: Self::Real) -> f64;
    fn params(i: &GpuInstance) -> Self::Params;
    /// The codes of one instance as `abi::BatchCodes` (scheme CODE_VARIES: it is the run's).
    fn codes(p: &Self::Params) -> BatchCodes;
    /// Replace the contact-law and drive codes (tests of the kernel's unknown-code arms).
    fn override_codes(p: &mut Self::Params, codes: &CodeOverride);
    fn run(plan: &Plan, n_instances: u32, first_step: u32, step_count: u32) -> Self::Run;
    fn stats_init() -> Self::Stats;
    fn status(s: &Self::Stats) -> u32;
    fn counts(s: &Self::Stats) -> SolverCounts;
    fn loop_cut(s: &Self::Stats) -> bool;
    /// The step after which averaging began, when steady state was detected before the cap.
    fn settle_end(s: &Self::Stats) -> Option<u32>;
    /// The accumulator of the run's averaging window (`Plan::window` steps under
    /// `Plan::averaging`), filled with the kernel's sums.
    fn accumulator(s: &Self::Stats, plan: &Plan) -> StatsAccumulator;
}

macro_rules! variant {
    ($name:ident, $m:ident, $prec:expr) => {
        pub(super) struct $name;
        impl Variant for $name {
            type Real = layout::$m::Real;
            type Params = layout::$m::GpuParams;
            type Run = layout::$m::GpuRun;
            type Stats = layout::$m::GpuStats;
            const PRECISION: Precision = $prec;
            fn real(v: f64) -> Self::Real {
                v as Self::Real
            }
            fn to_f64(r: Self::Real) -> f64 {
                r as f64
            }
            fn params(i: &GpuInstance) -> Self::Params {
                layout::$m::GpuParams::new(&i.params, i.omega_ss, i.phi0)
            }
            fn codes(p: &Self::Params) -> BatchCodes {
                BatchCodes {
                    scheme: CODE_VARIES,
                    drive: p.drive,
                    contact_law: p.contact_law,
                    has_feed: p.has_feed,
                    linear_elastic: u32::from(p.exponent == 1.0),
                }
            }
            fn override_codes(p: &mut Self::Params, codes: &CodeOverride) {
                if let Some(c) = codes.contact_law {
                    p.contact_law = c;
                }
                if let Some(c) = codes.drive {
                    p.drive = c;
                }
            }
            fn run(plan: &Plan, n_instances: u32, first_step: u32, step_count: u32) -> Self::Run {
                layout::$m::GpuRun {
                    dt: plan.dt as Self::Real,
                    unit: 1.0,
                    steady_velocity_abs: plan.steady.velocity_abs as Self::Real,
                    steady_velocity_rel: plan.steady.velocity_rel as Self::Real,
                    steady_amp_rel: plan.steady.amp_rel as Self::Real,
                    tolerance: plan.averaging.tolerance as Self::Real,
                    rel_tolerance: plan.averaging.rel_tolerance as Self::Real,
                    n_instances,
                    first_step,
                    step_count,
                    n_settle: plan.n_settle,
                    n_total: plan.n_total,
                    window_steps: plan.window,
                    flags: plan.flags,
                    scheme: plan.scheme,
                    settle_window_steps: plan.settle_window,
                    window: plan.window_code,
                    cell_turns: plan.averaging.cell_turns.max(1),
                    has_target: u32::from(plan.averaging.has_target()),
                    min_count: plan.min_count(),
                    steady_sub_windows: plan.steady.sub_windows,
                }
            }
            fn stats_init() -> Self::Stats {
                layout::$m::GpuStats::new()
            }
            fn status(s: &Self::Stats) -> u32 {
                s.status
            }
            fn settle_end(s: &Self::Stats) -> Option<u32> {
                (s.settle_end != 0).then_some(s.settle_end)
            }
            fn loop_cut(s: &Self::Stats) -> bool {
                s.loop_cut != 0
            }
            fn counts(s: &Self::Stats) -> SolverCounts {
                SolverCounts {
                    solves: s.solves as u64,
                    passes: s.passes as u64,
                    fallbacks: s.fallbacks as u64,
                }
            }
            fn accumulator(s: &Self::Stats, plan: &Plan) -> StatsAccumulator {
                s.to_accumulator(plan.window as u64, &plan.averaging, plan.dt)
            }
        }
    };
}

variant!(Single, single, Precision::F32);
variant!(Double, double, Precision::F64);
