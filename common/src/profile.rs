//! The two fidelity profiles: the network scalar type and one hook per quirk.
//!
//! `docs/spec/domains.md` section 7 lists every behaviour in which `original`
//! (bit for bit the original experiment code, IEEE f32 where it used
//! `float`) differs from `corrected` (f64, true pi, bugs fixed). Each row of
//! that table is one item of [`Profile`] below, so the quirks live here and
//! nowhere else; the domain code calls the hooks and is written once. The
//! hooks are associated functions of zero-sized types, monomorphised per
//! profile, so the `corrected` path pays nothing for `original`'s quirks.

use std::fmt::Debug;
use std::ops::{Add, Div, Mul, Neg, Sub};

use crate::cppn::QUERY_LANES;
use crate::domain::Body;
use crate::genome::Activation;
use crate::math;
use crate::math::lanes::{self, EXP_BATCH};
use crate::names::ProfileKind;

/// The number type of CPPNs and substrate brains: f64 (`corrected`) or f32
/// (`original`). The activation functions are the profile's exact formulas
/// (`docs/spec/evolution.md` sections 1 and 2).
pub trait Scalar:
    Copy
    + Debug
    + Default
    + PartialOrd
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Send
    + Sync
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Rounds (f32) or keeps (f64) an f64 value.
    fn from_f64(v: f64) -> Self;
    /// Widens (f32) or keeps (f64).
    fn to_f64(self) -> f64;
    /// |x|.
    fn abs(self) -> Self;
    /// CPPN bipolar sigmoid, `2/(1+exp(-4.9x)) - 1`.
    fn bipolar_sigmoid(self) -> Self;
    /// CPPN Gaussian, `2*exp(-(2.5x)^2) - 1`.
    fn gaussian(self) -> Self;
    /// CPPN sine, `sin(2x)`.
    fn sine(self) -> Self;
    /// Substrate neuron activation, `1/(1+exp(-4.9x))`.
    fn sigmoid(self) -> Self;
    /// [`Scalar::sigmoid`] of the first `n` of [`EXP_BATCH`] values (at
    /// least: the rest are unspecified) with the lane `exp`, `W` lanes at a
    /// time (`crate::math::lanes`; W = 0: one scalar call each), with
    /// exactly the bits of the scalar formula. Width 4 or 8 belongs inside a
    /// function compiled with AVX2+FMA or AVX-512 (elsewhere the result is
    /// the same, only slow).
    fn sigmoid_batch<const W: usize>(v: &[Self; EXP_BATCH], n: usize) -> [Self; EXP_BATCH];
    /// The CPPN activation `act` of the first `W` of [`QUERY_LANES`] values
    /// (the rest unspecified) with the lane transcendentals (W = 0: every
    /// value, one scalar call each), with exactly the bits of
    /// [`Scalar::bipolar_sigmoid`], [`Scalar::gaussian`], [`Scalar::sine`]
    /// or `abs`; the same width rule as [`Scalar::sigmoid_batch`].
    fn cppn_batch<const W: usize>(act: Activation, v: &[Self; QUERY_LANES]) -> [Self; QUERY_LANES];
}

/// Slope of both sigmoids (`docs/spec/evolution.md` sections 1 and 2).
pub const SIGMOID_SLOPE: f64 = 4.9;
/// Width factor of the CPPN Gaussian (`docs/spec/evolution.md` section 1).
pub const GAUSSIAN_SCALE: f64 = 2.5;
/// Frequency factor of the CPPN sine (`docs/spec/evolution.md` section 1).
pub const SINE_SCALE: f64 = 2.0;

impl Scalar for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn bipolar_sigmoid(self) -> Self {
        2.0 / (1.0 + math::exp(-SIGMOID_SLOPE * self)) - 1.0
    }
    #[inline(always)]
    fn gaussian(self) -> Self {
        let t = GAUSSIAN_SCALE * self;
        2.0 * math::exp(-(t * t)) - 1.0
    }
    #[inline(always)]
    fn sine(self) -> Self {
        math::sin(SINE_SCALE * self)
    }
    #[inline(always)]
    fn sigmoid(self) -> Self {
        1.0 / (1.0 + math::exp(-SIGMOID_SLOPE * self))
    }
    #[inline(always)]
    fn sigmoid_batch<const W: usize>(v: &[Self; EXP_BATCH], n: usize) -> [Self; EXP_BATCH] {
        if W == 0 {
            return v.map(Scalar::sigmoid);
        }
        let e = lanes::exp_wide::<W, EXP_BATCH>(&v.map(|x| -SIGMOID_SLOPE * x), n);
        e.map(|e| 1.0 / (1.0 + e))
    }
    #[inline(always)]
    fn cppn_batch<const W: usize>(act: Activation, v: &[Self; QUERY_LANES]) -> [Self; QUERY_LANES] {
        const Q: usize = QUERY_LANES;
        match act {
            Activation::Abs => v.map(f64::abs),
            _ if W == 0 => v.map(|x| match act {
                Activation::BipolarSigmoid => x.bipolar_sigmoid(),
                Activation::Gaussian => x.gaussian(),
                _ => x.sine(),
            }),
            Activation::BipolarSigmoid => {
                let e = lanes::exp_wide::<W, Q>(&v.map(|x| -SIGMOID_SLOPE * x), W);
                e.map(|e| 2.0 / (1.0 + e) - 1.0)
            }
            Activation::Gaussian => {
                let e = lanes::exp_wide::<W, Q>(
                    &v.map(|x| {
                        let t = GAUSSIAN_SCALE * x;
                        -(t * t)
                    }),
                    W,
                );
                e.map(|e| 2.0 * e - 1.0)
            }
            Activation::Sine => lanes::sin_wide::<W, Q>(&v.map(|x| SINE_SCALE * x), W),
        }
    }
}

/// The original's f32 formulas (`docs/spec/evolution.md` sections 1 and 2):
/// f32 arithmetic, the transcendental in f64 on the widened argument.
impl Scalar for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    /// `2f/(1f + f32(exp(f64(-4.9f*x)))) - 1f`.
    #[inline(always)]
    fn bipolar_sigmoid(self) -> Self {
        let e = math::exp((-(SIGMOID_SLOPE as f32) * self) as f64) as f32;
        2.0f32 / (1.0f32 + e) - 1.0f32
    }
    /// `f32(2*exp(-(f64(x)*2.5)^2) - 1)`.
    #[inline(always)]
    fn gaussian(self) -> Self {
        let t = self as f64 * GAUSSIAN_SCALE;
        (2.0 * math::exp(-(t * t)) - 1.0) as f32
    }
    /// `f32(sin(f64(2f*x)))`.
    #[inline(always)]
    fn sine(self) -> Self {
        math::sin((SINE_SCALE as f32 * self) as f64) as f32
    }
    /// `1f/(1f + f32(exp(f64(-4.9f*x))))`.
    #[inline(always)]
    fn sigmoid(self) -> Self {
        let e = math::exp((-(SIGMOID_SLOPE as f32) * self) as f64) as f32;
        1.0f32 / (1.0f32 + e)
    }
    /// The same f32 operations around the lane `f32(exp(f64))`.
    #[inline(always)]
    fn sigmoid_batch<const W: usize>(v: &[Self; EXP_BATCH], n: usize) -> [Self; EXP_BATCH] {
        if W == 0 {
            return v.map(Scalar::sigmoid);
        }
        let e = lanes::exp_f32_wide::<W, EXP_BATCH>(&v.map(|x| -(SIGMOID_SLOPE as f32) * x), n);
        e.map(|e| 1.0f32 / (1.0f32 + e))
    }
    /// The same f32 and f64 operations around the lane transcendentals.
    #[inline(always)]
    fn cppn_batch<const W: usize>(act: Activation, v: &[Self; QUERY_LANES]) -> [Self; QUERY_LANES] {
        const Q: usize = QUERY_LANES;
        match act {
            Activation::Abs => v.map(f32::abs),
            _ if W == 0 => v.map(|x| match act {
                Activation::BipolarSigmoid => x.bipolar_sigmoid(),
                Activation::Gaussian => x.gaussian(),
                _ => x.sine(),
            }),
            Activation::BipolarSigmoid => {
                let e = lanes::exp_f32_wide::<W, Q>(&v.map(|x| -(SIGMOID_SLOPE as f32) * x), W);
                e.map(|e| 2.0f32 / (1.0f32 + e) - 1.0f32)
            }
            Activation::Gaussian => {
                let e = lanes::exp_wide::<W, Q>(
                    &v.map(|x| {
                        let t = x as f64 * GAUSSIAN_SCALE;
                        -(t * t)
                    }),
                    W,
                );
                e.map(|e| (2.0 * e - 1.0) as f32)
            }
            Activation::Sine => {
                lanes::sin_wide::<W, Q>(&v.map(|x| (SINE_SCALE as f32 * x) as f64), W)
                    .map(|s| s as f32)
            }
        }
    }
}

/// A 2-D point in world coordinates (f64 in both profiles).
pub type Point = (f64, f64);

/// Which patrol action the discrete controller chose (`docs/spec/domains.md` section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatrolChoice {
    /// Drive forward, with the reflex.
    Forward,
    /// v = 0, h -= tau.
    Left,
    /// v = 0, h += tau.
    Right,
    /// v = 0, no turn (`original` with a NaN output).
    Halt,
}

/// pi as the original wrote it for headings and team starts (`docs/spec/domains.md` section 7).
#[allow(clippy::approx_constant)]
pub const ORIGINAL_PI_HEADING: f64 = 3.14;
/// pi as the original wrote it in the pie-slice bearing (`docs/spec/domains.md` section 3).
#[allow(clippy::approx_constant)]
pub const ORIGINAL_PI_BEARING: f64 = 3.1415926;

/// One evaluation fidelity profile (`docs/spec/domains.md` section 7): the network
/// scalar plus one hook per row of the profile table.
pub trait Profile: Copy + Default + Debug + Send + Sync + 'static {
    /// Number type of CPPNs and brains.
    type Net: Scalar;
    /// Which profile this is.
    const KIND: ProfileKind;

    /// Substrate x coordinates of a group of n, spread evenly from -1 to 1
    /// (`docs/spec/evolution.md` section 2), as network scalars.
    fn substrate_xs(n: usize) -> Vec<Self::Net>;
    /// Substrate y coordinate written as the f64 literal `y`.
    fn substrate_y(y: f64) -> Self::Net {
        Self::Net::from_f64(y)
    }
    /// Rangefinder angles, n spread evenly from a to b (`docs/spec/domains.md` section 1).
    fn rangefinder_angles(n: usize, a: f64, b: f64) -> Vec<f64>;
    /// The value of pi in degree conversions of headings and team starts.
    const HEADING_PI: f64;
    /// Patrol turn increment tau (`docs/spec/domains.md` section 2).
    fn patrol_tau(dt: f64, omega_num: f64, omega_den: f64) -> f64;
    /// The discrete patrol choice from outputs [left, forward, right].
    fn patrol_choice(o: [Self::Net; 3]) -> PatrolChoice;
    /// Team-patrol start of robot r (`docs/spec/domains.md` section 2a).
    fn team_start(r: usize, x: f64, y0: f64, spacing: f64) -> Point;
    /// Maze-robot continuous control: (v, heading change) from outputs
    /// [o0, o1, o2] (`docs/spec/domains.md` section 3).
    fn maze_control(o: [Self::Net; 3], speed: f64, turn: f64, dt: f64) -> (f64, f64);
    /// dt in the position update.
    fn move_dt(dt: f64) -> f64;
    /// The index of the pie slice (0 front, 1 right, 2 back, 3 left) that
    /// holds goal g seen from p with heading h (`docs/spec/domains.md` section 3).
    fn pie_slice(g: Point, p: Point, h: f64) -> usize;
    /// [`Profile::pie_slice`] of the body's position and heading, bit for
    /// bit, taking any sine and cosine it needs from the body's memo (which
    /// the move fills in its lanes).
    #[inline]
    fn pie_slice_of(g: Point, body: &mut Body) -> usize {
        Self::pie_slice(g, body.pos(), body.h)
    }
    /// The pie target of step 1, if the profile overrides it:
    /// `original` uses (395, 184) in the dual task, (100, 100) in two rooms.
    fn first_step_pie_target(two_rooms: bool) -> Option<Point>;
    /// Whether the hallway's pie slices point at food item 0 from step 2 (`original`).
    const HALLWAY_PIE_AT_FOOD: bool;
    /// Whether MT/SPG use brain 1 on the first foraging step (`corrected`) or brain 0.
    const FORAGING_BRAIN_FROM_FIRST_STEP: bool;
    /// Whether the foraging and two-rooms distance terms are measured from
    /// the template robot's start (`original`) instead of the live robot.
    const DISTANCE_FROM_TEMPLATE: bool;
    /// Team patrol 2M/3M/MM: robot r's outputs are `V_m[stride*r + k]`,
    /// stride 4 (`corrected`) or 3 (`original`).
    const TEAM_OUTPUT_STRIDE: usize;
    /// Two rooms MT/SPG: band test (`corrected`) or the original's counter.
    const TWO_ROOMS_COUNTER: bool;
    /// The "within radius" test of food items and waypoints.
    fn within(d: f64, radius: f64) -> bool;
    /// Foraging score from n collected and distance d (section 3a; n < 4).
    fn foraging_score(n: u32, d: f64, dmax: f64, items: f64) -> f64;
    /// Two-rooms score from n reached and distance d (section 3b; n < 15).
    fn two_rooms_score(n: u32, d: f64, dmax: f64, divisor: f64) -> f64;
    /// The value that replaces a negative environment score.
    const NEGATIVE_SCORE_FLOOR: f64;
}

/// The default profile: f64 everywhere, true pi, bugs fixed.
#[derive(Debug, Clone, Copy, Default)]
pub struct Corrected;

/// Bit for bit the original experiment code.
#[derive(Debug, Clone, Copy, Default)]
pub struct Original;

/// `x_k = a + k * ((b - a) / (n - 1))` in f64 (`docs/spec/domains.md` section 1);
/// a group of one sits at the midpoint of a and b.
pub fn spread_exact(n: usize, a: f64, b: f64) -> Vec<f64> {
    if n == 1 {
        return vec![(a + b) / 2.0];
    }
    let step = (b - a) / (n - 1) as f64;
    (0..n).map(|k| a + k as f64 * step).collect()
}

/// `x_0 = a, x_{k+1} = x_k + step` with the same step, in f64.
pub fn spread_accumulated(n: usize, a: f64, b: f64) -> Vec<f64> {
    if n == 1 {
        return vec![(a + b) / 2.0];
    }
    let step = (b - a) / (n - 1) as f64;
    let mut x = a;
    (0..n)
        .map(|_| {
            let v = x;
            x += step;
            v
        })
        .collect()
}

/// The pie-slice boundaries in degrees: front [315, 45), right [45, 135),
/// back [135, 225), left [225, 315) (`docs/spec/domains.md` section 3).
pub const PIE_BOUNDS: [f64; 4] = [315.0, 45.0, 135.0, 225.0];

/// `corrected`'s pie slice by its formula (`docs/spec/domains.md` section 3):
/// the bearing `(atan2(dy, dx) - h) / pi * 180` modulo 360 against [`PIE_BOUNDS`].
#[inline]
pub fn pie_slice_exact(dy: f64, dx: f64, h: f64) -> usize {
    let pi = std::f64::consts::PI;
    let mut b = (math::atan2(dy, dx) - h) / pi * 180.0;
    b = b.rem_euclid(360.0);
    if b >= 360.0 {
        b -= 360.0;
    }
    // The spec's comparisons, kept literally: a NaN bearing falls through to "left".
    #[allow(clippy::manual_range_contains)]
    if b >= PIE_BOUNDS[0] || b < PIE_BOUNDS[1] {
        0
    } else if b < PIE_BOUNDS[2] {
        1
    } else if b < PIE_BOUNDS[3] {
        2
    } else {
        3
    }
}

/// Coefficients of the Abramowitz and Stegun 4.4.49 approximation
/// `atan x = x (1 + a2 x^2 + ... + a16 x^16)` on [0, 1], error at most 2e-8.
const ATAN_AS: [f64; 8] = [
    -0.333_331_452_8,
    0.199_935_508_5,
    -0.142_088_994_4,
    0.106_562_639_3,
    -0.075_289_640_0,
    0.042_909_613_8,
    -0.016_165_736_7,
    0.002_866_225_7,
];

/// atan t for t in [0, 1] by [`ATAN_AS`] (plain multiply and add: `mul_add`
/// would call libm's software fma on a CPU target without FMA).
#[inline(always)]
fn atan_estimate(t: f64) -> f64 {
    let t2 = t * t;
    let mut q = ATAN_AS[7];
    for &c in ATAN_AS[..7].iter().rev() {
        q = q * t2 + c;
    }
    t * (q * t2 + 1.0)
}

/// How close (degrees) the estimated bearing may come to a slice boundary
/// before [`pie_slice_estimate`] declines: the estimate is within 1.3e-6
/// degrees of the true bearing (2e-8 rad from the approximation plus
/// roundings) and the exact formula within 1e-12, so 1e-4 is 80 times the
/// sum.
const PIE_MARGIN_DEGREES: f64 = 1e-4;

/// How close `|q|` (the rotated goal's y / x) may come to 1 before
/// [`original_pie_estimate`] declines. Every slice boundary of `original`'s
/// bearing (-45, 45, 135 and 225 degrees, of [`ORIGINAL_PI_BEARING`]) is at
/// atan(q) = +-45 degrees, that is |q| = tan(3.1415926 / 4) = 1 - 2.7e-8.
/// The formula rounds its bearing to f32 twice (atan in degrees, then
/// plus 180), which moves it by at most 2.2e-5 degrees, or 7.7e-7 in q near
/// |q| = 1 (d atan / dq = 1/2 there); 4e-5 is 50 times the sum (1.1e-3
/// degrees, about the margin the earlier atan estimate had).
const ORIGINAL_PIE_MARGIN_Q: f64 = 4e-5;

/// `original`'s pie slice from the rotated goal's `q = y / x` and the sign
/// of x (x != 0), without CORE-MATH's `atan`, when it is sure (`None`
/// otherwise: the formula decides). The formula's bearing is atan(q) in
/// degrees (of [`ORIGINAL_PI_BEARING`]), plus 180 when x is not positive,
/// and its slices are front [-45, 45), right [45, 135), back [135, 225) and
/// left elsewhere. atan is increasing and its bearing meets a boundary only
/// at |q| = 1 (see [`ORIGINAL_PIE_MARGIN_Q`]), so away from it the slice
/// follows from q's side of +-1 and the sign of x: x > 0 gives front for
/// |q| < 1, right for q > 1 and left for q < -1; x < 0 gives back, left and
/// right. (Written out by hand: a comparison, where an atan estimate's
/// polynomial and divisions were 7% of the dual task's time in `perf`.)
#[inline]
pub fn original_pie_estimate(q: f32, x_positive: bool) -> Option<usize> {
    let t = (q as f64).abs();
    if !t.is_finite() || (t - 1.0).abs() < ORIGINAL_PIE_MARGIN_Q {
        return None;
    }
    Some(match (t < 1.0, q > 0.0, x_positive) {
        (true, _, true) => 0,
        (true, _, false) => 2,
        (false, true, true) | (false, false, false) => 1,
        (false, false, true) | (false, true, false) => 3,
    })
}

/// The angle `original`'s pie slice rotates the goal by: `f32(-h)`.
#[inline]
fn original_pie_angle(h: f64) -> f64 {
    (-h as f32) as f64
}

/// [`original_pie_slice_turned`] decides only when the larger of the
/// rotated goal's f32 coordinates is at least this far from 0.
const ORIGINAL_PIE_TURNED_MIN: f32 = 1e-3;
/// ... and the smaller is below the larger by at least this share of it.
const ORIGINAL_PIE_TURNED_MARGIN: f32 = 1e-3;
/// ... and the goal and the robot lie within this of the origin in each
/// coordinate (the arenas are below 1,000).
const ORIGINAL_PIE_TURNED_REACH: f64 = 2_500.0;

/// [`original_pie_slice`] from `(sin h, cos h)` of the heading instead of
/// the sine and cosine of its rotation a = f32(-h), when that decides the
/// slice (else `None`, and the caller computes them).
///
/// The rotation by -h instead of a: a = -h + d with |d| <= 2^-24 pi for
/// |h| <= pi, so (-sin h, cos h) lie within |d| < 2e-7 of (sin a, cos a),
/// and the rotated goal moves by less than 3e-7 of its length |o| (plus
/// roundings near 1e-13 absolute, and one f32 ulp, 1.2e-7 relative). The
/// larger of its coordinates is at least |o|/sqrt 2. So when that one is at
/// least [`ORIGINAL_PIE_TURNED_MIN`] and the smaller is below it by the
/// share [`ORIGINAL_PIE_TURNED_MARGIN`], the formula's coordinates have the
/// same signs and the same larger one, and its q = y / x lies on the same
/// side of +-1 by far more than the estimate's margin (or is infinite, or x
/// is 0, which give the same slices): front or back by the sign of x when
/// x is the larger, right or left by the sign of y when y is. The move's
/// lanes then skip the rotation's sine and cosine (one lane of the seven
/// `original` used; `docs/performance.md` section 6, fifth round).
#[inline]
pub fn original_pie_slice_turned(g: Point, p: Point, h: f64, (s, c): (f64, f64)) -> Option<usize> {
    let reach = ORIGINAL_PIE_TURNED_REACH;
    if !(h.abs() <= std::f64::consts::PI
        && g.0.abs() <= reach
        && g.1.abs() <= reach
        && p.0.abs() <= reach
        && p.1.abs() <= reach)
    {
        return None;
    }
    let (x, y) = original_rotated_goal(g, p, (-s, c));
    let (ax, ay) = (x.abs(), y.abs());
    let keep = 1.0 - ORIGINAL_PIE_TURNED_MARGIN;
    if ax >= ORIGINAL_PIE_TURNED_MIN && ay <= ax * keep {
        Some(if x > 0.0 { 0 } else { 2 })
    } else if ay >= ORIGINAL_PIE_TURNED_MIN && ax <= ay * keep {
        Some(if y > 0.0 { 1 } else { 3 })
    } else {
        None
    }
}

/// `original`'s goal g seen from p, rotated by the angle whose
/// `(sin, cos)` is given, as the f32 coordinates its pie slice reads.
#[inline(always)]
fn original_rotated_goal(g: Point, p: Point, (sa, ca): (f64, f64)) -> (f32, f32) {
    let ox = math::trunc(g.0) - p.0;
    let oy = math::trunc(g.1) - p.1;
    let x = ca * ox - sa * oy;
    let y = sa * ox + ca * oy;
    let x = ((x + p.0) - (p.0 as f32) as f64) as f32;
    let y = ((y + p.1) - (p.1 as f32) as f64) as f32;
    (x, y)
}

/// `original`'s pie slice of goal g from p, given `(sin a, cos a)` of the
/// rotation [`original_pie_angle`] of the heading.
#[inline(always)]
fn original_pie_slice(g: Point, p: Point, sc: (f64, f64)) -> usize {
    let (x, y) = original_rotated_goal(g, p, sc);
    let ang: f32 = if x == 0.0 {
        if y > 0.0 { 90.0 } else { 270.0 }
    } else {
        let q = y / x;
        if let Some(slice) = original_pie_estimate(q, x > 0.0) {
            return slice;
        }
        let mut ang = (math::atan(q as f64) / ORIGINAL_PI_BEARING * 180.0) as f32;
        // Written as in the spec: NaN (not > 0) also adds 180.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(x > 0.0) {
            ang += 180.0f32;
        }
        ang
    };
    // Slices [lo, hi) in order front, right, back, left; front is [315, 405).
    const SLICES: [(f32, f32); 4] = [
        (315.0, 405.0),
        (45.0, 135.0),
        (135.0, 225.0),
        (225.0, 315.0),
    ];
    let wide = ang as f64 + 360.0;
    for (i, &(lo, hi)) in SLICES.iter().enumerate() {
        if (lo <= ang && ang < hi) || (lo as f64 <= wide && wide < hi as f64) {
            return i;
        }
    }
    // Unreachable for finite inputs (exactly one slice holds); a NaN
    // bearing turns on no slice in the original, signalled by 4.
    4
}

/// The `corrected` pie slice without CORE-MATH's `atan2`, when it is sure:
/// the bearing from a cheap `atan2` (error below 2e-8 rad), and `None`
/// (use [`pie_slice_exact`]) when it falls within [`PIE_MARGIN_DEGREES`] of
/// a boundary, or for zero or non-finite offsets. Far from every boundary
/// the exact formula's bearing is on the same side of each, so the slice is
/// the same; written by hand because the slice needs only the side of four
/// boundaries, which no crate's `atan2` offers cheaper than CORE-MATH's.
#[inline]
pub fn pie_slice_estimate(dy: f64, dx: f64, h: f64) -> Option<usize> {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (dx.abs(), dy.abs());
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    if !(hi > 0.0 && dx.is_finite() && dy.is_finite() && h.is_finite()) {
        return None;
    }
    let mut a = atan_estimate(lo / hi);
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if dx < 0.0 {
        a = PI - a;
    }
    if dy < 0.0 {
        a = -a;
    }
    let mut b = (a - h) / PI * 180.0;
    while b < 0.0 {
        b += 360.0;
    }
    while b >= 360.0 {
        b -= 360.0;
    }
    if PIE_BOUNDS
        .iter()
        .any(|&bound| (b - bound).abs() < PIE_MARGIN_DEGREES)
    {
        return None;
    }
    // b is finite here; the same comparisons as the formula's.
    #[allow(clippy::manual_range_contains)]
    Some(if b >= PIE_BOUNDS[0] || b < PIE_BOUNDS[1] {
        0
    } else if b < PIE_BOUNDS[2] {
        1
    } else if b < PIE_BOUNDS[3] {
        2
    } else {
        3
    })
}

impl Profile for Corrected {
    type Net = f64;
    const KIND: ProfileKind = ProfileKind::Corrected;

    fn substrate_xs(n: usize) -> Vec<f64> {
        spread_exact(n, -1.0, 1.0)
    }
    fn rangefinder_angles(n: usize, a: f64, b: f64) -> Vec<f64> {
        spread_exact(n, a, b)
    }
    const HEADING_PI: f64 = std::f64::consts::PI;
    fn patrol_tau(dt: f64, omega_num: f64, omega_den: f64) -> f64 {
        dt * (omega_num / omega_den)
    }
    #[inline]
    fn patrol_choice(o: [f64; 3]) -> PatrolChoice {
        if o[1] >= o[0] && o[1] >= o[2] {
            PatrolChoice::Forward
        } else if o[0] >= o[1] && o[0] >= o[2] {
            PatrolChoice::Left
        } else {
            PatrolChoice::Right
        }
    }
    fn team_start(r: usize, x: f64, y0: f64, spacing: f64) -> Point {
        (x, y0 + spacing * r as f64)
    }
    #[inline]
    fn maze_control(o: [f64; 3], speed: f64, turn: f64, dt: f64) -> (f64, f64) {
        (speed * o[1], ((o[2] - o[0]) * turn) * dt)
    }
    #[inline]
    fn move_dt(dt: f64) -> f64 {
        dt
    }
    #[inline]
    fn pie_slice(g: Point, p: Point, h: f64) -> usize {
        let (dy, dx) = (g.1 - p.1, g.0 - p.0);
        if let Some(slice) = pie_slice_estimate(dy, dx, h) {
            return slice;
        }
        pie_slice_exact(dy, dx, h)
    }
    fn first_step_pie_target(_two_rooms: bool) -> Option<Point> {
        None
    }

    const HALLWAY_PIE_AT_FOOD: bool = false;
    const FORAGING_BRAIN_FROM_FIRST_STEP: bool = true;
    const DISTANCE_FROM_TEMPLATE: bool = false;
    const TEAM_OUTPUT_STRIDE: usize = 4;
    const TWO_ROOMS_COUNTER: bool = false;
    #[inline]
    fn within(d: f64, radius: f64) -> bool {
        d < radius
    }
    fn foraging_score(n: u32, d: f64, dmax: f64, items: f64) -> f64 {
        (n as f64 + (1.0 - d / dmax)) / items
    }
    fn two_rooms_score(n: u32, d: f64, dmax: f64, divisor: f64) -> f64 {
        (n as f64 + (1.0 - d / dmax)) / divisor
    }
    const NEGATIVE_SCORE_FLOOR: f64 = 1e-5;
}

/// The first-step pie target of the original's dual task (`docs/spec/domains.md` section 7).
pub const ORIGINAL_FIRST_PIE_DUAL: Point = (395.0, 184.0);
/// The first-step pie target of the original's two rooms (`docs/spec/domains.md` section 7).
pub const ORIGINAL_FIRST_PIE_TWO_ROOMS: Point = (100.0, 100.0);

impl Profile for Original {
    type Net = f32;
    const KIND: ProfileKind = ProfileKind::Original;

    /// `x_0 = -1, x_{k+1} = x_k + 2f / f32(n - 1)`, all f32; a group of one at 0.
    fn substrate_xs(n: usize) -> Vec<f32> {
        if n == 1 {
            return vec![0.0];
        }
        let step = 2.0f32 / (n - 1) as f32;
        let mut x = -1.0f32;
        (0..n)
            .map(|_| {
                let v = x;
                x += step;
                v
            })
            .collect()
    }
    fn rangefinder_angles(n: usize, a: f64, b: f64) -> Vec<f64> {
        spread_accumulated(n, a, b)
    }
    const HEADING_PI: f64 = ORIGINAL_PI_HEADING;
    /// `f64(f32(dt) * (f32(num) / f32(den)))`.
    fn patrol_tau(dt: f64, omega_num: f64, omega_den: f64) -> f64 {
        (dt as f32 * (omega_num as f32 / omega_den as f32)) as f64
    }
    /// The original's difference tests in f32; no test holding (NaN) halts.
    #[inline]
    fn patrol_choice(o: [f32; 3]) -> PatrolChoice {
        if o[1] - o[0] >= 0.0 && o[1] - o[2] >= 0.0 {
            PatrolChoice::Forward
        } else if o[0] - o[1] >= 0.0 && o[0] - o[2] >= 0.0 {
            PatrolChoice::Left
        } else if o[2] - o[0] >= 0.0 && o[2] - o[1] >= 0.0 {
            PatrolChoice::Right
        } else {
            PatrolChoice::Halt
        }
    }
    /// `(x + r * (cos(1.57) * 30), y0 + r * (sin(1.57) * 30))`, 1.57 = (90/180) * 3.14.
    fn team_start(r: usize, x: f64, y0: f64, spacing: f64) -> Point {
        let a = (90.0 / 180.0) * ORIGINAL_PI_HEADING;
        let r = r as f64;
        (
            x + r * (math::cos(a) * spacing),
            y0 + r * (math::sin(a) * spacing),
        )
    }
    /// `v = f64(20f * o1)`, `dh = f64(((o2 - o0) * 4.28f) * f32(dt))`.
    #[inline]
    fn maze_control(o: [f32; 3], speed: f64, turn: f64, dt: f64) -> (f64, f64) {
        let v = (speed as f32 * o[1]) as f64;
        let dh = (((o[2] - o[0]) * turn as f32) * dt as f32) as f64;
        (v, dh)
    }
    #[inline]
    fn move_dt(dt: f64) -> f64 {
        (dt as f32) as f64
    }
    /// The original's rotation-and-atan bearing (`docs/spec/domains.md` section 3).
    #[inline]
    fn pie_slice(g: Point, p: Point, h: f64) -> usize {
        // One CORE-MATH sincos: the bits of the separate sin and cos calls.
        original_pie_slice(g, p, math::sin_cos(original_pie_angle(h)))
    }
    #[inline]
    fn pie_slice_of(g: Point, body: &mut Body) -> usize {
        if let Some(sc) = body.heading_sin_cos()
            && let Some(slice) = original_pie_slice_turned(g, body.pos(), body.h, sc)
        {
            return slice;
        }
        let sc = body.aux_sin_cos(original_pie_angle);
        original_pie_slice(g, body.pos(), sc)
    }
    fn first_step_pie_target(two_rooms: bool) -> Option<Point> {
        Some(if two_rooms {
            ORIGINAL_FIRST_PIE_TWO_ROOMS
        } else {
            ORIGINAL_FIRST_PIE_DUAL
        })
    }
    const HALLWAY_PIE_AT_FOOD: bool = true;
    const FORAGING_BRAIN_FROM_FIRST_STEP: bool = false;
    const DISTANCE_FROM_TEMPLATE: bool = true;
    const TEAM_OUTPUT_STRIDE: usize = 3;
    const TWO_ROOMS_COUNTER: bool = true;
    /// `f32(d) < f32(radius)`.
    #[inline]
    fn within(d: f64, radius: f64) -> bool {
        (d as f32) < radius as f32
    }
    /// `f64((f32(n) + f32(1 - d/Dmax)) / 4f)`.
    fn foraging_score(n: u32, d: f64, dmax: f64, items: f64) -> f64 {
        ((n as f32 + (1.0 - d / dmax) as f32) / items as f32) as f64
    }
    /// `f64(f32(n) + f32(1 - d/Dmax)) / 16`.
    fn two_rooms_score(n: u32, d: f64, dmax: f64, divisor: f64) -> f64 {
        (n as f32 + (1.0 - d / dmax) as f32) as f64 / divisor
    }
    /// `f64(1e-5f)`.
    const NEGATIVE_SCORE_FLOOR: f64 = 1e-5f32 as f64;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::patrol::OMEGA_NUM;

    #[test]
    fn original_substrate_xs_match_the_spec_values() {
        // docs/spec/evolution.md section 2, f32 accumulated coordinates.
        let x6: Vec<f64> = Original::substrate_xs(6)
            .iter()
            .map(|&v| v as f64)
            .collect();
        assert_eq!(
            x6,
            [
                -1.0,
                -0.6000000238418579,
                -0.20000001788139343,
                0.19999998807907104,
                0.6000000238418579,
                1.0
            ]
        );
        let x10: Vec<f64> = Original::substrate_xs(10)
            .iter()
            .map(|&v| v as f64)
            .collect();
        assert_eq!(
            x10,
            [
                -1.0,
                -0.7777777910232544,
                -0.5555555820465088,
                -0.3333333730697632,
                -0.11111114919185638,
                0.11111107468605042,
                0.3333333134651184,
                0.555555522441864,
                0.7777777314186096,
                0.9999999403953552
            ]
        );
        let x4: Vec<f64> = Original::substrate_xs(4)
            .iter()
            .map(|&v| v as f64)
            .collect();
        assert_eq!(x4, [-1.0, -0.3333333134651184, 0.3333333730697632, 1.0]);
        assert_eq!(Original::substrate_xs(1), [0.0]);
        assert_eq!(Corrected::substrate_xs(3), [-1.0, 0.0, 1.0]);
    }

    #[test]
    fn rangefinder_angles_match_the_spec_values() {
        // docs/spec/domains.md sections 2 and 3.
        assert_eq!(
            Corrected::rangefinder_angles(6, -1.3398, 1.3398),
            [
                -1.3398,
                -0.80388,
                -0.26796,
                0.2679600000000002,
                0.8038800000000001,
                1.3398
            ]
        );
        assert_eq!(
            Original::rangefinder_angles(6, -1.3398, 1.3398),
            [
                -1.3398,
                -0.80388,
                -0.26796,
                0.2679600000000001,
                0.8038800000000001,
                1.3398000000000003
            ]
        );
        assert_eq!(
            Corrected::rangefinder_angles(5, -1.3398, 1.3398),
            [-1.3398, -0.6699, 0.0, 0.6698999999999999, 1.3398]
        );
        assert_eq!(
            Original::rangefinder_angles(5, -1.3398, 1.3398),
            [-1.3398, -0.6699, 0.0, 0.6699, 1.3398]
        );
    }

    #[test]
    fn patrol_tau_matches_the_spec_values() {
        assert_eq!(
            Corrected::patrol_tau(0.033, OMEGA_NUM, 3.0),
            0.033 * (OMEGA_NUM / 3.0)
        );
        assert_eq!(
            Original::patrol_tau(0.033, OMEGA_NUM, 3.0),
            0.06908000260591507
        );
    }

    #[test]
    fn original_move_dt_matches_the_spec_values() {
        assert_eq!(Original::move_dt(0.033), 0.032999999821186066);
        assert_eq!(Original::move_dt(0.2), 0.20000000298023224);
        assert_eq!(Original::move_dt(0.1), 0.10000000149011612);
        assert_eq!(Original::NEGATIVE_SCORE_FLOOR, 9.999999747378752e-06);
    }

    #[test]
    fn pie_slices_ahead_right_behind_left() {
        // Heading 0 faces +x; y grows downward, so +y is to the right.
        let p = (100.0, 100.0);
        for h in [0.0, 1.0, -2.5] {
            let (s, c) = (f64::sin(h), f64::cos(h));
            let at = |fwd: f64, right: f64| (p.0 + c * fwd - s * right, p.1 + s * fwd + c * right);
            for (goal, slice) in [
                (at(50.0, 0.0), 0),
                (at(0.0, 50.0), 1),
                (at(-50.0, 0.0), 2),
                (at(0.0, -50.0), 3),
            ] {
                assert_eq!(
                    Corrected::pie_slice(goal, p, h),
                    slice,
                    "corrected h={h} slice {slice}"
                );
                // The original truncates the goal: use integer goals.
                let g = (goal.0.round(), goal.1.round());
                assert_eq!(
                    Original::pie_slice(g, p, h),
                    slice,
                    "original h={h} slice {slice}"
                );
            }
        }
    }

    /// The Abramowitz and Stegun approximation stays within its stated
    /// 2e-8 (the margin of `pie_slice_estimate` assumes 1.3e-6 degrees):
    /// sampled every 1e-7 on [0, 1], where the error's slope is below 1e-5,
    /// so between samples it moves by less than 1e-12.
    #[test]
    fn the_atan_approximation_is_within_its_bound() {
        let mut worst: f64 = 0.0;
        for i in 0..=10_000_000u32 {
            let t = f64::from(i) / 1e7;
            worst = worst.max((atan_estimate(t) - t.atan()).abs());
        }
        assert!(worst < 2.2e-8, "worst error {worst:e}");
    }

    /// The estimate gives the exact formula's slice wherever it answers:
    /// random goals and headings, goals placed within a hair of each slice
    /// boundary, axis-aligned and zero offsets, non-finite values.
    #[test]
    fn the_pie_slice_estimate_agrees_with_the_formula() {
        let mut rng = crate::rng::RunRng::new(17);
        let mut declined = 0;
        let n = 400_000;
        for i in 0..n {
            let h = (rng.uniform() * 2.0 - 1.0)
                * std::f64::consts::PI
                * if i % 7 == 0 { 1.2 } else { 1.0 };
            let (dy, dx) = if i % 4 == 0 {
                // Near a boundary: bearing = h + 45 + 90k degrees + a hair.
                let k = rng.below(4) as f64;
                let hair = (rng.uniform() * 2.0 - 1.0) * [1e-3, 1e-6, 1e-9, 1e-13][rng.below(4)];
                let t = h + (45.0 + 90.0 * k) / 180.0 * std::f64::consts::PI + hair;
                let r = 1.0 + rng.uniform() * 500.0;
                (r * t.sin(), r * t.cos())
            } else if i % 4 == 1 {
                let axis = [
                    (0.0, 1.0),
                    (1.0, 0.0),
                    (0.0, -1.0),
                    (-1.0, 0.0),
                    (0.0, 0.0),
                    (-0.0, -0.0),
                ];
                let (y, x) = axis[rng.below(axis.len())];
                (y * rng.uniform() * 100.0, x * rng.uniform() * 100.0)
            } else {
                (
                    (rng.uniform() * 2.0 - 1.0) * 600.0,
                    (rng.uniform() * 2.0 - 1.0) * 600.0,
                )
            };
            match pie_slice_estimate(dy, dx, h) {
                Some(s) => assert_eq!(s, pie_slice_exact(dy, dx, h), "dy={dy:e} dx={dx:e} h={h:e}"),
                None => declined += 1,
            }
        }
        for (dy, dx, h) in [
            (f64::NAN, 1.0, 0.0),
            (1.0, f64::INFINITY, 0.0),
            (1.0, 1.0, f64::NAN),
            (0.0, 0.0, 1.0),
        ] {
            assert_eq!(pie_slice_estimate(dy, dx, h), None);
        }
        // Declines only within the margin of a boundary (3/16 of the cases:
        // the hairs below 1e-3 rad) and at zero offsets (1/12): 0.27 n.
        assert!(declined * 10 < n * 3, "declined {declined} of {n}");
    }

    /// `original`'s estimate gives the formula's slice wherever it answers:
    /// random rotated goals, goals within a hair of each boundary, the axes.
    #[test]
    fn the_original_pie_estimate_agrees_with_the_formula() {
        let formula = |q: f32, xpos: bool| -> usize {
            let mut ang = (math::atan(q as f64) / ORIGINAL_PI_BEARING * 180.0) as f32;
            if !xpos {
                ang += 180.0f32;
            }
            let wide = ang as f64 + 360.0;
            for (i, &(lo, hi)) in [
                (315.0f32, 405.0f32),
                (45.0, 135.0),
                (135.0, 225.0),
                (225.0, 315.0),
            ]
            .iter()
            .enumerate()
            {
                if (lo <= ang && ang < hi) || (lo as f64 <= wide && wide < hi as f64) {
                    return i;
                }
            }
            4
        };
        let mut rng = crate::rng::RunRng::new(23);
        let (mut declined, n) = (0, 400_000);
        for i in 0..n {
            let xpos = i % 2 == 0;
            let q = if i % 4 < 2 {
                // A bearing near +-45 degrees (q near +-1) by a hair, in f32.
                let hair = (rng.uniform() * 2.0 - 1.0) * [1e-2, 1e-4, 1e-6, 1e-7][rng.below(4)];
                ((if rng.below(2) == 0 { 1.0 } else { -1.0 }) * (1.0 + hair)) as f32
            } else {
                let m = 10f64.powf(rng.uniform() * 8.0 - 4.0);
                (if rng.below(2) == 0 { m } else { -m }) as f32
            };
            match original_pie_estimate(q, xpos) {
                Some(s) => assert_eq!(s, formula(q, xpos), "q={q:e} xpos={xpos}"),
                None => declined += 1,
            }
        }
        for q in [0.0f32, -0.0, 1.0, -1.0, f32::MAX, f32::MIN_POSITIVE] {
            for xpos in [true, false] {
                if let Some(s) = original_pie_estimate(q, xpos) {
                    assert_eq!(s, formula(q, xpos), "q={q:e}");
                }
            }
        }
        assert_eq!(original_pie_estimate(f32::NAN, true), None);
        assert_eq!(original_pie_estimate(f32::INFINITY, true), None);
        // Declines only within the margin: the near cases are half of all,
        // and of them the hairs of 1e-6 and 1e-7 always, those of 1e-4 40%
        // of the time (4e-5 / 1e-4): about 0.30 n.
        assert!(declined * 3 < n, "declined {declined} of {n}");
    }

    /// The pie slice from the heading's own sine and cosine gives the
    /// formula's slice wherever it answers: goals all over and beyond the
    /// arenas, goals within a hair of each slice boundary, goals at and near
    /// the robot, headings over [-pi, pi] and at its ends.
    #[test]
    fn the_original_pie_slice_from_the_heading_agrees_with_the_formula() {
        let mut rng = crate::rng::RunRng::new(29);
        let (mut declined, n) = (0, 400_000);
        for i in 0..n {
            let p = (rng.uniform() * 800.0 - 100.0, rng.uniform() * 800.0 - 100.0);
            let h = match i % 50 {
                0 => std::f64::consts::PI,
                1 => -std::f64::consts::PI,
                2 => 0.0,
                3 => -0.0,
                _ => (rng.uniform() * 2.0 - 1.0) * std::f64::consts::PI,
            };
            let g = match i % 4 {
                // Near a boundary: the goal's bearing from the heading at
                // +-45 or +-135 degrees, by a hair.
                0 | 1 => {
                    let hair = (rng.uniform() * 2.0 - 1.0) * [1e-2, 1e-4, 1e-6, 1e-8][rng.below(4)];
                    let b = h + std::f64::consts::FRAC_PI_4 * (2 * rng.below(4) + 1) as f64 + hair;
                    let r = 1.0 + rng.uniform() * 600.0;
                    (p.0 + r * b.cos(), p.1 + r * b.sin())
                }
                // At or near the robot.
                2 if i % 8 == 2 => (
                    p.0 + rng.uniform() * 2.0 - 1.0,
                    p.1 + rng.uniform() * 2.0 - 1.0,
                ),
                _ => (
                    rng.uniform() * 1200.0 - 300.0,
                    rng.uniform() * 1200.0 - 300.0,
                ),
            };
            let want = original_pie_slice(g, p, math::sin_cos(original_pie_angle(h)));
            match original_pie_slice_turned(g, p, h, math::sin_cos(h)) {
                Some(got) => assert_eq!(got, want, "g={g:?} p={p:?} h={h:e}"),
                None => declined += 1,
            }
        }
        // It answers nearly everywhere away from the boundaries (half the
        // cases are near one, a fifth of those within its margin).
        assert!(declined * 5 < n, "declined {declined} of {n}");
        // A goal that truncates to the robot's position, or within a hair of it.
        for (i, off) in [0.0, 1e-9, -1e-9, 1e-6, 3e-4].into_iter().enumerate() {
            let p = (100.0 + off, 50.0 - off * i as f64);
            for h in [0.0, 0.7, -2.0, 3.0] {
                let g = (100.5, 50.9);
                let want = original_pie_slice(g, p, math::sin_cos(original_pie_angle(h)));
                if let Some(got) = original_pie_slice_turned(g, p, h, math::sin_cos(h)) {
                    assert_eq!(got, want, "g={g:?} p={p:?} h={h}");
                }
            }
        }
        // Outside its reach it declines.
        let far = (1e4, 10.0);
        assert_eq!(
            original_pie_slice_turned(far, (0.0, 0.0), 0.5, math::sin_cos(0.5)),
            None
        );
    }

    #[test]
    fn original_patrol_choice_halts_on_nan() {
        assert_eq!(
            Original::patrol_choice([f32::NAN, 0.5, 0.2]),
            PatrolChoice::Halt
        );
        assert_eq!(
            Corrected::patrol_choice([f64::NAN, 0.5, 0.2]),
            PatrolChoice::Right
        );
        assert_eq!(
            Original::patrol_choice([0.2, 0.5, 0.5]),
            PatrolChoice::Forward
        );
        assert_eq!(
            Corrected::patrol_choice([0.5, 0.2, 0.5]),
            PatrolChoice::Left
        );
        assert_eq!(
            Original::patrol_choice([0.1, 0.2, 0.5]),
            PatrolChoice::Right
        );
    }
}
