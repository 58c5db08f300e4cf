//! The lane kernels against the scalar CORE-MATH calls, on every dispatch path.
//!
//! The quick tests run in CI; the exhaustive and billion-argument runs are
//! ignored tests with a documented command (`docs/performance.md` section 6):
//!
//! ```sh
//! cargo test --release -p common lanes -- --ignored --nocapture
//! MBH_LANE_CASES=1000000000 cargo test --release -p common random_billion -- --ignored --nocapture
//! ```

use super::*;
use crate::profile::Scalar;

/// SplitMix64: a fast generator for test arguments (not evolution's).
struct Mix(u64);

impl Mix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    fn in_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next() >> 11) as f64 / (1u64 << 53) as f64)
    }
}

/// CORE-MATH's own list of hard-to-round `exp` arguments (the database in
/// its `binary64/exp/exp.c`, whose results lie closest to a rounding boundary).
const EXP_HARD: [u64; 51] = [
    0x3cafffffffffffff,
    0x3f1ba07d73250de7,
    0x3f76a4d1af9cc989,
    0x3f95a75293a5dcda,
    0x3fa42ea46949b3c7,
    0x3fa7c8bb0cf5d160,
    0x3fc0948d39a41695,
    0x3fca065fefae814f,
    0x3fcf6e4c3ced7c72,
    0x3fd1a0408712e00a,
    0x3fdbcab27d05abde,
    0x3fe005ae04256bab,
    0x401273c188aa7b14,
    0x40183d4bcdebb3f4,
    0x40308f51434652c3,
    0x4031d5c2daebe367,
    0x403c44ce0d716a1a,
    0x404e07e71bfcf06f,
    0x404f7216c4b435c9,
    0x40654cd1fea7663a,
    0x407d6479eba7c971,
    0xbf1664716b68a409,
    0xbf2a2fefefd580df,
    0xbf3ce3f638d0c742,
    0xbf3ceff32831e2c2,
    0xbf433accae78b371,
    0xbf4d792b60084f92,
    0xbf77fb235d76cce7,
    0xbf81ff9b8e8b38be,
    0xbf854511e930898c,
    0xbf95c5ed0ec83666,
    0xbf98c56ff5326197,
    0xbf9a4187f2ca71f9,
    0xbfba8f783d749a8f,
    0xbfbbd44fdaed819f,
    0xbfbdaf693d64fada,
    0xbfc290ea09e36479,
    0xbfc8aeb636f3ce35,
    0xbfcd3f3799439415,
    0xbfcea16274b0109b,
    0xbfe22e24fa3d5cf9,
    0xbfe85068c07fbbf6,
    0xbfebdc7955d1482c,
    0xbff2a9cad9998262,
    0xbffcc37ef7de7501,
    0xc0002393d5976769,
    0xc0065061daf79a78,
    0xc02e8bdbfcd9144e,
    0xc038f80e06f3a04c,
    0xc0559f038076039c,
    0xc06981587ad4542f,
];

/// Arguments one to three ulps either side of each of `xs`, and `xs` itself.
fn with_neighbours(xs: &[f64]) -> Vec<f64> {
    let mut out = Vec::new();
    for &x in xs {
        for d in -3i64..=3 {
            if x.is_finite() && x != 0.0 {
                out.push(f64::from_bits((x.to_bits() as i64).wrapping_add(d) as u64));
            }
        }
        out.push(x);
    }
    out
}

fn exp_special() -> Vec<f64> {
    let mut v = vec![
        0.0,
        -0.0,
        f64::MIN_POSITIVE,
        -f64::MIN_POSITIVE,
        5e-324,
        -5e-324,
        1e-300,
        1.0 / (1u64 << 54) as f64,
        -1.0 / (1u64 << 54) as f64,
        1.0 / (1u64 << 53) as f64,
        708.0,
        -708.0,
        709.0,
        709.782712893384,
        709.7827128933841,
        710.0,
        -745.1332191019411,
        -745.1332191019412,
        -745.2,
        -746.0,
        -708.4,
        -709.1,
        -720.0,
        -740.0,
        1e10,
        -1e10,
        f64::MAX,
        f64::MIN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        std::f64::consts::LN_2,
        -std::f64::consts::LN_2,
        1.0,
        -1.0,
    ];
    // Multiples of ln2/64, where the reduction leaves r near 0 or near the edge.
    for k in -2000..2000 {
        v.push(k as f64 * std::f64::consts::LN_2 / 64.0);
        v.push((k as f64 + 0.5) * std::f64::consts::LN_2 / 64.0);
    }
    v.extend(EXP_HARD.iter().map(|&b| f64::from_bits(b)));
    with_neighbours(&v)
}

fn sin_cos_special() -> Vec<f64> {
    let mut v = vec![
        0.0,
        -0.0,
        5e-324,
        -5e-324,
        f64::MIN_POSITIVE,
        1e-20,
        -1e-20,
        1.0 / (1u64 << 26) as f64,
        64.0,
        -64.0,
        64.00000000000001,
        100.0,
        1e22,
        f64::MAX,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        // CORE-MATH's sin.c lists these as its hardest cases.
        f64::from_bits(0x3ebe000000000e10), // 0x1.e0000000001c2p-20
    ];
    // Near multiples of pi/2 (zeros of sin or cos) and of pi/64 (table points, r = 0).
    for k in -1300i64..1300 {
        let x = k as f64 * std::f64::consts::PI / 64.0;
        if x.abs() <= 70.0 {
            v.push(x);
            v.push(x + std::f64::consts::PI / 128.0);
        }
    }
    for k in -40i64..40 {
        v.push(k as f64 * std::f64::consts::FRAC_PI_2);
    }
    with_neighbours(&v)
}

fn assert_exp(path: Path, xs: &[f64]) {
    for chunk in xs.chunks(EXP_BATCH) {
        let mut x = [1.0; EXP_BATCH];
        x[..chunk.len()].copy_from_slice(chunk);
        let got = exp_batch(path, &x);
        for i in 0..chunk.len() {
            let want = super::super::exp(x[i]);
            assert!(
                got[i].to_bits() == want.to_bits() || (got[i].is_nan() && want.is_nan()),
                "{path:?} exp({:e} = {:#x}): {:e} != {:e}",
                x[i],
                x[i].to_bits(),
                got[i],
                want
            );
        }
    }
}

fn assert_exp_f32(path: Path, xs: &[f32]) {
    for chunk in xs.chunks(EXP_BATCH) {
        let mut x = [1.0f32; EXP_BATCH];
        x[..chunk.len()].copy_from_slice(chunk);
        let got = exp_f32_batch(path, &x);
        for i in 0..chunk.len() {
            let want = super::super::exp(x[i] as f64) as f32;
            assert!(
                got[i].to_bits() == want.to_bits() || (got[i].is_nan() && want.is_nan()),
                "{path:?} f32(exp({:e} = {:#x})): {:e} != {:e}",
                x[i],
                x[i].to_bits(),
                got[i],
                want
            );
        }
    }
}

fn assert_sin_cos(path: Path, xs: &[f64]) {
    // Every lane count from 1 to 8 in turn: a count of 1 or 5 leaves a lone
    // lane, which the AVX2 path computes with the kernel's scalar instance.
    let mut rest = xs;
    let mut size = 0;
    while !rest.is_empty() {
        size = size % SINCOS_BATCH + 1;
        let (chunk, tail) = rest.split_at(size.min(rest.len()));
        rest = tail;
        let mut x = [chunk[0]; SINCOS_BATCH];
        x[..chunk.len()].copy_from_slice(chunk);
        let mut got = [(0.0, 0.0); SINCOS_BATCH];
        sin_cos_batch(path, &x, chunk.len(), &mut got);
        for i in 0..chunk.len() {
            let (s, c) = super::super::sin_cos(x[i]);
            let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
            assert!(
                same(got[i].0, s) && same(got[i].1, c),
                "{path:?} sincos({:e} = {:#x}): {:?} != {:?}",
                x[i],
                x[i].to_bits(),
                got[i],
                (s, c)
            );
        }
    }
}

/// `a * b` exactly, scalar.
#[cfg(feature = "core-math")]
fn prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

#[test]
#[cfg(feature = "core-math")]
fn the_tables_hold_what_they_claim() {
    for i in 0..64 {
        let (hi, lo) = (EXP2_HI[i], EXP2_LO[i]);
        // The high part is the correctly rounded 2^(i/64), the low part below half its ulp.
        assert_eq!(
            hi.to_bits(),
            core_math::exp2(i as f64 / 64.0).to_bits(),
            "2^({i}/64)"
        );
        assert!(lo.abs() <= hi * f64::EPSILON / 2.0, "{i}");
        // 2^(i/64) 2^((64-i)/64) = 2, to double-double accuracy.
        let (oh, ol) = (EXP2_HI[(64 - i) % 64], EXP2_LO[(64 - i) % 64]);
        let scale = if i == 0 { 2.0 } else { 1.0 };
        let (ph, pl) = prod(hi, oh * scale);
        let err = (ph - 2.0) + (pl + hi * ol * scale + lo * oh * scale);
        assert!(err.abs() < 1e-30, "{i}: {err:e}");
    }
    for j in 0..128 {
        let (sh, sl) = (SIN_HI[j], SIN_LO[j]);
        let (ch, cl) = (SIN_HI[(j + 32) % 128], SIN_LO[(j + 32) % 128]);
        // sin^2 + cos^2 = 1 in double-double.
        let (a, ae) = prod(sh, sh);
        let (b, be) = prod(ch, ch);
        let s = a + b;
        let se = (a - (s - (s - a))) + (b - (s - a));
        let err = (s - 1.0) + (se + ae + be + 2.0 * (sh * sl + ch * cl));
        assert!(err.abs() < 1e-30, "{j}: {err:e}");
        // Within rounding of CORE-MATH's sin of the double nearest j pi/64.
        let x = j as f64 * std::f64::consts::PI / 64.0;
        assert!((sh - core_math::sin(x)).abs() < 1e-15, "{j}");
        assert!(sl.abs() <= sh.abs() * f64::EPSILON / 2.0, "{j}");
    }
    // The high parts of the splits leave room for k.
    assert_eq!(LN2_64[0].to_bits() & ((1 << 17) - 1), 0);
    assert_eq!(PI_64[0].to_bits() & ((1 << 11) - 1), 0);
    assert!((LN2_64[0] + LN2_64[1] - std::f64::consts::LN_2 / 64.0).abs() < 1e-19);
    assert!((PI_64[0] + PI_64[1] - std::f64::consts::PI / 64.0).abs() < 1e-17);
    // The f32 kernel's table: the correctly rounded 2^(i/1024), and its reduction.
    for (i, &t) in EXP2_1024.iter().enumerate() {
        assert_eq!(
            t.to_bits(),
            core_math::exp2(i as f64 / 1024.0).to_bits(),
            "2^({i}/1024)"
        );
    }
    assert_eq!(LN2_1024_HI, std::f64::consts::LN_2 / 1024.0);
    assert!(LN2_1024_LO.abs() < LN2_1024_HI * f64::EPSILON);
    assert_eq!(INV_LN2_1024, 1024.0 / std::f64::consts::LN_2);
}

#[test]
fn exp_has_the_scalar_bits_on_every_path() {
    let mut rng = Mix(1);
    let mut xs = exp_special();
    // The sigmoid's arguments (-4.9 times a neuron's sum) and the whole kernel range.
    xs.extend((0..200_000).map(|_| rng.in_range(-50.0, 50.0)));
    xs.extend((0..50_000).map(|_| rng.in_range(-750.0, 712.0)));
    xs.extend((0..20_000).map(|_| rng.in_range(-1e-6, 1e-6)));
    for path in Path::available() {
        assert_exp(path, &xs);
    }
}

#[test]
fn f32_exp_has_the_scalar_bits_on_every_path() {
    // Every 4099th f32 (a million, spread over all exponents), the thresholds, specials.
    let mut xs: Vec<f32> = (0..=u32::MAX).step_by(4099).map(f32::from_bits).collect();
    // Where the kernel's error can matter (2^-20 <= |x| <= 110, below that
    // e^x rounds to 1 and past it saturates), every 97th f32 of each sign:
    // 4.7 million, so a too narrow rounding test fails here, not only in the
    // exhaustive test (checked: a test half-width of 2^-52 fails both).
    let (lo, hi) = (2f32.powi(-20).to_bits(), 110f32.to_bits());
    for sign in [0, 1u32 << 31] {
        xs.extend((lo..=hi).step_by(97).map(|b| f32::from_bits(b | sign)));
    }
    for t in [
        100.0f32, -110.0, 88.72, 88.73, -87.33, -103.28, -103.97, 0.0, -0.0,
    ] {
        for d in -50i32..=50 {
            xs.push(f32::from_bits((t.to_bits() as i32).wrapping_add(d) as u32));
        }
    }
    xs.extend([
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NAN,
        f32::MAX,
        f32::MIN,
    ]);
    for path in Path::available() {
        assert_exp_f32(path, &xs);
    }
}

#[test]
fn sin_cos_has_the_scalar_bits_on_every_path() {
    let mut rng = Mix(2);
    let mut xs = sin_cos_special();
    // Headings plus ray angles, and the whole kernel range.
    xs.extend((0..200_000).map(|_| rng.in_range(-5.0, 5.0)));
    xs.extend((0..50_000).map(|_| rng.in_range(-66.0, 66.0)));
    // Small angles at every scale down to subnormals (k = 0, the relative test).
    xs.extend((0..50_000).map(|i| {
        let m = 2f64.powf(-rng.in_range(5.0, 1074.0));
        if i % 2 == 0 { m } else { -m }
    }));
    for path in Path::available() {
        assert_sin_cos(path, &xs);
    }
}

/// Undecided lanes of each kernel over `n` random arguments, with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fallback_counts(n: usize) -> (u32, u32, u32) {
    use super::super::simd::Avx2;
    let mut rng = Mix(3);
    let (mut exp_fail, mut f32_fail, mut sc_fail) = (0, 0, 0);
    for _ in 0..n / 4 {
        let x: [f64; 4] = std::array::from_fn(|_| rng.in_range(-50.0, 50.0));
        let a: [f64; 4] = std::array::from_fn(|_| rng.in_range(-4.5, 4.5));
        exp_fail += undecided::<Avx2>(exp_kernel(Avx2::load(&x)).1, 4).count_ones();
        f32_fail += undecided::<Avx2>(exp_f32_kernel(Avx2::load(&x)).1, 4).count_ones();
        sc_fail += undecided::<Avx2>(sin_cos_kernel(Avx2::load(&a)).2, 4).count_ones();
    }
    (exp_fail, f32_fail, sc_fail)
}

#[test]
#[cfg(target_arch = "x86_64")]
fn the_rounding_tests_rarely_fall_back() {
    // Not a correctness condition (a fallback is exact too), but the speed-up
    // depends on it: expected rates are about 2^-9.5 (exp), 2^-11 (f32 exp)
    // and 2^-9 (sincos).
    if Path::detect() == Path::Portable {
        return;
    }
    let n = 400_000;
    // SAFETY: AVX2 and FMA are present (the path is not Portable).
    let (exp_fail, f32_fail, sc_fail) = unsafe { fallback_counts(n) };
    eprintln!("fallbacks in {n}: exp {exp_fail}, f32 exp {f32_fail}, sincos {sc_fail}");
    assert!(
        exp_fail * 200 < n as u32,
        "exp fell back {exp_fail} times in {n}"
    );
    assert!(
        f32_fail * 1000 < n as u32,
        "f32 exp fell back {f32_fail} times in {n}"
    );
    assert!(
        sc_fail * 50 < n as u32,
        "sincos fell back {sc_fail} times in {n}"
    );
}

/// The `original` profile's sigmoid through the lanes, on one path.
fn sigmoid_f32_on(path: Path, v: &[f32; EXP_BATCH]) -> [f32; EXP_BATCH] {
    let e = exp_f32_batch(
        path,
        &v.map(|x| -(crate::profile::SIGMOID_SLOPE as f32) * x),
    );
    e.map(|e| 1.0f32 / (1.0f32 + e))
}

/// Every f32 argument of the `original` sigmoid and bipolar sigmoid (their
/// shared step is `f32(exp(f64(-4.9f * v)))`), on every path, against the
/// scalar formulas. About 4 minutes on 2 cores.
#[test]
#[ignore = "2^32 arguments; run with --ignored (docs/performance.md section 6)"]
fn every_f32_sigmoid_argument() {
    let start = std::time::Instant::now();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()) as u64;
    let per = (1u64 << 32).div_ceil(threads);
    let handles: Vec<_> = (0..threads)
        .map(|t| {
            std::thread::spawn(move || {
                let paths = Path::available();
                let (lo, hi) = (t * per, ((t + 1) * per).min(1 << 32));
                let mut b = lo;
                while b < hi {
                    let v: [f32; EXP_BATCH] =
                        std::array::from_fn(|i| f32::from_bits((b + i as u64).min(hi - 1) as u32));
                    let want = v.map(Scalar::sigmoid);
                    let want_bipolar = v.map(Scalar::bipolar_sigmoid);
                    for &path in &paths {
                        let got = sigmoid_f32_on(path, &v);
                        let e = exp_f32_batch(
                            path,
                            &v.map(|x| -(crate::profile::SIGMOID_SLOPE as f32) * x),
                        );
                        let bipolar = e.map(|e| 2.0f32 / (1.0f32 + e) - 1.0f32);
                        for i in 0..EXP_BATCH {
                            let same = |a: f32, b: f32| {
                                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
                            };
                            assert!(
                                same(got[i], want[i]),
                                "{path:?} sigmoid({:#x})",
                                v[i].to_bits()
                            );
                            assert!(
                                same(bipolar[i], want_bipolar[i]),
                                "{path:?} bipolar({:#x})",
                                v[i].to_bits()
                            );
                        }
                    }
                    b += EXP_BATCH as u64;
                }
            })
        })
        .collect();
    for h in handles {
        h.join().expect("a checking thread failed");
    }
    eprintln!(
        "all 2^32 f32 arguments on {:?}: {:.0?}",
        Path::available(),
        start.elapsed()
    );
}

/// `MBH_LANE_CASES` (default 10^9) random arguments per function and path,
/// over the ranges evaluation reaches, plus a tenth as many over the
/// kernels' whole ranges.
#[test]
#[ignore = "10^9 arguments; run with --ignored (docs/performance.md section 6)"]
fn random_billion() {
    let n: u64 = std::env::var("MBH_LANE_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000_000);
    let start = std::time::Instant::now();
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()) as u64;
    let handles: Vec<_> = (0..threads)
        .map(|t| {
            std::thread::spawn(move || {
                let mut rng = Mix(1000 + t);
                let paths = Path::available();
                let mut done = 0;
                let mut buf = Vec::with_capacity(4096);
                while done < n / threads {
                    buf.clear();
                    for j in 0..4096u64 {
                        buf.push(if j % 11 == 0 {
                            rng.in_range(-750.0, 712.0)
                        } else {
                            rng.in_range(-50.0, 50.0)
                        });
                    }
                    let sc: Vec<f64> = buf
                        .iter()
                        .enumerate()
                        .map(|(j, &x)| if j % 11 == 0 { x / 11.0 } else { x / 10.0 })
                        .collect();
                    for &path in &paths {
                        assert_exp(path, &buf);
                        assert_sin_cos(path, &sc);
                    }
                    done += buf.len() as u64;
                }
            })
        })
        .collect();
    for h in handles {
        h.join().expect("a checking thread failed");
    }
    eprintln!(
        "{n} exp and {n} sincos arguments on {:?}: {:.0?}",
        Path::available(),
        start.elapsed()
    );
}
