// Precision prelude of the f32 kernel: prepended to the kernel by
// `vibromap::engine::gpu::shader_source` (see docs/GPU.md).
//
// sin/cos are computed here rather than with the builtins, whose Vulkan accuracy is only an
// absolute 2^-11 on [-π, π]: Cody–Waite reduction by π/2 (three-part constant, every product
// exact for the arguments the kernel sees) and Cephes' minimax polynomials on [-π/4, π/4],
// about 1 ulp.

alias real = f32;

const REAL_IS_F64: bool = false;

const TAU: real = 6.283185307179586;

/// The precision's machine epsilon (f32::EPSILON): the column solve's tolerances
/// (src/model/column_solve.rs uses f64::EPSILON) scale with it.
const REAL_EPSILON: real = 1.1920928955078125e-7;

/// Stands for +∞ as the open upper bound of a column-solve unknown (f64::INFINITY on the CPU):
/// naga rejects infinities in constants, and a computed ∞ could be folded by fast-math
/// compilers. Far beyond any force of a non-diverging instance; the solve treats bounds with
/// |b| >= REAL_UNBOUNDED as infinite (column_solve_scale), so the tolerances are the CPU's.
const REAL_UNBOUNDED: real = 1e30;

const SC_INV_PIO2: f32 = 0.6366197723675814;
const SC_PIO2_1: f32 = 1.5703125;
const SC_PIO2_2: f32 = 4.837512969970703125e-4;
const SC_PIO2_3: f32 = 7.54978995489188216e-8;

fn real_kernel_sin(x: f32) -> f32 {
    let z = x * x;
    return ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * x + x;
}

fn real_kernel_cos(x: f32) -> f32 {
    let z = x * x;
    return ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z
        - 0.5 * z + 1.0;
}

/// (sin x, cos x).
fn real_sin_cos(x: f32) -> vec2<f32> {
    let n = floor(x * SC_INV_PIO2 + 0.5);
    let y = ((x - n * SC_PIO2_1) - n * SC_PIO2_2) - n * SC_PIO2_3;
    let s = real_kernel_sin(y);
    let c = real_kernel_cos(y);
    switch u32(i32(n) & 3) {
        case 0u: { return vec2<f32>(s, c); }
        case 1u: { return vec2<f32>(c, -s); }
        case 2u: { return vec2<f32>(-s, -c); }
        default: { return vec2<f32>(-c, s); }
    }
}

/// x^e for x > 0 (contact law with exponent != 1; e == 1 never gets here).
fn real_pow(x: f32, e: f32) -> f32 {
    if e == 2.0 {
        return x * x;
    }
    if e == 1.5 {
        return x * sqrt(x);
    }
    return pow(x, e);
}

/// e^x (the averaging taper's weight, x <= -4): the builtin, whose Vulkan accuracy is
/// 3 + 2|x| ulp, a relative 1e-5 at the taper's steepest weights that still count (x ≈ -40),
/// where a weight's error moves a cell's mean by far less than the cells' spread.
fn real_exp(x: f32) -> f32 {
    return exp(x);
}

/// Not NaN and not ±∞, decided on the bits (comparisons may be folded by fast-math compilers).
fn real_is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}
