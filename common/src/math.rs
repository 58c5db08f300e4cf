//! The transcendental functions of evaluation, in one place, because they decide bits.
//!
//! Every exp, sin, cos, atan and atan2 in the evaluation core goes through
//! this module (`shared/design/architecture.md`, "Rules of the house";
//! `spec/domains.md` section 1). The goldens were computed with Debian 12's
//! glibc 2.36, which Rust's `f64::exp` and friends call on Linux; the
//! alternative is the correctly rounded `core-math` crate, which would make
//! the bits independent of the platform's libm. Which one is used is decided
//! here and only here; see the README ("Exactness") for the measurement.

/// e^x, as the platform's libm computes it.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    x.exp()
}

/// sin(x), as the platform's libm computes it.
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    x.sin()
}

/// cos(x), as the platform's libm computes it.
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    x.cos()
}

/// atan(x), as the platform's libm computes it.
#[inline(always)]
pub fn atan(x: f64) -> f64 {
    x.atan()
}

/// atan2(y, x), as the platform's libm computes it.
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    y.atan2(x)
}

/// The name of the implementation in use, reported by `worker fingerprint`.
pub const IMPLEMENTATION: &str = "platform libm (glibc on Linux)";
