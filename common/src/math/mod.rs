//! The transcendental functions of evaluation, in one place, because they decide bits.
//!
//! Every exp, sin, cos, atan and atan2 in the evaluation core goes through
//! this module (`docs/design.md`, "What decides bits";
//! `docs/spec/domains.md` section 1). The goldens were computed with Debian 12's
//! glibc 2.36, which Rust's `f64::exp` and friends call on Linux. The
//! default is the correctly rounded CORE-MATH library (`core-math` crate,
//! cargo feature of the same name), which makes the bits independent of the
//! platform's libm. Measured on this machine: it keeps all 39 goldens and
//! every `corrected` change detector and gives the same fingerprint as
//! glibc, though glibc differs from it in the last bit on about 0.1% of
//! inputs; it costs about 25% of evaluation speed. Which one is used is
//! decided here and only here; see the README ("Exactness").
//!
//! [`lanes`] computes the same functions several arguments at a time in
//! SIMD lanes, with exactly these bits (CORE-MATH is correctly rounded, so
//! its results are unique and a lane kernel with a rounding test can match
//! them; with the platform libm the lane functions are the scalar calls).

pub mod lanes;
pub(crate) mod simd;
mod tables;

/// e^x, as the platform's libm computes it.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    #[cfg(feature = "core-math")]
    return core_math::exp(x);
    #[cfg(not(feature = "core-math"))]
    x.exp()
}

/// sin(x), as the platform's libm computes it.
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    #[cfg(feature = "core-math")]
    return core_math::sin(x);
    #[cfg(not(feature = "core-math"))]
    x.sin()
}

/// cos(x), as the platform's libm computes it.
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    #[cfg(feature = "core-math")]
    return core_math::cos(x);
    #[cfg(not(feature = "core-math"))]
    x.cos()
}

/// (sin x, cos x) with the bits of [`sin`] and [`cos`]: CORE-MATH's sincos
/// shares the argument reduction (both results correctly rounded, so equal
/// to the separate calls); glibc's are the separate calls.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    #[cfg(feature = "core-math")]
    return core_math::sincos(x);
    #[cfg(not(feature = "core-math"))]
    (x.sin(), x.cos())
}

/// atan(x), as the platform's libm computes it.
#[inline(always)]
pub fn atan(x: f64) -> f64 {
    #[cfg(feature = "core-math")]
    return core_math::atan(x);
    #[cfg(not(feature = "core-math"))]
    x.atan()
}

/// atan2(y, x), as the platform's libm computes it.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    #[cfg(feature = "core-math")]
    return core_math::atan2(y, x);
    #[cfg(not(feature = "core-math"))]
    y.atan2(x)
}

/// 2^52: from here on every f64 is an integer.
const INTEGRAL_FROM: f64 = 4_503_599_627_370_496.0;

/// `x.trunc()`, the same value for every input (signed zeros, NaN and the
/// infinities included), without the libm call that `f64::trunc` is on the
/// baseline x86-64 target (no SSE4.1 `roundsd`): 0.5% of a two-rooms
/// evaluation was that call (`perf record`, `docs/performance.md` section 6).
#[inline(always)]
pub fn trunc(x: f64) -> f64 {
    if x.abs() < INTEGRAL_FROM {
        // |x| < 2^52 fits an i64, and the conversion rounds toward zero.
        ((x as i64) as f64).copysign(x)
    } else {
        x
    }
}

/// The name of the implementation in use.
#[cfg(not(feature = "core-math"))]
pub const IMPLEMENTATION: &str = "platform libm (glibc on Linux)";
/// The name of the implementation in use.
#[cfg(feature = "core-math")]
pub const IMPLEMENTATION: &str = "CORE-MATH (correctly rounded)";

#[cfg(test)]
mod tests {
    #[test]
    fn trunc_is_f64_trunc() {
        let mut rng = crate::rng::RunRng::new(5);
        let special = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            0.999_999_999_999_999_9,
            -2.5,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            9.2e18,
            -9.3e18,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let random = (0..1_000_000).map(|i| {
            let u = rng.uniform() * 2.0 - 1.0;
            match i % 4 {
                0 => u * 1000.0,
                1 => u * 1e16,
                2 => f64::from_bits(rng.uniform().to_bits() ^ ((i as u64) << 52)),
                _ => u,
            }
        });
        for x in special.into_iter().chain(random) {
            assert_eq!(
                super::trunc(x).to_bits(),
                x.trunc().to_bits(),
                "trunc {x:e}"
            );
        }
        assert!(super::trunc(f64::NAN).is_nan());
    }

    #[test]
    fn sin_cos_has_the_bits_of_sin_and_cos() {
        let mut rng = crate::rng::RunRng::new(3);
        for i in 0..200_000 {
            // Headings and heading-plus-angle sums, with a few large arguments.
            let x = (rng.uniform() * 2.0 - 1.0) * if i % 100 == 0 { 1e6 } else { 8.0 };
            let (s, c) = super::sin_cos(x);
            assert_eq!(s.to_bits(), super::sin(x).to_bits(), "sin {x}");
            assert_eq!(c.to_bits(), super::cos(x).to_bits(), "cos {x}");
        }
    }
}
