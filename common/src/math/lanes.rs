//! `exp` and `sincos` in SIMD lanes with exactly the bits of the scalar CORE-MATH calls.
//!
//! A correctly rounded result is unique, so any code that returns it gives
//! CORE-MATH's bits whatever its own steps. Each kernel below computes a
//! result with a proven error bound, and a *rounding test* per lane decides
//! whether every value inside that bound rounds to the same number; if so,
//! that number is the correctly rounded one, and if not (rarely) the lane is
//! recomputed with the scalar call. Lanes outside a kernel's range (huge
//! arguments, NaN) go to the scalar call too. So the lane functions equal
//! the scalar ones on every input, by construction; the tests check it on
//! every dispatch path (`docs/performance.md` section 6 has the proofs' runs
//! and the error analysis in full).
//!
//! The kernels are written once, generic over `super::simd::Simd` (AVX2+FMA
//! with 4 f64 lanes, AVX-512 with 8), `#[inline(always)]`, and compiled
//! inside the `#[target_feature]` functions that [`Path::detect`] picks
//! at run time; IEEE add, multiply, divide, square root and fused
//! multiply-add are correctly rounded per lane exactly as in scalar code.
//! Written by hand because no crate offers correctly rounded lane functions
//! (SLEEF and its ports are 1-ulp, not correctly rounded).
//!
//! - `exp_f32_v`: `f32(exp(x))` for the `original` profile, whose sigmoid
//!   rounds the f64 `exp` of an f32 argument to f32. Only that rounding
//!   matters, so the kernel is plain f64 (a 1024-entry table of 2^(i/1024)
//!   and a degree-2 polynomial, relative error below 2^-37.1) and the test
//!   asks whether both ends of the interval round to the same f32. Checked
//!   on all 2^32 f32 arguments (`every_f32_sigmoid_argument`, ignored; CI
//!   runs a sample of 5.7 million).
//! - `exp_v`: the correctly rounded f64 `exp` (the `corrected` sigmoid and
//!   the CPPN's bipolar sigmoid and Gaussian): a double-double result with
//!   relative error below 2^-65.2, from a 64-entry double-double table of
//!   2^(i/64) and a degree-7 polynomial; the test is CORE-MATH's own
//!   (`fh + (fl - eps) == fh + (fl + eps)`).
//! - `sin_cos_v`: correctly rounded sin and cos for |x| <= 64 (the
//!   domains' headings plus ray angles stay within about 4.5): reduction by
//!   multiples of pi/64 (in three parts, the first product exact), a
//!   128-entry double-double table of sin(j*pi/64) and short polynomials;
//!   absolute error below 2^-68.7, relative below 2^-63.5 for |x| <= pi/128.

// On other architectures only the portable path exists: the kernels are unused there.
#![cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]

use std::sync::atomic::{AtomicU8, Ordering};

use super::simd::Simd;
#[cfg(target_arch = "x86_64")]
use super::simd::{Avx2, Avx512, One};
use super::tables;

/// Adds 1.5 * 2^52: rounds a double of magnitude below 2^51 to an integer
/// (ties to even) whose bits minus this constant's bits are that integer.
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// The tables as doubles (stored by their bits), high and low parts apart for gathers.
const fn dd_parts<const N: usize>(bits: &[(u64, u64); N], low: bool) -> [f64; N] {
    let mut out = [0.0; N];
    let mut i = 0;
    while i < N {
        out[i] = f64::from_bits(if low { bits[i].1 } else { bits[i].0 });
        i += 1;
    }
    out
}
static EXP2_HI: [f64; 64] = dd_parts(&tables::EXP2_64THS, false);
static EXP2_LO: [f64; 64] = dd_parts(&tables::EXP2_64THS, true);
static SIN_HI: [f64; 128] = dd_parts(&tables::SIN_PI_64THS, false);
static SIN_LO: [f64; 128] = dd_parts(&tables::SIN_PI_64THS, true);
const LN2_64: [f64; 3] = [
    f64::from_bits(tables::LN2_64[0]),
    f64::from_bits(tables::LN2_64[1]),
    f64::from_bits(tables::LN2_64[2]),
];
const INV_LN2_64: f64 = f64::from_bits(tables::INV_LN2_64);
const PI_64: [f64; 3] = [
    f64::from_bits(tables::PI_64[0]),
    f64::from_bits(tables::PI_64[1]),
    f64::from_bits(tables::PI_64[2]),
];
const INV_PI_64: f64 = f64::from_bits(tables::INV_PI_64);

/// `a + b` exactly as `(sum, error)` when |a| >= |b| (or a = 0).
#[inline(always)]
fn fast_two_sum<V: Simd>(a: V, b: V) -> (V, V) {
    let s = a.add(b);
    (s, b.sub(s.sub(a)))
}

/// `a * b` exactly as `(product, error)` with a fused multiply-add.
#[inline(always)]
fn two_prod<V: Simd>(a: V, b: V) -> (V, V) {
    let p = a.mul(b);
    (p, a.fma(b, V::splat(0.0).sub(p)))
}

/// The integer nearest `x * scale` (|x * scale| < 2^50), as a double and
/// as the bits of `x * scale + SHIFT`, whose low 52 bits minus SHIFT's are
/// that integer.
#[inline(always)]
fn nearest_integer<V: Simd>(x: V, scale: f64) -> (V, V::I) {
    let z = x.fma(V::splat(scale), V::splat(SHIFT));
    (z.sub(V::splat(SHIFT)), z.bits())
}

/// `(j, 2^e)` for the integer k in `zbits` (from [`nearest_integer`]) with
/// k = 2^b e + j, 0 <= j < 2^b, -1022 <= e <= 1023.
#[inline(always)]
fn split_k<V: Simd>(zbits: V::I, b: u32) -> (V::I, V) {
    let k = V::isub(zbits, V::isplat(SHIFT.to_bits() as i64));
    let j = V::iand(k, V::isplat((1 << b) - 1));
    // (k - j) = 2^b e, so (k - j) << (52 - b) = e << 52 (two's complement).
    let e = V::ishl(V::isub(k, j), 52 - b);
    (j, V::from_bits(V::iadd(e, V::isplat(1023 << 52))))
}

/// Bits of the lanes of `m`, with every lane at or past `n` counted as decided.
#[inline(always)]
fn undecided<V: Simd>(m: V::M, n: usize) -> u32 {
    !V::mask_bits(m) & ((1u32 << n) - 1)
}

/// `f(i)` for each set bit i of `bad`, lowest first: the scalar call for
/// each lane a kernel left undecided.
#[inline(always)]
fn each_lane(mut bad: u32, mut f: impl FnMut(usize)) {
    while bad != 0 {
        f(bad.trailing_zeros() as usize);
        bad &= bad - 1;
    }
}

// ---------------------------------------------------------------- exp, f32 result

/// The f32 kernel clamps its argument to [-110, 100]; past 100,
/// `f32(exp(x))` is +inf (exp(100) = 2.7e43 > f32::MAX).
const EXP_F32_INF_ABOVE: f64 = 100.0;
/// The clamp's lower end: below it, `f32(exp(x))` is +0 (exp(-110) =
/// 1.7e-48, below half the smallest f32 subnormal, 7.0e-46).
const EXP_F32_ZERO_BELOW: f64 = -110.0;
/// Relative half-width of the interval the f32 test checks: the kernel's
/// error is below 2^-37.1 (degree-2 Taylor remainder r^3/6 e^|r| = 2^-37.17
/// on |r| <= ln2/2048 (slightly more: 1024/ln2 is rounded), plus at most
/// 5 * 2^-53 from the table's rounding, the reduction, Horner's and the
/// scaling's roundings), so 2^-36 holds with a margin of 2.1; a lane fails
/// the test with probability about 2^24 * 2 * 2^-36 = 2^-11. (With a
/// 64-entry table the kernel needed degree 4 for 2^-42; the 1024-entry
/// table, 8 KB, takes two multiply-adds off every lane's dependency chain.)
const EXP_F32_EPS: f64 = 1.0 / (1u64 << 36) as f64;

/// `2^(i/1024)`, i = 0..1024, rounded: the f32 kernel's table.
static EXP2_1024: [f64; 1024] = {
    let mut out = [0.0; 1024];
    let mut i = 0;
    while i < 1024 {
        out[i] = f64::from_bits(tables::EXP2_1024THS[i]);
        i += 1;
    }
    out
};
/// 1024/ln(2), rounded: the f32 kernel's reduction.
const INV_LN2_1024: f64 = f64::from_bits(tables::INV_LN2_1024);
/// ln(2)/1024 in two parts for the f32 kernel's reduction: the nearest double and the rest.
const LN2_1024_HI: f64 = f64::from_bits(tables::LN2_1024_HI);
/// The rest of ln(2)/1024 after [`LN2_1024_HI`], rounded.
const LN2_1024_LO: f64 = f64::from_bits(tables::LN2_1024_LO);

/// `f32(exp(x))` per lane (as f64 lanes holding f32 values) and where it is decided.
#[inline(always)]
fn exp_f32_kernel<V: Simd>(x: V) -> (V, V::M) {
    let xc = x
        .min(V::splat(EXP_F32_INF_ABOVE))
        .max(V::splat(EXP_F32_ZERO_BELOW));
    // x = k ln2/1024 + r, |r| <= ln2/2048 (slightly more: 1024/ln2 is rounded).
    // -k as `SHIFT - z` (exact, Sterbenz), one subtraction where
    // `nearest_integer`'s k and then 0 - k were two on the chain.
    let z = xc.fma(V::splat(INV_LN2_1024), V::splat(SHIFT));
    let (nk, zbits) = (V::splat(SHIFT).sub(z), z.bits());
    let r = nk.fma(V::splat(LN2_1024_LO), nk.fma(V::splat(LN2_1024_HI), xc));
    // e^r = 1 + r + r^2/2 (Horner).
    let one = V::splat(1.0);
    let p = r.fma(V::splat(0.5), one).fma(r, one);
    let (j, scale) = split_k::<V>(zbits, 10);
    // T 2^e is exact (2^e is a power of two and T 2^e a normal double for
    // every k of the clamp), so (T 2^e) p rounds exactly as (T p) 2^e, one
    // multiplication later on the polynomial's chain.
    let y = V::gather(&EXP2_1024, j).mul(scale).mul(p);
    let lo = y.mul(V::splat(1.0 - EXP_F32_EPS)).round_f32();
    let hi = y.mul(V::splat(1.0 + EXP_F32_EPS)).round_f32();
    // Past the clamp the test decides by itself: from x = 100 up, y is
    // e^100, and both ends round to +inf, the result; from -110 down, y is
    // e^-110 and both round to +0. NaN (which the clamp turns into 100)
    // fails x == x and takes the scalar call.
    (hi, V::and(x.eq(x), lo.eq(hi)))
}

/// `f32(exp(x as f64))` of the first `n` of `N` arguments (`N` a multiple
/// of `V::W`; the rest are left 0), bit for bit the scalar call.
#[inline(always)]
fn exp_f32_v<V: Simd, const N: usize>(x: &[f32; N], n: usize) -> [f32; N] {
    const { assert!(N <= 32, "one bit per lane in a u32") };
    let mut out = [0.0f32; N];
    // The undecided lanes of every vector first, their scalar calls after:
    // with no call inside it, the loop keeps the kernel's constants in
    // registers instead of loading them again for every vector.
    let mut bad = 0u32;
    for c in (0..n.min(N)).step_by(V::W) {
        let (v, ok) = exp_f32_kernel(V::load_f32(&x[c..]));
        v.store_f32(&mut out[c..]);
        bad |= undecided::<V>(ok, V::W) << c;
    }
    each_lane(bad, |i| out[i] = super::exp(x[i] as f64) as f32);
    out
}

// ---------------------------------------------------------------- exp, f64 result

/// Beyond +-708 the lane kernel does not go (the result would leave the
/// normal range: overflow past 709.78, subnormal below -708.4).
const EXP_KERNEL_MAX: f64 = 708.0;
/// See [`EXP_KERNEL_MAX`].
const EXP_KERNEL_MIN: f64 = -708.0;
/// The rounding test's relative half-width: the double-double result's
/// error is below 2^-65.2 (see `docs/performance.md` section 6), so 2^-63
/// holds with a margin of 4.6; a lane fails the test with probability
/// about 2^-9.5, and the scalar call it then makes is cheap.
const EXP_EPS: f64 = 1.0 / (1u128 << 63) as f64;

/// Correctly rounded `exp(x)` per lane, and where it is decided.
#[inline(always)]
fn exp_kernel<V: Simd>(x: V) -> (V, V::M) {
    let xc = x
        .min(V::splat(EXP_KERNEL_MAX))
        .max(V::splat(EXP_KERNEL_MIN));
    // x = k ln2/64 + r, |r| <= ln2/128 (slightly more: 64/ln2 is rounded).
    let (kd, zbits) = nearest_integer(xc, INV_LN2_64);
    let t1 = xc.sub(kd.mul(V::splat(LN2_64[0]))); // exact: |k| < 2^17, Sterbenz
    // k LN2_64[1] is below 2^-26, so its rounding (2^-79) does not matter;
    // the fast two-sum is exact when |t1| >= |vh|, and otherwise r is below
    // 2^-25 and the error of its low part below 2^-78.
    let vh = kd.mul(V::splat(LN2_64[1]));
    let (s, se) = fast_two_sum(t1, V::splat(0.0).sub(vh));
    let (rh, rl) = (s, se.sub(kd.mul(V::splat(LN2_64[2]))));
    // exp(r) = 1 + rh + B, B = rh^2 (1/2 + rh/6 + ... + rh^5/5040) + rl (1 + rh).
    let mut c = V::splat(1.0 / 5040.0);
    for coef in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5] {
        c = c.fma(rh, V::splat(coef));
    }
    let bsum = rh.mul(rh).fma(c, rl.fma(rh, rl));
    let (bh, al) = fast_two_sum(V::splat(1.0), rh);
    let low = al.add(bsum);
    // times 2^(j/64), j = k mod 64, from the table, and 2^e.
    let (j, scale) = split_k::<V>(zbits, 6);
    let th = V::gather(&EXP2_HI, j);
    let tl = V::gather(&EXP2_LO, j);
    let (ph, pl) = two_prod(th, bh);
    let (fh, fl) = fast_two_sum(ph, pl.add(th.mul(low).add(tl.mul(bh))));
    let eps = fh.mul(V::splat(EXP_EPS));
    let u = fh.add(fl.sub(eps));
    let v = fh.add(fl.add(eps));
    // Past the kernel's range (|x| > 708: overflow, underflow and
    // subnormal results) and for NaN, the scalar call decides; a substrate
    // sigmoid's argument stays below 4.9 * 63 = 309 (weights at most 3 on
    // at most 20 sources with values in [0, 1], plus a bias of at most 3).
    let inside = x.abs_le(V::splat(EXP_KERNEL_MAX));
    (v.mul(scale), V::and(inside, u.eq(v)))
}

/// `exp(x)` of the first `n` of `N` arguments (as [`exp_f32_v`]), bit for
/// bit [`super::exp`].
#[inline(always)]
fn exp_v<V: Simd, const N: usize>(x: &[f64; N], n: usize) -> [f64; N] {
    const { assert!(N <= 32, "one bit per lane in a u32") };
    let mut out = [0.0f64; N];
    // As in `exp_f32_v`: the scalar calls after the loop.
    let mut bad = 0u32;
    for c in (0..n.min(N)).step_by(V::W) {
        let (v, ok) = exp_kernel(V::load(&x[c..]));
        v.store(&mut out[c..]);
        bad |= undecided::<V>(ok, V::W) << c;
    }
    each_lane(bad, |i| out[i] = super::exp(x[i]));
    out
}

// ---------------------------------------------------------------- sincos

/// The largest |x| the sincos kernel takes (|k| = |x| 64/pi < 2^11, so
/// `k * PI_64[0]` is exact); the domains' angles stay below about 4.5.
const SINCOS_KERNEL_MAX: f64 = 64.0;
/// The rounding test's absolute half-width: the kernel's absolute error is
/// below 2^-68.7 (see `docs/performance.md` section 6), so 2^-66 holds with a margin
/// of 6.5.
const SINCOS_EPS: f64 = 1.0 / (1u128 << 66) as f64;
/// For |x| <= pi/128 (k = 0) the sine is computed without reduction error
/// (r = x, table entries 0 and 1), and its only error is the rounding of
/// the cubic term, below 2^-63.5 *relative*; the test then uses this
/// relative half-width (margin 5.6), so tiny angles (a heading near 0 and
/// the middle ray) are decided instead of falling back.
const SIN_SMALL_EPS: f64 = 1.0 / (1u128 << 61) as f64;

/// 1/(2n+1)! with signs, n = 1..=4: sin r = r + r^3 (S1 + r^2 (S2 + ...)).
const SIN_COEF: [f64; 4] = [-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0];
/// 1/(2n)! with signs, n = 2..=5: cos r = 1 - r^2/2 + r^4 (C2 + r^2 (C3 + ...)).
const COS_COEF: [f64; 4] = [1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0];

/// Correctly rounded `(sin x, cos x)` per lane, and where both are decided.
#[inline(always)]
fn sin_cos_kernel<V: Simd>(x: V) -> (V, V, V::M) {
    let zero = V::splat(0.0);
    let half = V::splat(0.5);
    let xc = x
        .min(V::splat(SINCOS_KERNEL_MAX))
        .max(V::splat(-SINCOS_KERNEL_MAX));
    // x = k pi/64 + r, |r| <= pi/128 (slightly more: 64/pi is rounded).
    let (kd, zbits) = nearest_integer(xc, INV_PI_64);
    let t1 = xc.sub(kd.mul(V::splat(PI_64[0]))); // exact: |k| < 2^11, Sterbenz
    // k PI_64[1] is below 2^-34, so its rounding (2^-87) does not matter;
    // the fast two-sum is exact when |t1| >= |vh|, and otherwise r is below
    // 2^-33 and the error of its low part below 2^-86.
    let vh = kd.mul(V::splat(PI_64[1]));
    let (s, se) = fast_two_sum(t1, zero.sub(vh));
    let (rh, rl) = (s, se.sub(kd.mul(V::splat(PI_64[2]))));
    let (qh, ql) = two_prod(rh, rh);
    // sin r = rh + rl_s + s3, cos r = 1 - qh/2 + c4.
    let mut ps = V::splat(SIN_COEF[3]);
    for &coef in SIN_COEF[..3].iter().rev() {
        ps = ps.fma(qh, V::splat(coef));
    }
    let s3 = rh.mul(qh).mul(ps);
    let mut pc = V::splat(COS_COEF[3]);
    for &coef in COS_COEF[..3].iter().rev() {
        pc = pc.fma(qh, V::splat(coef));
    }
    let c4 = qh.mul(qh).fma(pc, zero.sub(ql.mul(half)).sub(rh.mul(rl)));
    let rl_s = rl.sub(half.mul(qh).mul(rl));
    let (j, _) = split_k::<V>(zbits, 7);
    let jc = V::iand(V::iadd(j, V::isplat(32)), V::isplat(127));
    let (sh, sl) = (V::gather(&SIN_HI, j), V::gather(&SIN_LO, j));
    let (ch, cl) = (V::gather(&SIN_HI, jc), V::gather(&SIN_LO, jc));
    let half_q = V::splat(1.0).sub(half.mul(qh));
    let eps = V::splat(SINCOS_EPS);
    // sin x = S cos r + C sin r
    //       = sh + ch rh - sh qh/2 + [sl cos r + cl rh + ch (rl + s3) + sh c4].
    let (p1h, p1l) = two_prod(ch, rh);
    let (p2h, p2l) = two_prod(sh, qh);
    // |sh| >= sin(pi/64) > pi/128 >= |p1h| unless sh = 0, and |a| ~ |sh|
    // is far above |p2h|/2: so the fast two-sum is exact here.
    let (a, al) = fast_two_sum(sh, p1h);
    let (b, bl) = fast_two_sum(a, zero.sub(half.mul(p2h)));
    let low = al
        .add(bl)
        .add(p1l.sub(half.mul(p2l)))
        .add(sl.mul(half_q).add(cl.mul(rh)))
        .add(ch.mul(rl_s).add(sh.mul(c4)))
        .add(ch.mul(s3));
    let seps = V::select(kd.eq(zero), b.abs().mul(V::splat(SIN_SMALL_EPS)), eps);
    let (su, sv) = (b.add(low.sub(seps)), b.add(low.add(seps)));
    // cos x = C cos r - S sin r
    //       = ch - sh rh - ch qh/2 + [cl cos r - sl rh - sh (rl + s3) + ch c4].
    let (p3h, p3l) = two_prod(sh, rh);
    let (p4h, p4l) = two_prod(ch, qh);
    // The same bounds with the roles of sh and ch swapped.
    let (a, al) = fast_two_sum(ch, zero.sub(p3h));
    let (b, bl) = fast_two_sum(a, zero.sub(half.mul(p4h)));
    let low = al
        .add(bl)
        .sub(p3l.add(half.mul(p4l)))
        .add(cl.mul(half_q).sub(sl.mul(rh)))
        .add(ch.mul(c4).sub(sh.mul(rl_s)))
        .sub(sh.mul(s3));
    let (cu, cv) = (b.add(low.sub(eps)), b.add(low.add(eps)));
    // x = +-0: sin x = x (its sign kept), cos x = 1. NaN fails `abs_le`
    // and both comparisons with 0.
    let is_zero = x.eq(zero);
    let decided = V::and(V::or(x.gt(zero), x.lt(zero)), V::and(su.eq(sv), cu.eq(cv)));
    let ok = V::or(
        is_zero,
        V::and(x.abs_le(V::splat(SINCOS_KERNEL_MAX)), decided),
    );
    (
        V::select(is_zero, x, sv),
        V::select(is_zero, V::splat(1.0), cv),
        ok,
    )
}

/// `(sin x[i], cos x[i])` for the first `n` of `V::W` lanes at `x` into
/// `out`, bit for bit [`super::sin_cos`].
#[inline(always)]
fn sin_cos_v<V: Simd>(x: &[f64], n: usize, out: &mut [(f64, f64)]) {
    let (s, c, ok) = sin_cos_kernel(V::load(x));
    let (mut sa, mut ca) = ([0.0; SINCOS_BATCH], [0.0; SINCOS_BATCH]);
    s.store(&mut sa);
    c.store(&mut ca);
    for (i, o) in out[..n].iter_mut().enumerate() {
        *o = (sa[i], ca[i]);
    }
    each_lane(undecided::<V>(ok, n), |i| out[i] = super::sin_cos(x[i]));
}

// ---------------------------------------------------------------- dispatch

/// Which lane width this CPU runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    /// 8 f64 lanes (AVX-512F with FMA).
    Avx512,
    /// 4 f64 lanes (AVX2 with FMA).
    Avx2,
    /// The scalar calls, one value at a time (no FMA, another
    /// architecture, or the platform libm in use instead of CORE-MATH:
    /// only a correctly rounded scalar function has unique bits to match).
    Portable,
}

/// The detected arithmetic path, 0 until the first [`Path::detect_arithmetic`].
static DETECTED: AtomicU8 = AtomicU8::new(0);

/// Environment variable that picks the lane path: `avx512` (opt-in, where
/// the CPU has it), `avx2` (the default) or `portable`, to compare paths
/// side by side; a path the CPU lacks falls back to the next narrower one.
/// Results are the same bits on every path, so only speed changes. Read
/// once per process; the binaries refuse any other value at start-up
/// ([`check_path_env`]).
pub const PATH_ENV: &str = "MBH_LANES";

/// Checks [`PATH_ENV`] for the binaries to call at start-up: unset, or
/// `avx512`, `avx2` or `portable` (a typo would otherwise be ignored).
pub fn check_path_env() -> Result<(), String> {
    match std::env::var(PATH_ENV) {
        Err(std::env::VarError::NotPresent) => Ok(()),
        Ok(v) if ["avx512", "avx2", "portable"].contains(&v.as_str()) => Ok(()),
        Ok(v) => Err(format!(
            "{PATH_ENV} must be avx512, avx2 or portable, not {v:?}"
        )),
        Err(e) => Err(format!("{PATH_ENV}: {e}")),
    }
}

impl Path {
    /// The path for the lane *transcendentals* (CORE-MATH's bits):
    /// [`Path::detect_arithmetic`] when CORE-MATH is the libm in use,
    /// otherwise portable (only a correctly rounded scalar function has
    /// unique bits for lanes to match).
    #[inline(always)]
    pub fn detect() -> Path {
        if cfg!(feature = "core-math") {
            Path::detect_arithmetic()
        } else {
            Path::Portable
        }
    }

    /// The path for lane *arithmetic* (add, multiply, divide and square
    /// root are correctly rounded everywhere): AVX2 with FMA when the CPU
    /// has it, else portable; AVX-512 only when [`PATH_ENV`] asks for it
    /// (`avx512`) and the CPU has it; `avx2` or `portable` there caps the
    /// path. Detected once and cached.
    ///
    /// Why AVX2 and not the widest path: measured side by side on every CPU
    /// this project has run on, eight lanes were never clearly faster than
    /// four. On the Intel Xeon of 2026-12-21 (Skylake-SP, family 6 model
    /// 85) AVX2 ran 1.06x to 1.18x as fast as AVX-512 in three domains and
    /// 0.98x to 1.08x in two rooms (`docs/performance.md` section 6, sixth
    /// round): the work is short dependent chains, and 512-bit arithmetic
    /// lowers that core's clock.
    #[inline(always)]
    pub fn detect_arithmetic() -> Path {
        match DETECTED.load(Ordering::Relaxed) {
            1 => Path::Avx512,
            2 => Path::Avx2,
            3 => Path::Portable,
            _ => Path::detect_slow(),
        }
    }

    /// The widest path the CPU itself can run: AVX-512F with FMA, else
    /// AVX2 with FMA, else portable (what the tests cover).
    fn hardware() -> Path {
        #[cfg(target_arch = "x86_64")]
        {
            let fma = std::arch::is_x86_feature_detected!("fma");
            if fma && std::arch::is_x86_feature_detected!("avx512f") {
                return Path::Avx512;
            } else if fma && std::arch::is_x86_feature_detected!("avx2") {
                return Path::Avx2;
            }
        }
        Path::Portable
    }

    /// Rank for comparing widths: 1 is the widest.
    fn rank(self) -> u8 {
        match self {
            Path::Avx512 => 1,
            Path::Avx2 => 2,
            Path::Portable => 3,
        }
    }

    /// The narrower of two paths.
    fn narrower(self, other: Path) -> Path {
        if self.rank() >= other.rank() {
            self
        } else {
            other
        }
    }

    /// The CPU's path, narrowed to what [`PATH_ENV`] asks for, or to
    /// `default` when it is unset.
    fn chosen(default: Path) -> Path {
        Path::hardware().narrower(Path::env_choice().unwrap_or(default))
    }

    /// The path [`PATH_ENV`] asks for, if it is set (start-up's check has
    /// refused any other value; one that slips past counts as unset).
    fn env_choice() -> Option<Path> {
        match std::env::var(PATH_ENV).as_deref() {
            Ok("avx512") => Some(Path::Avx512),
            Ok("avx2") => Some(Path::Avx2),
            Ok("portable") => Some(Path::Portable),
            _ => None,
        }
    }

    #[cold]
    fn detect_slow() -> Path {
        let path = Path::chosen(Path::Avx2);
        DETECTED.store(path.rank(), Ordering::Relaxed);
        path
    }

    /// The path's name, as [`PATH_ENV`] takes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Path::Avx512 => "avx512",
            Path::Avx2 => "avx2",
            Path::Portable => "portable",
        }
    }

    /// Every arithmetic path this CPU can run, widest first (for tests):
    /// AVX-512 included where the CPU has it, though only [`PATH_ENV`]
    /// selects it for evaluation; `avx2` or `portable` there narrows the list.
    pub fn available_arithmetic() -> Vec<Path> {
        let mut out = Vec::new();
        match Path::chosen(Path::Avx512) {
            Path::Avx512 => out.extend([Path::Avx512, Path::Avx2]),
            Path::Avx2 => out.push(Path::Avx2),
            Path::Portable => {}
        }
        out.push(Path::Portable);
        out
    }

    /// Every path this CPU can run for the transcendentals, widest first
    /// (for tests and benches): the arithmetic paths, or only portable
    /// without CORE-MATH.
    pub fn available() -> Vec<Path> {
        match Path::detect() {
            Path::Portable => vec![Path::Portable],
            _ => Path::available_arithmetic(),
        }
    }
}

/// Arguments per call of [`sin_cos_batch`] (at least the rangefinders of any robot).
pub const SINCOS_BATCH: usize = 8;

/// `(sin x, cos x)` of the first `n` of `x` (n <= 8) into `out`, bit for
/// bit [`super::sin_cos`], on `path`. Lanes past `n` are computed and
/// dropped (any value; only the first `n` ever take the scalar fallback).
///
/// # Panics
/// If `path` is one this CPU does not have (see [`Path::available`]), or
/// `out` is shorter than `n`.
#[inline]
pub fn sin_cos_batch(path: Path, x: &[f64; SINCOS_BATCH], n: usize, out: &mut [(f64, f64)]) {
    match path {
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: AVX-512F (and FMA, which Path::Avx512 implies) checked.
            unsafe { sin_cos_avx512(x, n, out) }
        }
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => {
            assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: AVX2 (and FMA, which Path::Avx2 implies) checked.
            unsafe { sin_cos_avx2(x, n, out) }
        }
        _ => {
            for (o, &xi) in out[..n].iter_mut().zip(x) {
                *o = super::sin_cos(xi);
            }
        }
    }
}

/// [`sin_cos_batch`] on [`Path::detect`]'s path (the hot path: no checks
/// beyond the cached detection).
#[inline]
pub fn sin_cos_detected(x: &[f64; SINCOS_BATCH], n: usize, out: &mut [(f64, f64)]) {
    match Path::detect() {
        // SAFETY: the detected path's features are present.
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => unsafe { sin_cos_avx512(x, n, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => unsafe { sin_cos_avx2(x, n, out) },
        _ => {
            for (o, &xi) in out[..n].iter_mut().zip(x) {
                *o = super::sin_cos(xi);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn sin_cos_avx512(x: &[f64; 8], n: usize, out: &mut [(f64, f64)]) {
    sin_cos_v::<Avx512>(x, n, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sin_cos_avx2(x: &[f64; 8], n: usize, out: &mut [(f64, f64)]) {
    for half in 0..n.div_ceil(4) {
        let m = 4.min(n - 4 * half);
        if m == 1 {
            // A lone lane (the maze robot's fifth): the kernel's scalar
            // instance, the same operations and so the same bits
            // (`docs/performance.md` section 6, fifth round).
            sin_cos_v::<One>(&x[4 * half..], 1, &mut out[4 * half..]);
        } else {
            sin_cos_v::<Avx2>(&x[4 * half..], m, &mut out[4 * half..]);
        }
    }
}

/// Arguments per call of [`exp_f32_batch`] and [`exp_batch`] (a brain's
/// target columns, `crate::brain::MAX_TARGETS`).
pub const EXP_BATCH: usize = 16;

/// `f32(exp(x as f64))` of the first `n` of `N` arguments (at least; the
/// rest may be 0; `N` a multiple of `W`), `W` lanes at a time: 8 (AVX-512)
/// or 4 (AVX2), only inside a function compiled with those features; any
/// other width makes one scalar call each.
#[inline(always)]
pub fn exp_f32_wide<const W: usize, const N: usize>(x: &[f32; N], n: usize) -> [f32; N] {
    match W {
        #[cfg(target_arch = "x86_64")]
        8 => exp_f32_v::<Avx512, N>(x, n),
        #[cfg(target_arch = "x86_64")]
        4 => exp_f32_v::<Avx2, N>(x, n),
        _ => x.map(|v| super::exp(v as f64) as f32),
    }
}

/// `exp(x)` of the first `n` of `N` arguments, as [`exp_f32_wide`].
#[inline(always)]
pub fn exp_wide<const W: usize, const N: usize>(x: &[f64; N], n: usize) -> [f64; N] {
    match W {
        #[cfg(target_arch = "x86_64")]
        8 => exp_v::<Avx512, N>(x, n),
        #[cfg(target_arch = "x86_64")]
        4 => exp_v::<Avx2, N>(x, n),
        _ => x.map(super::exp),
    }
}

/// `sin(x)` of the first `n` of `N` arguments, as [`exp_f32_wide`], bit for
/// bit [`super::sin`] (the sincos kernel; its sine is correctly rounded).
#[inline(always)]
pub fn sin_wide<const W: usize, const N: usize>(x: &[f64; N], n: usize) -> [f64; N] {
    match W {
        #[cfg(target_arch = "x86_64")]
        8 => sin_v::<Avx512, N>(x, n),
        #[cfg(target_arch = "x86_64")]
        4 => sin_v::<Avx2, N>(x, n),
        _ => x.map(super::sin),
    }
}

/// `sin(x)` of the first `n` of `N` arguments (`N` a multiple of `V::W`).
#[inline(always)]
fn sin_v<V: Simd, const N: usize>(x: &[f64; N], n: usize) -> [f64; N] {
    const { assert!(N <= 32, "one bit per lane in a u32") };
    let mut out = [0.0f64; N];
    // As in `exp_f32_v`: the scalar calls after the loop.
    let mut bad = 0u32;
    for c in (0..n.min(N)).step_by(V::W) {
        let (s, _, ok) = sin_cos_kernel(V::load(&x[c..]));
        s.store(&mut out[c..]);
        bad |= undecided::<V>(ok, V::W) << c;
    }
    each_lane(bad, |i| out[i] = super::sin(x[i]));
    out
}

/// `f32(exp(x as f64))` of 16 arguments on `path`, bit for bit the scalar call.
///
/// # Panics
/// If `path` is one this CPU does not have (see [`Path::available`]).
pub fn exp_f32_batch(path: Path, x: &[f32; EXP_BATCH]) -> [f32; EXP_BATCH] {
    match path {
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: AVX-512F (and FMA, which Path::Avx512 implies) checked.
            unsafe { exp_f32_avx512(x) }
        }
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => {
            assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: AVX2 (and FMA, which Path::Avx2 implies) checked.
            unsafe { exp_f32_avx2(x) }
        }
        _ => x.map(|v| super::exp(v as f64) as f32),
    }
}

/// `exp(x)` of 16 arguments on `path`, bit for bit [`super::exp`].
///
/// # Panics
/// If `path` is one this CPU does not have (see [`Path::available`]).
pub fn exp_batch(path: Path, x: &[f64; EXP_BATCH]) -> [f64; EXP_BATCH] {
    match path {
        #[cfg(target_arch = "x86_64")]
        Path::Avx512 => {
            assert!(std::arch::is_x86_feature_detected!("avx512f"));
            // SAFETY: AVX-512F (and FMA, which Path::Avx512 implies) checked.
            unsafe { exp_avx512(x) }
        }
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => {
            assert!(std::arch::is_x86_feature_detected!("avx2"));
            // SAFETY: AVX2 (and FMA, which Path::Avx2 implies) checked.
            unsafe { exp_avx2(x) }
        }
        _ => x.map(super::exp),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn exp_f32_avx512(x: &[f32; EXP_BATCH]) -> [f32; EXP_BATCH] {
    exp_f32_wide::<8, EXP_BATCH>(x, EXP_BATCH)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_f32_avx2(x: &[f32; EXP_BATCH]) -> [f32; EXP_BATCH] {
    exp_f32_wide::<4, EXP_BATCH>(x, EXP_BATCH)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
unsafe fn exp_avx512(x: &[f64; EXP_BATCH]) -> [f64; EXP_BATCH] {
    exp_wide::<8, EXP_BATCH>(x, EXP_BATCH)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_avx2(x: &[f64; EXP_BATCH]) -> [f64; EXP_BATCH] {
    exp_wide::<4, EXP_BATCH>(x, EXP_BATCH)
}

#[cfg(test)]
mod tests;
