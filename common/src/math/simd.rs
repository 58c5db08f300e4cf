//! The few vector operations the lane kernels use, for AVX2+FMA (4 lanes), AVX-512 (8 lanes) and one plain f64 lane.
//!
//! The kernels in `super::lanes` are written once, generic over [`Simd`];
//! each implementation maps an operation to one or two `std::arch`
//! intrinsics. Written by hand because the compiler's auto-vectoriser left
//! the double-double `exp` scalar (measured: `vaddsd`, not `vaddpd`) and
//! `std::simd` needs nightly. `pulp` (runtime dispatch, AVX2 and AVX-512)
//! is the crate to move to if this grows; it was not tried here, and the
//! kernels need a few things beyond plain arithmetic that this trait names
//! exactly: gathers by 64-bit index, integer operations on the f64 lanes'
//! bits, per-lane rounding to f32 and back, and masks as bit sets.
//!
//! Safety: every intrinsic here needs its CPU feature. Values of these
//! types are created only inside `#[target_feature]` functions (in
//! `super::lanes` and `crate::domain::geometry`), which are entered only
//! after `Path::detect` (or an explicit check) found the features; the
//! module is private to the crate.
#![allow(unsafe_code)]

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// A vector of f64 lanes with its mask and 64-bit integer types.
pub(crate) trait Simd: Copy {
    /// Lanes per vector.
    const W: usize;
    /// A per-lane condition.
    type M: Copy;
    /// 64-bit integer lanes.
    type I: Copy;
    fn splat(v: f64) -> Self;
    /// The first `W` values at `p`.
    fn load(p: &[f64]) -> Self;
    fn store(self, p: &mut [f64]);
    /// The first `W` f32 values at `p`, widened.
    fn load_f32(p: &[f32]) -> Self;
    /// Each lane rounded to f32 into `p`.
    fn store_f32(self, p: &mut [f32]);
    /// Each lane rounded to f32 and widened back (exact).
    fn round_f32(self) -> Self;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn div(self, o: Self) -> Self;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    /// `self * b + c` with one rounding.
    fn fma(self, b: Self, c: Self) -> Self;
    /// Lane-wise minimum; a NaN in `self` gives `o`.
    fn min(self, o: Self) -> Self;
    /// Lane-wise maximum; a NaN in `self` gives `o`.
    fn max(self, o: Self) -> Self;
    /// `self > o` (false for NaN).
    fn gt(self, o: Self) -> Self::M;
    /// `self < o` (false for NaN).
    fn lt(self, o: Self) -> Self::M;
    /// `self == o` (false for NaN).
    fn eq(self, o: Self) -> Self::M;
    /// `|self| <= o` (false for NaN).
    fn abs_le(self, o: Self) -> Self::M;
    fn and(a: Self::M, b: Self::M) -> Self::M;
    fn or(a: Self::M, b: Self::M) -> Self::M;
    /// `m ? a : b` per lane.
    fn select(m: Self::M, a: Self, b: Self) -> Self;
    /// Bit i set where lane i holds.
    fn mask_bits(m: Self::M) -> u32;
    /// The lanes' bits as integers.
    fn bits(self) -> Self::I;
    /// Integers as the lanes' bits.
    fn from_bits(i: Self::I) -> Self;
    fn isplat(v: i64) -> Self::I;
    fn iadd(a: Self::I, b: Self::I) -> Self::I;
    fn isub(a: Self::I, b: Self::I) -> Self::I;
    fn iand(a: Self::I, b: Self::I) -> Self::I;
    /// Each lane shifted left by `n` bits.
    fn ishl(a: Self::I, n: u32) -> Self::I;
    /// `table[idx]` per lane; every index must be in range.
    fn gather(table: &[f64], idx: Self::I) -> Self;
}

/// Four f64 lanes, AVX2 and FMA.
/// One lane in a plain f64: the kernels' scalar instance, for a lone value
/// left after the full vectors (a vector kernel costs the same instructions
/// for one lane as for four, but the lone lane needs no table gathers,
/// broadcasts or lane extractions). Its `fma` is `f64::mul_add`, so, like
/// the vector types, it belongs inside a `#[target_feature(enable = "fma")]`
/// function, where that is one instruction.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct One(f64);

#[cfg(target_arch = "x86_64")]
impl Simd for One {
    const W: usize = 1;
    type M = bool;
    type I = i64;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        One(v)
    }
    #[inline(always)]
    fn load(p: &[f64]) -> Self {
        One(p[0])
    }
    #[inline(always)]
    fn store(self, p: &mut [f64]) {
        p[0] = self.0;
    }
    #[inline(always)]
    fn load_f32(p: &[f32]) -> Self {
        One(p[0] as f64)
    }
    #[inline(always)]
    fn store_f32(self, p: &mut [f32]) {
        p[0] = self.0 as f32;
    }
    #[inline(always)]
    fn round_f32(self) -> Self {
        One(self.0 as f32 as f64)
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        One(self.0 + o.0)
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        One(self.0 - o.0)
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        One(self.0 * o.0)
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        One(self.0 / o.0)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        One(self.0.sqrt())
    }
    #[inline(always)]
    fn abs(self) -> Self {
        One(self.0.abs())
    }
    #[inline(always)]
    fn fma(self, b: Self, c: Self) -> Self {
        One(self.0.mul_add(b.0, c.0))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        // MINPD's rule: the second operand unless the first is less (so
        // also when either is NaN).
        One(if self.0 < o.0 { self.0 } else { o.0 })
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        One(if self.0 > o.0 { self.0 } else { o.0 })
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self.0 > o.0
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self.0 < o.0
    }
    #[inline(always)]
    fn eq(self, o: Self) -> bool {
        self.0 == o.0
    }
    #[inline(always)]
    fn abs_le(self, o: Self) -> bool {
        self.0.abs() <= o.0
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
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m { a } else { b }
    }
    #[inline(always)]
    fn mask_bits(m: bool) -> u32 {
        u32::from(m)
    }
    #[inline(always)]
    fn bits(self) -> i64 {
        self.0.to_bits() as i64
    }
    #[inline(always)]
    fn from_bits(i: i64) -> Self {
        One(f64::from_bits(i as u64))
    }
    #[inline(always)]
    fn isplat(v: i64) -> i64 {
        v
    }
    #[inline(always)]
    fn iadd(a: i64, b: i64) -> i64 {
        a.wrapping_add(b)
    }
    #[inline(always)]
    fn isub(a: i64, b: i64) -> i64 {
        a.wrapping_sub(b)
    }
    #[inline(always)]
    fn iand(a: i64, b: i64) -> i64 {
        a & b
    }
    #[inline(always)]
    fn ishl(a: i64, n: u32) -> i64 {
        a.wrapping_shl(n)
    }
    #[inline(always)]
    fn gather(table: &[f64], idx: i64) -> Self {
        // The kernels mask every index below the table's length.
        One(table[idx as usize])
    }
}

#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Avx2(__m256d);

// SAFETY (every `unsafe` block in this impl): AVX2 and FMA were detected
// before any value of this type exists (module docs); slices are checked
// to hold W values before each load or store.
#[cfg(target_arch = "x86_64")]
impl Simd for Avx2 {
    const W: usize = 4;
    type M = __m256d;
    type I = __m256i;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        unsafe { Avx2(_mm256_set1_pd(v)) }
    }
    #[inline(always)]
    fn load(p: &[f64]) -> Self {
        assert!(p.len() >= 4);
        unsafe { Avx2(_mm256_loadu_pd(p.as_ptr())) }
    }
    #[inline(always)]
    fn store(self, p: &mut [f64]) {
        assert!(p.len() >= 4);
        unsafe { _mm256_storeu_pd(p.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn load_f32(p: &[f32]) -> Self {
        assert!(p.len() >= 4);
        unsafe { Avx2(_mm256_cvtps_pd(_mm_loadu_ps(p.as_ptr()))) }
    }
    #[inline(always)]
    fn store_f32(self, p: &mut [f32]) {
        assert!(p.len() >= 4);
        unsafe { _mm_storeu_ps(p.as_mut_ptr(), _mm256_cvtpd_ps(self.0)) }
    }
    #[inline(always)]
    fn round_f32(self) -> Self {
        unsafe { Avx2(_mm256_cvtps_pd(_mm256_cvtpd_ps(self.0))) }
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        unsafe { Avx2(_mm256_add_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        unsafe { Avx2(_mm256_sub_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        unsafe { Avx2(_mm256_mul_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        unsafe { Avx2(_mm256_div_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        unsafe { Avx2(_mm256_sqrt_pd(self.0)) }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        unsafe { Avx2(_mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0)) }
    }
    #[inline(always)]
    fn fma(self, b: Self, c: Self) -> Self {
        unsafe { Avx2(_mm256_fmadd_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        // MINPD returns the second operand when either is NaN.
        unsafe { Avx2(_mm256_min_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        unsafe { Avx2(_mm256_max_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> __m256d {
        unsafe { _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> __m256d {
        unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn eq(self, o: Self) -> __m256d {
        unsafe { _mm256_cmp_pd::<_CMP_EQ_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn abs_le(self, o: Self) -> __m256d {
        unsafe {
            let abs = _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0);
            _mm256_cmp_pd::<_CMP_LE_OQ>(abs, o.0)
        }
    }
    #[inline(always)]
    fn and(a: __m256d, b: __m256d) -> __m256d {
        unsafe { _mm256_and_pd(a, b) }
    }
    #[inline(always)]
    fn or(a: __m256d, b: __m256d) -> __m256d {
        unsafe { _mm256_or_pd(a, b) }
    }
    #[inline(always)]
    fn select(m: __m256d, a: Self, b: Self) -> Self {
        unsafe { Avx2(_mm256_blendv_pd(b.0, a.0, m)) }
    }
    #[inline(always)]
    fn mask_bits(m: __m256d) -> u32 {
        unsafe { _mm256_movemask_pd(m) as u32 }
    }
    #[inline(always)]
    fn bits(self) -> __m256i {
        unsafe { _mm256_castpd_si256(self.0) }
    }
    #[inline(always)]
    fn from_bits(i: __m256i) -> Self {
        unsafe { Avx2(_mm256_castsi256_pd(i)) }
    }
    #[inline(always)]
    fn isplat(v: i64) -> __m256i {
        unsafe { _mm256_set1_epi64x(v) }
    }
    #[inline(always)]
    fn iadd(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_add_epi64(a, b) }
    }
    #[inline(always)]
    fn isub(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_sub_epi64(a, b) }
    }
    #[inline(always)]
    fn iand(a: __m256i, b: __m256i) -> __m256i {
        unsafe { _mm256_and_si256(a, b) }
    }
    #[inline(always)]
    fn ishl(a: __m256i, n: u32) -> __m256i {
        unsafe { _mm256_sll_epi64(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn gather(table: &[f64], idx: __m256i) -> Self {
        // The kernels mask every index below the table's length. Four
        // scalar loads, not `vgatherqpd`: on AMD Zen 2 the gather is
        // microcoded, and the loads took 2.5-4.2% off the wall clock of
        // `worker bench` (dual task, two rooms, team patrol) for 4-5% more
        // instructions (`docs/performance.md` section 6).
        unsafe {
            let t = table.as_ptr();
            let lo = _mm256_castsi256_si128(idx);
            let hi = _mm256_extracti128_si256::<1>(idx);
            let a = _mm_loadh_pd(
                _mm_load_sd(t.add(_mm_cvtsi128_si64(lo) as usize)),
                t.add(_mm_extract_epi64::<1>(lo) as usize),
            );
            let b = _mm_loadh_pd(
                _mm_load_sd(t.add(_mm_cvtsi128_si64(hi) as usize)),
                t.add(_mm_extract_epi64::<1>(hi) as usize),
            );
            Avx2(_mm256_set_m128d(b, a))
        }
    }
}

/// Eight f64 lanes, AVX-512F (with DQ and VL) and FMA.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(crate) struct Avx512(__m512d);

// SAFETY (every `unsafe` block in this impl): AVX-512F, DQ, VL and FMA
// were detected before any value of this type exists (module docs); slices
// are checked to hold W values before each load or store.
#[cfg(target_arch = "x86_64")]
impl Simd for Avx512 {
    const W: usize = 8;
    type M = __mmask8;
    type I = __m512i;
    #[inline(always)]
    fn splat(v: f64) -> Self {
        unsafe { Avx512(_mm512_set1_pd(v)) }
    }
    #[inline(always)]
    fn load(p: &[f64]) -> Self {
        assert!(p.len() >= 8);
        unsafe { Avx512(_mm512_loadu_pd(p.as_ptr())) }
    }
    #[inline(always)]
    fn store(self, p: &mut [f64]) {
        assert!(p.len() >= 8);
        unsafe { _mm512_storeu_pd(p.as_mut_ptr(), self.0) }
    }
    #[inline(always)]
    fn load_f32(p: &[f32]) -> Self {
        assert!(p.len() >= 8);
        unsafe { Avx512(_mm512_cvtps_pd(_mm256_loadu_ps(p.as_ptr()))) }
    }
    #[inline(always)]
    fn store_f32(self, p: &mut [f32]) {
        assert!(p.len() >= 8);
        unsafe { _mm256_storeu_ps(p.as_mut_ptr(), _mm512_cvtpd_ps(self.0)) }
    }
    #[inline(always)]
    fn round_f32(self) -> Self {
        unsafe { Avx512(_mm512_cvtps_pd(_mm512_cvtpd_ps(self.0))) }
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_add_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_sub_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_mul_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_div_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        unsafe { Avx512(_mm512_sqrt_pd(self.0)) }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        unsafe { Avx512(_mm512_abs_pd(self.0)) }
    }
    #[inline(always)]
    fn fma(self, b: Self, c: Self) -> Self {
        unsafe { Avx512(_mm512_fmadd_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_min_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        unsafe { Avx512(_mm512_max_pd(self.0, o.0)) }
    }
    #[inline(always)]
    fn gt(self, o: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_GT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn lt(self, o: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_LT_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn eq(self, o: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(self.0, o.0) }
    }
    #[inline(always)]
    fn abs_le(self, o: Self) -> __mmask8 {
        unsafe { _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(self.0), o.0) }
    }
    #[inline(always)]
    fn and(a: __mmask8, b: __mmask8) -> __mmask8 {
        a & b
    }
    #[inline(always)]
    fn or(a: __mmask8, b: __mmask8) -> __mmask8 {
        a | b
    }
    #[inline(always)]
    fn select(m: __mmask8, a: Self, b: Self) -> Self {
        unsafe { Avx512(_mm512_mask_blend_pd(m, b.0, a.0)) }
    }
    #[inline(always)]
    fn mask_bits(m: __mmask8) -> u32 {
        m as u32
    }
    #[inline(always)]
    fn bits(self) -> __m512i {
        unsafe { _mm512_castpd_si512(self.0) }
    }
    #[inline(always)]
    fn from_bits(i: __m512i) -> Self {
        unsafe { Avx512(_mm512_castsi512_pd(i)) }
    }
    #[inline(always)]
    fn isplat(v: i64) -> __m512i {
        unsafe { _mm512_set1_epi64(v) }
    }
    #[inline(always)]
    fn iadd(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_add_epi64(a, b) }
    }
    #[inline(always)]
    fn isub(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_sub_epi64(a, b) }
    }
    #[inline(always)]
    fn iand(a: __m512i, b: __m512i) -> __m512i {
        unsafe { _mm512_and_si512(a, b) }
    }
    #[inline(always)]
    fn ishl(a: __m512i, n: u32) -> __m512i {
        unsafe { _mm512_sll_epi64(a, _mm_cvtsi32_si128(n as i32)) }
    }
    #[inline(always)]
    fn gather(table: &[f64], idx: __m512i) -> Self {
        // The kernels mask every index below the table's length.
        unsafe { Avx512(_mm512_i64gather_pd::<8>(idx, table.as_ptr())) }
    }
}
