// Precision prelude of the f64 kernel: prepended to the kernel by
// `vibromap::engine::gpu::shader_source` (see docs/GPU.md). Needs wgpu::Features::SHADER_F64
// (naga knows no `enable f64;` directive; f64 is gated by the device feature alone).
//
// SPIR-V's GLSL.std.450 sin/cos/pow/exp/log are 32-bit only, so this file never calls them on
// f64: sin/cos use Cody–Waite reduction by π/2 (fdlibm's 33-bit + tail split of π/2) and
// fdlibm's __kernel_sin/__kernel_cos polynomials on [-π/4, π/4] (max abs error 2.2e-16 on
// [-1, 7.5], measured against libm); exp is fdlibm's e_exp.c (reduction by ln 2 in two parts, a
// degree-5 minimax polynomial, scaling by ldexp). pow for an exponent other than 1, 1.5 or 2 is
// computed in f32 (documented limitation).

alias real = f64;

const REAL_IS_F64: bool = true;

const TAU: real = 6.283185307179586;

/// The precision's machine epsilon (f64::EPSILON): the column solve's tolerances
/// (src/model/column_solve.rs uses f64::EPSILON) scale with it.
const REAL_EPSILON: real = 2.220446049250313e-16;

/// Stands for +∞ as the open upper bound of a column-solve unknown (f64::INFINITY on the CPU):
/// naga rejects infinities in constants, and a computed ∞ could be folded by fast-math
/// compilers. Far beyond any force of a non-diverging instance; the solve treats bounds with
/// |b| >= REAL_UNBOUNDED as infinite (column_solve_scale), so the tolerances are the CPU's.
const REAL_UNBOUNDED: real = 1e300;

const SC_INV_PIO2: f64 = 6.36619772367581382433e-01;
const SC_PIO2_1: f64 = 1.57079632673412561417e+00;
const SC_PIO2_1T: f64 = 6.07710050650619224932e-11;

const SC_S1: f64 = -1.66666666666666324348e-01;
const SC_S2: f64 = 8.33333333332248946124e-03;
const SC_S3: f64 = -1.98412698298579493134e-04;
const SC_S4: f64 = 2.75573137070700676789e-06;
const SC_S5: f64 = -2.50507602534068634195e-08;
const SC_S6: f64 = 1.58969099521155010221e-10;

const SC_C1: f64 = 4.16666666666666019037e-02;
const SC_C2: f64 = -1.38888888888741095749e-03;
const SC_C3: f64 = 2.48015872894767294178e-05;
const SC_C4: f64 = -2.75573143513906633035e-07;
const SC_C5: f64 = 2.08757232129817482790e-09;
const SC_C6: f64 = -1.13596475577881948265e-11;

fn real_kernel_sin(x: f64) -> f64 {
    let z = x * x;
    let v = z * x;
    let r = SC_S2 + z * (SC_S3 + z * (SC_S4 + z * (SC_S5 + z * SC_S6)));
    return x + v * (SC_S1 + z * r);
}

fn real_kernel_cos(x: f64) -> f64 {
    let z = x * x;
    let r = z * (SC_C1 + z * (SC_C2 + z * (SC_C3 + z * (SC_C4 + z * (SC_C5 + z * SC_C6)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    return w + (((1.0 - w) - hz) + z * r);
}

/// (sin x, cos x).
fn real_sin_cos(x: f64) -> vec2<f64> {
    let n = floor(x * SC_INV_PIO2 + 0.5);
    let y = (x - n * SC_PIO2_1) - n * SC_PIO2_1T;
    let s = real_kernel_sin(y);
    let c = real_kernel_cos(y);
    switch u32(i32(n) & 3) {
        case 0u: { return vec2<f64>(s, c); }
        case 1u: { return vec2<f64>(c, -s); }
        case 2u: { return vec2<f64>(-s, -c); }
        default: { return vec2<f64>(-c, s); }
    }
}

const EXP_LN2_HI: f64 = 6.93147180369123816490e-01;
const EXP_LN2_LO: f64 = 1.90821492927058770002e-10;
const EXP_INV_LN2: f64 = 1.44269504088896338700e+00;
const EXP_P1: f64 = 1.66666666666666019037e-01;
const EXP_P2: f64 = -2.77777777770155933842e-03;
const EXP_P3: f64 = 6.61375632143793436117e-05;
const EXP_P4: f64 = -1.65339022054652515390e-06;
const EXP_P5: f64 = 4.13813679705723846039e-08;

/// e^x for x <= 709 (the averaging taper's weight calls it with x <= -4): fdlibm's e_exp.c,
/// x = k ln 2 + r with |r| <= ln 2 / 2, e^r from the rational approximation R(r²), 2^k by
/// ldexp; 0 below -745 (where e^x is below the smallest subnormal). About 1 ulp.
fn real_exp(x: f64) -> f64 {
    if x < -745.0 {
        return 0.0;
    }
    let k = floor(x * EXP_INV_LN2 + 0.5);
    let hi = x - k * EXP_LN2_HI;
    let lo = k * EXP_LN2_LO;
    let r = hi - lo;
    let t = r * r;
    let c = r - t * (EXP_P1 + t * (EXP_P2 + t * (EXP_P3 + t * (EXP_P4 + t * EXP_P5))));
    let y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
    return ldexp(y, i32(k));
}

/// x^e for x > 0 (contact law with exponent != 1; e == 1 never gets here).
fn real_pow(x: f64, e: f64) -> f64 {
    if e == 2.0 {
        return x * x;
    }
    if e == 1.5 {
        return x * sqrt(x);
    }
    // No 64-bit pow in SPIR-V: f32 (relative error ~1e-7).
    return f64(pow(f32(x), f32(e)));
}

/// Not NaN and not ±∞, decided on the bits of the value narrowed to f32 (comparisons may be
/// folded by fast-math compilers, and bitcast to a 64-bit integer would need SHADER_INT64).
/// Finite values beyond f32's range (3.4e38) count as non-finite; the kernel only asks about
/// quantities whose divergence bound is far below that.
fn real_is_finite(x: f64) -> bool {
    return (bitcast<u32>(f32(x)) & 0x7f800000u) != 0x7f800000u;
}
