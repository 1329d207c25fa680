//! The number type the model's implicit step is written in: one f64 (the scalar reference), or
//! several instances' f64s side by side ([`F64x4`], four instances per instruction stream), or,
//! as an opt-in lower precision, eight instances' f32s ([`F32x8`]).
//!
//! Every operation of [`Lane`] acts on each lane alone and exactly as the scalar operation of
//! the same name acts on an f64 (IEEE add, subtract, multiply, divide, square root; no fused
//! multiply–add; sine, cosine and powers lane by lane through the scalar `libm` calls). So a
//! lane of a step written generically over `L: Lane` computes bit for bit what the `f64`
//! instance of the same step computes for that lane's instance: there is one source for the
//! physics, and the lanes equal the reference exactly (`tests/it/cpu_lanes.rs`).
//!
//! Branches that depend on a lane's values are written as masks and [`Lane::select`]; branches
//! on what every lane of a group shares (the contact law, the drive, the feed's shape) stay
//! ordinary `if`s. For `f64` a mask is a `bool` and `select` an `if`, so the scalar reference
//! reads and runs as before.
//!
//! [`F32x8`] is the exception to "bit for bit": its lanes compute the same operations in f32
//! (the interface stays in f64: constants and states are rounded to f32 on the way in, and
//! read back exactly), so it agrees with the reference statistically, as the GPU's f32 kernel
//! does (docs/VALIDATION.md, "CPU f32 lanes").

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// One or several f64 lanes; see the module documentation.
pub trait Lane:
    Copy
    + Default
    + Debug
    + PartialEq
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
{
    /// One boolean per lane.
    type Mask: Copy + Debug + Default + PartialEq + Send + Sync + 'static;
    /// How many instances side by side.
    const LANES: usize;
    /// The machine epsilon of the lanes' arithmetic (f64's, or f32's for [`F32x8`]), for
    /// tolerances that must lie beyond the round-off of a computation.
    const EPSILON: f64;

    fn splat(v: f64) -> Self;
    /// Lane i is `f(i)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    fn lane(self, i: usize) -> f64;
    fn set_lane(&mut self, i: usize, v: f64);

    fn lgt(self, o: Self) -> Self::Mask;
    fn llt(self, o: Self) -> Self::Mask;
    fn lle(self, o: Self) -> Self::Mask;
    fn lge(self, o: Self) -> Self::Mask;
    fn leq(self, o: Self) -> Self::Mask;
    /// `m ? a : b`, lane by lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;

    fn mask(b: bool) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn or(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    fn not(a: Self::Mask) -> Self::Mask;
    fn any(m: Self::Mask) -> bool;
    fn all(m: Self::Mask) -> bool;
    /// How many lanes are set.
    fn count(m: Self::Mask) -> u32;
    fn mask_lane(m: Self::Mask, i: usize) -> bool;

    /// `if self > o { self } else { o }` (written so, for the scalar and the lanes alike).
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        Self::select(self.lgt(o), self, o)
    }
    /// `if self < o { self } else { o }`.
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        Self::select(self.llt(o), self, o)
    }
    fn abs(self) -> Self;
    /// Finite (neither infinite nor NaN), as `f64::is_finite`.
    fn is_finite(self) -> Self::Mask;
    fn sqrt(self) -> Self;
    /// `f64::sin_cos` of every lane.
    fn sin_cos(self) -> (Self, Self);
    /// `f64::powf` of every lane.
    fn powf(self, e: Self) -> Self;
}

impl Lane for f64 {
    type Mask = bool;
    const LANES: usize = 1;
    const EPSILON: f64 = f64::EPSILON;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline(always)]
    fn lane(self, _: usize) -> f64 {
        self
    }
    #[inline(always)]
    fn set_lane(&mut self, _: usize, v: f64) {
        *self = v;
    }
    #[inline(always)]
    fn lgt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn llt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn lle(self, o: Self) -> bool {
        self <= o
    }
    #[inline(always)]
    fn lge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn leq(self, o: Self) -> bool {
        self == o
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn mask(b: bool) -> bool {
        b
    }
    #[inline(always)]
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    #[inline(always)]
    fn or(a: bool, b: bool) -> bool {
        a | b
    }
    #[inline(always)]
    fn not(a: bool) -> bool {
        !a
    }
    #[inline(always)]
    fn any(m: bool) -> bool {
        m
    }
    #[inline(always)]
    fn all(m: bool) -> bool {
        m
    }
    #[inline(always)]
    fn count(m: bool) -> u32 {
        m as u32
    }
    #[inline(always)]
    fn mask_lane(m: bool, _: usize) -> bool {
        m
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        f64::powf(self, e)
    }
}

/// Four f64 lanes (`wide::f64x4`: one AVX register where the build targets AVX, two SSE2
/// registers otherwise). A mask is an f64x4 with every bit of a set lane set.
pub type F64x4 = wide::f64x4;

#[inline(always)]
fn ones() -> F64x4 {
    F64x4::splat(f64::from_bits(u64::MAX))
}

impl Lane for F64x4 {
    type Mask = F64x4;
    const LANES: usize = 4;
    const EPSILON: f64 = f64::EPSILON;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        F64x4::splat(v)
    }
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        F64x4::from(std::array::from_fn::<f64, 4, _>(f))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.as_array_ref()[i]
    }
    #[inline(always)]
    fn set_lane(&mut self, i: usize, v: f64) {
        self.as_array_mut()[i] = v;
    }
    #[inline(always)]
    fn lgt(self, o: Self) -> Self {
        wide::CmpGt::cmp_gt(self, o)
    }
    #[inline(always)]
    fn llt(self, o: Self) -> Self {
        wide::CmpLt::cmp_lt(self, o)
    }
    #[inline(always)]
    fn lle(self, o: Self) -> Self {
        wide::CmpLe::cmp_le(self, o)
    }
    #[inline(always)]
    fn lge(self, o: Self) -> Self {
        wide::CmpGe::cmp_ge(self, o)
    }
    #[inline(always)]
    fn leq(self, o: Self) -> Self {
        wide::CmpEq::cmp_eq(self, o)
    }
    #[inline(always)]
    fn select(m: Self, a: Self, b: Self) -> Self {
        m.blend(a, b)
    }
    #[inline(always)]
    fn mask(b: bool) -> Self {
        if b {
            ones()
        } else {
            F64x4::splat(0.0)
        }
    }
    #[inline(always)]
    fn and(a: Self, b: Self) -> Self {
        a & b
    }
    #[inline(always)]
    fn or(a: Self, b: Self) -> Self {
        a | b
    }
    #[inline(always)]
    fn not(a: Self) -> Self {
        a ^ ones()
    }
    #[inline(always)]
    fn any(m: Self) -> bool {
        m.any()
    }
    #[inline(always)]
    fn all(m: Self) -> bool {
        m.all()
    }
    #[inline(always)]
    fn count(m: Self) -> u32 {
        m.move_mask().count_ones()
    }
    #[inline(always)]
    fn mask_lane(m: Self, i: usize) -> bool {
        m.move_mask() & (1 << i) != 0
    }
    #[inline(always)]
    fn abs(self) -> Self {
        F64x4::abs(self)
    }
    #[inline(always)]
    fn is_finite(self) -> Self {
        // |x| < ∞ is false for ±∞ and NaN, true otherwise.
        wide::CmpLt::cmp_lt(F64x4::abs(self), F64x4::splat(f64::INFINITY))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        F64x4::sqrt(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let a = self.to_array();
        let sc: [(f64, f64); 4] = std::array::from_fn(|i| a[i].sin_cos());
        (
            F64x4::from(std::array::from_fn::<f64, 4, _>(|i| sc[i].0)),
            F64x4::from(std::array::from_fn::<f64, 4, _>(|i| sc[i].1)),
        )
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        let (a, e) = (self.to_array(), e.to_array());
        F64x4::from(std::array::from_fn::<f64, 4, _>(|i| a[i].powf(e[i])))
    }
}

/// Four f64 lanes as a plain aligned array, every operation written lane by lane: what the
/// compiler vectorises to the CPU's widest registers where the code is compiled for them (the
/// AVX2 copy of the lane engine, `engine::cpu`), since `wide` chooses its instructions when the
/// crate is compiled. The same IEEE operations as [`F64x4`], lane by lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct F64x4a(pub [f64; 4]);

/// A mask of [`F64x4a`]: every bit of a set lane set.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct M64x4(pub [u64; 4]);

macro_rules! lanewise_op {
    ($tr:ident, $f:ident, $op:tt, $tra:ident, $fa:ident) => {
        impl std::ops::$tr for F64x4a {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                F64x4a([a[0] $op b[0], a[1] $op b[1], a[2] $op b[2], a[3] $op b[3]])
            }
        }
        impl std::ops::$tra for F64x4a {
            #[inline(always)]
            fn $fa(&mut self, o: Self) {
                *self = std::ops::$tr::$f(*self, o);
            }
        }
    };
}
lanewise_op!(Add, add, +, AddAssign, add_assign);
lanewise_op!(Sub, sub, -, SubAssign, sub_assign);
lanewise_op!(Mul, mul, *, MulAssign, mul_assign);
lanewise_op!(Div, div, /, DivAssign, div_assign);

impl std::ops::Neg for F64x4a {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let a = self.0;
        F64x4a([-a[0], -a[1], -a[2], -a[3]])
    }
}

#[inline(always)]
fn cmp4(a: [f64; 4], b: [f64; 4], f: impl Fn(f64, f64) -> bool) -> M64x4 {
    let m = |x: bool| if x { u64::MAX } else { 0 };
    M64x4([
        m(f(a[0], b[0])),
        m(f(a[1], b[1])),
        m(f(a[2], b[2])),
        m(f(a[3], b[3])),
    ])
}

#[inline(always)]
fn bits4(m: M64x4, n: M64x4, f: impl Fn(u64, u64) -> u64) -> M64x4 {
    let (a, b) = (m.0, n.0);
    M64x4([f(a[0], b[0]), f(a[1], b[1]), f(a[2], b[2]), f(a[3], b[3])])
}

impl Lane for F64x4a {
    type Mask = M64x4;
    const LANES: usize = 4;
    const EPSILON: f64 = f64::EPSILON;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        F64x4a([v; 4])
    }
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        F64x4a(std::array::from_fn(f))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn set_lane(&mut self, i: usize, v: f64) {
        self.0[i] = v;
    }
    #[inline(always)]
    fn lgt(self, o: Self) -> M64x4 {
        cmp4(self.0, o.0, |a, b| a > b)
    }
    #[inline(always)]
    fn llt(self, o: Self) -> M64x4 {
        cmp4(self.0, o.0, |a, b| a < b)
    }
    #[inline(always)]
    fn lle(self, o: Self) -> M64x4 {
        cmp4(self.0, o.0, |a, b| a <= b)
    }
    #[inline(always)]
    fn lge(self, o: Self) -> M64x4 {
        cmp4(self.0, o.0, |a, b| a >= b)
    }
    #[inline(always)]
    fn leq(self, o: Self) -> M64x4 {
        cmp4(self.0, o.0, |a, b| a == b)
    }
    #[inline(always)]
    fn select(m: M64x4, a: Self, b: Self) -> Self {
        let s =
            |i: usize| f64::from_bits((m.0[i] & a.0[i].to_bits()) | (!m.0[i] & b.0[i].to_bits()));
        F64x4a([s(0), s(1), s(2), s(3)])
    }
    #[inline(always)]
    fn mask(b: bool) -> M64x4 {
        M64x4([if b { u64::MAX } else { 0 }; 4])
    }
    #[inline(always)]
    fn and(a: M64x4, b: M64x4) -> M64x4 {
        bits4(a, b, |x, y| x & y)
    }
    #[inline(always)]
    fn or(a: M64x4, b: M64x4) -> M64x4 {
        bits4(a, b, |x, y| x | y)
    }
    #[inline(always)]
    fn not(a: M64x4) -> M64x4 {
        bits4(a, a, |x, _| !x)
    }
    #[inline(always)]
    fn any(m: M64x4) -> bool {
        (m.0[0] | m.0[1] | m.0[2] | m.0[3]) != 0
    }
    #[inline(always)]
    fn all(m: M64x4) -> bool {
        (m.0[0] & m.0[1] & m.0[2] & m.0[3]) == u64::MAX
    }
    #[inline(always)]
    fn count(m: M64x4) -> u32 {
        m.0.iter().map(|&x| (x & 1) as u32).sum()
    }
    #[inline(always)]
    fn mask_lane(m: M64x4, i: usize) -> bool {
        m.0[i] != 0
    }
    #[inline(always)]
    fn abs(self) -> Self {
        let a = self.0;
        F64x4a([a[0].abs(), a[1].abs(), a[2].abs(), a[3].abs()])
    }
    #[inline(always)]
    fn is_finite(self) -> M64x4 {
        Lane::llt(Lane::abs(self), Self::splat(f64::INFINITY))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let a = self.0;
        F64x4a([a[0].sqrt(), a[1].sqrt(), a[2].sqrt(), a[3].sqrt()])
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let sc: [(f64, f64); 4] = std::array::from_fn(|i| self.0[i].sin_cos());
        (
            F64x4a(std::array::from_fn(|i| sc[i].0)),
            F64x4a(std::array::from_fn(|i| sc[i].1)),
        )
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        F64x4a(std::array::from_fn(|i| self.0[i].powf(e.0[i])))
    }
}

/// `[e(0), e(1), …, e(7)]` with `$i` the lane index: written out, so that the vectoriser makes
/// one 256-bit instruction (two 128-bit ones at the baseline target) of the eight.
macro_rules! lanes8 {
    ($i:ident => $e:expr) => {
        [
            {
                let $i = 0;
                $e
            },
            {
                let $i = 1;
                $e
            },
            {
                let $i = 2;
                $e
            },
            {
                let $i = 3;
                $e
            },
            {
                let $i = 4;
                $e
            },
            {
                let $i = 5;
                $e
            },
            {
                let $i = 6;
                $e
            },
            {
                let $i = 7;
                $e
            },
        ]
    };
}

/// Eight f32 lanes as a plain aligned array, every operation lane by lane (as [`F64x4a`]: one
/// AVX2 register in the AVX2 copy of the lane engine). The opt-in reduced precision of the CPU
/// engine (`--precision f32`): its lanes are IEEE f32 operations, so they do *not* equal the
/// f64 reference bit for bit; `Lane`'s f64 interface rounds to f32 (`splat`, `set_lane`,
/// `from_fn`) and reads back exactly (`lane`). Sine, cosine and powers are taken in f64 lane by
/// lane and rounded (the f32 error is the rounding of their result only).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct F32x8(pub [f32; 8]);

/// A mask of [`F32x8`]: every bit of a set lane set.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct M32x8(pub [u32; 8]);

macro_rules! lanewise_op8 {
    ($tr:ident, $f:ident, $op:tt, $tra:ident, $fa:ident) => {
        impl std::ops::$tr for F32x8 {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let (a, b) = (self.0, o.0);
                F32x8(lanes8!(i => a[i] $op b[i]))
            }
        }
        impl std::ops::$tra for F32x8 {
            #[inline(always)]
            fn $fa(&mut self, o: Self) {
                *self = std::ops::$tr::$f(*self, o);
            }
        }
    };
}
lanewise_op8!(Add, add, +, AddAssign, add_assign);
lanewise_op8!(Sub, sub, -, SubAssign, sub_assign);
lanewise_op8!(Mul, mul, *, MulAssign, mul_assign);
lanewise_op8!(Div, div, /, DivAssign, div_assign);

impl std::ops::Neg for F32x8 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let a = self.0;
        F32x8(lanes8!(i => -a[i]))
    }
}

#[inline(always)]
fn cmp8(a: [f32; 8], b: [f32; 8], f: impl Fn(f32, f32) -> bool) -> M32x8 {
    M32x8(lanes8!(i => if f(a[i], b[i]) { u32::MAX } else { 0 }))
}

#[inline(always)]
fn bits8(m: M32x8, n: M32x8, f: impl Fn(u32, u32) -> u32) -> M32x8 {
    let (a, b) = (m.0, n.0);
    M32x8(lanes8!(i => f(a[i], b[i])))
}

impl Lane for F32x8 {
    type Mask = M32x8;
    const LANES: usize = 8;
    const EPSILON: f64 = f32::EPSILON as f64;

    #[inline(always)]
    fn splat(v: f64) -> Self {
        F32x8([v as f32; 8])
    }
    #[inline(always)]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        F32x8(std::array::from_fn(|i| f(i) as f32))
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        self.0[i] as f64
    }
    #[inline(always)]
    fn set_lane(&mut self, i: usize, v: f64) {
        self.0[i] = v as f32;
    }
    #[inline(always)]
    fn lgt(self, o: Self) -> M32x8 {
        cmp8(self.0, o.0, |a, b| a > b)
    }
    #[inline(always)]
    fn llt(self, o: Self) -> M32x8 {
        cmp8(self.0, o.0, |a, b| a < b)
    }
    #[inline(always)]
    fn lle(self, o: Self) -> M32x8 {
        cmp8(self.0, o.0, |a, b| a <= b)
    }
    #[inline(always)]
    fn lge(self, o: Self) -> M32x8 {
        cmp8(self.0, o.0, |a, b| a >= b)
    }
    #[inline(always)]
    fn leq(self, o: Self) -> M32x8 {
        cmp8(self.0, o.0, |a, b| a == b)
    }
    #[inline(always)]
    fn select(m: M32x8, a: Self, b: Self) -> Self {
        let (m, a, b) = (m.0, a.0, b.0);
        F32x8(lanes8!(i => f32::from_bits((m[i] & a[i].to_bits()) | (!m[i] & b[i].to_bits()))))
    }
    #[inline(always)]
    fn mask(b: bool) -> M32x8 {
        M32x8([if b { u32::MAX } else { 0 }; 8])
    }
    #[inline(always)]
    fn and(a: M32x8, b: M32x8) -> M32x8 {
        bits8(a, b, |x, y| x & y)
    }
    #[inline(always)]
    fn or(a: M32x8, b: M32x8) -> M32x8 {
        bits8(a, b, |x, y| x | y)
    }
    #[inline(always)]
    fn not(a: M32x8) -> M32x8 {
        bits8(a, a, |x, _| !x)
    }
    #[inline(always)]
    fn any(m: M32x8) -> bool {
        m.0.iter().fold(0, |acc, &x| acc | x) != 0
    }
    #[inline(always)]
    fn all(m: M32x8) -> bool {
        m.0.iter().fold(u32::MAX, |acc, &x| acc & x) == u32::MAX
    }
    #[inline(always)]
    fn count(m: M32x8) -> u32 {
        m.0.iter().map(|&x| x & 1).sum()
    }
    #[inline(always)]
    fn mask_lane(m: M32x8, i: usize) -> bool {
        m.0[i] != 0
    }
    #[inline(always)]
    fn abs(self) -> Self {
        let a = self.0;
        F32x8(lanes8!(i => a[i].abs()))
    }
    #[inline(always)]
    fn is_finite(self) -> M32x8 {
        Lane::llt(Lane::abs(self), Self::splat(f64::INFINITY))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let a = self.0;
        F32x8(lanes8!(i => a[i].sqrt()))
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let sc: [(f64, f64); 8] = std::array::from_fn(|i| (self.0[i] as f64).sin_cos());
        (
            F32x8(std::array::from_fn(|i| sc[i].0 as f32)),
            F32x8(std::array::from_fn(|i| sc[i].1 as f32)),
        )
    }
    #[inline(always)]
    fn powf(self, e: Self) -> Self {
        F32x8(std::array::from_fn(|i| {
            (self.0[i] as f64).powf(e.0[i] as f64) as f32
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_lane_operation_is_the_scalar_one() {
        let xs = [0.0, -0.0, 1.5, -2.25, f64::INFINITY, f64::NAN, 1e-300, 3.0];
        for &a in &xs {
            for &b in &xs {
                let (va, vb) = (
                    F64x4::from([a, b, 1.0, -1.0]),
                    F64x4::from([b, a, -1.0, 1.0]),
                );
                let m = va.lgt(vb);
                assert_eq!(<F64x4 as Lane>::mask_lane(m, 0), a > b);
                assert_eq!(<F64x4 as Lane>::mask_lane(va.lle(vb), 1), b <= a);
                let mx = Lane::max(va, vb);
                assert_eq!(mx.lane(0).to_bits(), Lane::max(a, b).to_bits());
                let mn = Lane::min(va, vb);
                assert_eq!(mn.lane(1).to_bits(), Lane::min(b, a).to_bits());
                assert_eq!(
                    <F64x4 as Lane>::mask_lane(Lane::is_finite(va), 0),
                    a.is_finite()
                );
            }
        }
        let v = F64x4::from([0.1, 2.0, 3.0, -7.0]);
        let (s, c) = Lane::sin_cos(v);
        assert_eq!(s.lane(3), (-7.0f64).sin());
        assert_eq!(c.lane(2), 3.0f64.cos());
        assert_eq!(
            <F64x4 as Lane>::count(<F64x4 as Lane>::not(v.lgt(F64x4::splat(1.0)))),
            2
        );
    }

    #[test]
    fn f32_lanes_are_the_f32_operations_lane_by_lane() {
        let xs = [
            0.0f32,
            -0.0,
            1.5,
            -2.25,
            f32::INFINITY,
            f32::NAN,
            1e-30,
            3.0,
        ];
        let a = F32x8(xs);
        let mut r = xs;
        r.reverse();
        let b = F32x8(r);
        let (sum, quot, mx) = (a + b, a / b, Lane::max(a, b));
        let m = a.lgt(b);
        // Equal bits, or both NaN (a NaN's payload may differ between a folded constant and
        // the instruction).
        let same = |x: f32, y: f32| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
        for i in 0..8 {
            assert!(same(sum.0[i], xs[i] + r[i]), "lane {i}");
            assert!(same(quot.0[i], xs[i] / r[i]), "lane {i}");
            let want = if xs[i] > r[i] { xs[i] } else { r[i] };
            assert!(same(mx.0[i], want), "lane {i}");
            assert_eq!(<F32x8 as Lane>::mask_lane(m, i), xs[i] > r[i]);
            assert_eq!(
                <F32x8 as Lane>::mask_lane(Lane::is_finite(a), i),
                xs[i].is_finite()
            );
        }
        // The f64 interface rounds on the way in and reads back exactly.
        let mut v = F32x8::splat(0.1);
        assert_eq!(v.lane(3), 0.1f32 as f64);
        v.set_lane(5, 1.0 + 1e-12);
        assert_eq!(v.lane(5), 1.0);
        assert_eq!(<F32x8 as Lane>::count(v.lgt(F32x8::splat(0.5))), 1);
        assert!(<F32x8 as Lane>::any(v.lgt(F32x8::splat(0.5))));
        assert!(!<F32x8 as Lane>::all(v.lgt(F32x8::splat(0.5))));
        assert!(<F32x8 as Lane>::all(<F32x8 as Lane>::mask(true)));
        assert_eq!(<F32x8 as Lane>::EPSILON, f32::EPSILON as f64);
    }
}
