//! A substrate brain: a dense weight matrix in summation order, two synchronous passes per step.
//!
//! `docs/spec/evolution.md` section 2: every non-input neuron (hidden, the three
//! outputs, the optional preference neuron) computes
//! `sigmoid(acc + bias)` with `acc = acc + v_src * w` over its incoming
//! links in the order rangefinders, signal or pie slices, hidden neurons;
//! each step runs two synchronous passes (each pass reads the previous
//! pass's values); neuron values persist across steps and are cleared at
//! the start of each environment. Activation allocates nothing.
//!
//! The links are kept as a dense matrix, one row per source and one column
//! per target, 0 where a target has no link from that source. Running over
//! the rows in source order updates every target's sum in its own summation
//! order, so the columns are independent lanes (SIMD) and the bits are those
//! of the link-by-link sum. Four rewrites keep every bit and skip work
//! (measured in `docs/performance.md`):
//!
//! - an absent link adds `v * 0 = ±0`, which leaves any sum unchanged (a sum
//!   that starts at +0 is never -0); so does a source whose value is 0, so
//!   an input row is skipped when its input is 0 (often: pie slices,
//!   rangefinders near walls); the hidden rows are padded with zero rows to
//!   [`MAX_HIDDEN`] and all run, unrolled and without that test (a hidden
//!   value is a sigmoid, rarely 0, and each padding row adds `v * 0` for a
//!   finite v);
//! - the inputs come first in every target's order and do not change between
//!   the passes, so their partial sums are computed once per step and each
//!   pass continues from them;
//! - outputs and the preference neuron are not link sources, so only the last
//!   pass's values of them are ever read: the first pass computes the hidden
//!   neurons only;
//! - see [`Scalar::sigmoid`] for the saturated sigmoid.
//!
//! [`Scalar::sigmoid`]: crate::profile::Scalar::sigmoid

use crate::math::lanes::{EXP_BATCH, Path};
use crate::profile::Scalar;

const _: () = assert!(
    MAX_TARGETS == EXP_BATCH,
    "one lane exp batch per brain pass"
);

/// Substrate passes per step (`docs/spec/evolution.md` section 2).
pub const PASSES_PER_STEP: usize = 2;
/// SIMD lanes the target columns are grouped in.
const LANES: usize = 4;
/// Most targets of any substrate: 10 hidden, 3 outputs and the preference
/// neuron (`docs/spec/evolution.md` section 2 table), rounded up to [`LANES`].
pub const MAX_TARGETS: usize = 16;
/// Most hidden neurons of any substrate (`docs/spec/evolution.md` section 2 table).
pub const MAX_HIDDEN: usize = 10;

/// One decoded brain.
#[derive(Debug, Clone)]
pub struct Brain<N> {
    n_in: usize,
    n_hidden: usize,
    n_targets: usize,
    /// Columns the last pass needs: the targets rounded up to [`LANES`].
    cols: usize,
    /// Columns the first pass needs: the hidden targets rounded up to [`LANES`].
    hidden_cols: usize,
    /// Per target (hidden, then outputs, then preference): bias; 0 past the targets.
    bias: [N; MAX_TARGETS],
    /// One row of weights per source, `[inputs | hidden]`; 0 for no link.
    /// The hidden part has [`MAX_HIDDEN`] rows, zero past the hidden neurons.
    dense: Vec<[N; MAX_TARGETS]>,
    /// The links as built, for inspection: CSR offsets into `src`/`w`.
    offsets: Vec<u32>,
    src: Vec<u16>,
    w: Vec<N>,
    /// Hidden neuron values (those past `n_hidden` are unused and unspecified).
    hidden: [N; MAX_HIDDEN],
    /// left, forward, right, preference.
    out: [N; 4],
}

/// Builds a brain target by target, in the summation order.
#[derive(Debug)]
pub struct BrainBuilder<N> {
    brain: Brain<N>,
}

/// `n` rounded up to a multiple of [`LANES`].
fn lanes(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

impl<N: Scalar> BrainBuilder<N> {
    /// A builder for `n_in` inputs, `n_hidden` hidden neurons, 3 outputs and
    /// an optional preference neuron.
    ///
    /// # Panics
    /// Past [`MAX_HIDDEN`] hidden neurons or [`MAX_TARGETS`] targets (the
    /// substrates are fixed by the spec).
    pub fn new(n_in: usize, n_hidden: usize, preference: bool) -> Self {
        let n_targets = n_hidden + 3 + usize::from(preference);
        assert!(n_hidden <= MAX_HIDDEN && n_targets <= MAX_TARGETS);
        let mut offsets = Vec::with_capacity(n_targets + 1);
        offsets.push(0);
        BrainBuilder {
            brain: Brain {
                n_in,
                n_hidden,
                n_targets,
                cols: lanes(n_targets),
                hidden_cols: lanes(n_hidden),
                bias: [N::ZERO; MAX_TARGETS],
                dense: vec![[N::ZERO; MAX_TARGETS]; n_in + MAX_HIDDEN],
                // Room for every possible link, so building never reallocates.
                offsets,
                src: Vec::with_capacity((n_in + n_hidden) * n_targets),
                w: Vec::with_capacity((n_in + n_hidden) * n_targets),
                hidden: [N::ZERO; MAX_HIDDEN],
                out: [N::ZERO; 4],
            },
        }
    }

    /// Adds the next target with its bias and links `(source, weight)` in
    /// ascending source order; sources index `[inputs | hidden]`. The order
    /// and range are checked once and the link lists extended in one step
    /// each (per-link pushes were a tenth of decoding).
    ///
    /// # Panics
    /// On a source out of range or out of order, or past the last target.
    pub fn target(&mut self, bias: N, links: &[(usize, N)]) {
        let b = &mut self.brain;
        let t = b.offsets.len() - 1;
        assert!(t < b.n_targets, "more targets than the substrate has");
        let sources = b.n_in + b.n_hidden;
        assert!(
            links.windows(2).all(|p| p[0].0 < p[1].0),
            "links must come in summation order"
        );
        assert!(
            links.last().is_none_or(|&(s, _)| s < sources),
            "link source out of range"
        );
        b.bias[t] = bias;
        b.src.extend(links.iter().map(|&(s, _)| s as u16));
        b.w.extend(links.iter().map(|&(_, w)| w));
        for &(s, w) in links {
            b.dense[s][t] = w;
        }
        b.offsets.push(b.src.len() as u32);
    }

    /// The finished brain.
    pub fn finish(self) -> Brain<N> {
        assert_eq!(
            self.brain.offsets.len() - 1,
            self.brain.n_targets,
            "every target needs its links"
        );
        self.brain
    }
}

/// `acc[..C] += v * row[..C]` for each source value `v` and its row, in
/// source order, skipping sources that are 0 when `SKIP_ZERO` (the result
/// is the same either way: the test only saves work); each lane keeps its
/// own order.
#[inline(always)]
fn add_rows_n<N: Scalar, const C: usize, const SKIP_ZERO: bool>(
    acc: &mut [N; MAX_TARGETS],
    values: &[N],
    rows: &[[N; MAX_TARGETS]],
) {
    for (&v, row) in values.iter().zip(rows) {
        if !SKIP_ZERO || v != N::ZERO {
            for t in 0..C {
                acc[t] = acc[t] + v * row[t];
            }
        }
    }
}

/// [`add_rows_n`] over the first `cols` columns (a multiple of [`LANES`]),
/// with the column count a constant inside, so the loop is unrolled (and
/// over the rows too when their number is a constant, as the hidden rows').
#[inline(always)]
fn add_rows<N: Scalar, const SKIP_ZERO: bool>(
    acc: &mut [N; MAX_TARGETS],
    values: &[N],
    rows: &[[N; MAX_TARGETS]],
    cols: usize,
) {
    match cols {
        0 => {}
        4 => add_rows_n::<N, 4, SKIP_ZERO>(acc, values, rows),
        8 => add_rows_n::<N, 8, SKIP_ZERO>(acc, values, rows),
        12 => add_rows_n::<N, 12, SKIP_ZERO>(acc, values, rows),
        _ => add_rows_n::<N, MAX_TARGETS, SKIP_ZERO>(acc, values, rows),
    }
}

impl<N: Scalar> Brain<N> {
    /// Clears every neuron value (start of an environment).
    pub fn reset(&mut self) {
        self.hidden = [N::ZERO; MAX_HIDDEN];
        self.out = [N::ZERO; 4];
    }

    /// Sets the inputs and runs the two synchronous passes of one step.
    // Not inlined, so `scripts/callgrind.sh` can count it apart.
    #[inline(never)]
    pub fn activate(&mut self, inputs: &[N]) {
        match Path::detect() {
            // SAFETY: the detected path's features are present.
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => unsafe { self.activate_avx512(inputs) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => unsafe { self.activate_avx2_fma(inputs) },
            _ => self.activate_on(Path::Portable, inputs),
        }
    }

    /// [`Brain::activate`] on a given lane path (the tests run every path
    /// the CPU has): AVX-512 or AVX2 rows and sigmoids in 8 or 4 lanes;
    /// portable: the scalar sigmoid, rows with AVX2 where the CPU has it
    /// (the lane `exp` needs CORE-MATH; see `crate::math::lanes`).
    ///
    /// # Panics
    /// If the CPU lacks the path (see [`Path::available`]).
    pub fn activate_on(&mut self, path: Path, inputs: &[N]) {
        match path {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => {
                assert!(std::arch::is_x86_feature_detected!("avx512f"));
                // SAFETY: AVX-512F checked above, FMA implied by the path.
                unsafe { self.activate_avx512(inputs) }
            }
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => {
                assert!(std::arch::is_x86_feature_detected!("avx2"));
                // SAFETY: AVX2 checked above, FMA implied by the path.
                unsafe { self.activate_avx2_fma(inputs) }
            }
            #[cfg(target_arch = "x86_64")]
            _ if std::arch::is_x86_feature_detected!("avx2") => {
                // SAFETY: the CPU has AVX2, checked on the line above.
                unsafe { self.activate_avx2(inputs) }
            }
            _ => self.activate_with::<0>(inputs),
        }
    }

    /// Rows and sigmoids compiled with AVX-512: 8 lanes per vector.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
    unsafe fn activate_avx512(&mut self, inputs: &[N]) {
        self.activate_with::<8>(inputs);
    }

    /// Rows and sigmoids compiled with AVX2 and FMA: 4 lanes per vector.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn activate_avx2_fma(&mut self, inputs: &[N]) {
        self.activate_with::<4>(inputs);
    }

    /// Rows with AVX2, sigmoids one scalar call each. The same bits: each
    /// lane does the same IEEE multiply and add in the same order, and Rust
    /// never fuses them into an FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn activate_avx2(&mut self, inputs: &[N]) {
        self.activate_with::<0>(inputs);
    }

    /// The two passes with sigmoids `W` lanes at a time (0: scalar calls).
    #[inline(always)]
    fn activate_with<const W: usize>(&mut self, inputs: &[N]) {
        let (n_in, n_hidden) = (self.n_in, self.n_hidden);
        let (input_rows, hidden_rows) = self.dense.split_at(n_in);
        let hidden_rows: &[[N; MAX_TARGETS]; MAX_HIDDEN] = hidden_rows
            .try_into()
            .expect("the builder pads the hidden rows");
        // The inputs' partial sums, shared by both passes.
        let mut prefix = [N::ZERO; MAX_TARGETS];
        add_rows::<N, true>(&mut prefix, &inputs[..n_in], input_rows, self.cols);
        for pass in 0..PASSES_PER_STEP {
            let last = pass + 1 == PASSES_PER_STEP;
            let cols = if last { self.cols } else { self.hidden_cols };
            let mut acc = prefix;
            add_rows::<N, false>(&mut acc, &self.hidden, hidden_rows, cols);
            if W == 0 {
                for ((h, &a), &b) in self.hidden[..n_hidden].iter_mut().zip(&acc).zip(&self.bias) {
                    *h = (a + b).sigmoid();
                }
                if last {
                    let (t0, t1) = (n_hidden, self.n_targets);
                    for ((o, &a), &b) in self
                        .out
                        .iter_mut()
                        .zip(&acc[t0..t1])
                        .zip(&self.bias[t0..t1])
                    {
                        *o = (a + b).sigmoid();
                    }
                }
            } else {
                // The pass's columns at once: padding columns compute a
                // sigmoid nobody reads, cheaper than a scalar call.
                let sums: [N; MAX_TARGETS] = std::array::from_fn(|t| acc[t] + self.bias[t]);
                let v = N::sigmoid_batch::<W>(&sums, cols);
                // Fixed-length copies (no memcpy call): hidden values past
                // n_hidden are never read; outputs past the targets stay 0.
                self.hidden.copy_from_slice(&v[..MAX_HIDDEN]);
                if last {
                    let k = self.n_targets - n_hidden;
                    self.out =
                        std::array::from_fn(|i| if i < k { v[n_hidden + i] } else { N::ZERO });
                }
            }
        }
    }

    /// The action outputs [left, forward, right] after the last activation.
    #[inline]
    pub fn actions(&self) -> [N; 3] {
        [self.out[0], self.out[1], self.out[2]]
    }

    /// The preference output (0 for a brain without one).
    #[inline]
    pub fn preference(&self) -> N {
        self.out[3]
    }

    /// Output value k of [left, forward, right, preference].
    #[inline]
    pub fn value(&self, k: usize) -> N {
        self.out[k]
    }

    /// Number of substrate inputs.
    pub fn input_count(&self) -> usize {
        self.n_in
    }

    /// Number of hidden neurons.
    pub fn hidden_count(&self) -> usize {
        self.n_hidden
    }

    /// Number of targets: hidden neurons, 3 outputs and the optional
    /// preference neuron.
    pub fn target_count(&self) -> usize {
        self.n_targets
    }

    /// The hidden neurons' values after the last activation.
    pub fn hidden(&self) -> &[N] {
        &self.hidden[..self.n_hidden]
    }

    /// Number of substrate links.
    pub fn links(&self) -> usize {
        self.src.len()
    }

    /// [`Brain::target_links`], or `None` past the last target.
    pub fn try_target_links(&self, t: usize) -> Option<(Vec<(usize, N)>, N)> {
        (t < self.n_targets).then(|| self.target_links(t))
    }

    /// The links into target t (hidden, outputs, preference) as (source, weight), and its bias.
    pub fn target_links(&self, t: usize) -> (Vec<(usize, N)>, N) {
        let (a, b) = (self.offsets[t] as usize, self.offsets[t + 1] as usize);
        (
            self.src[a..b]
                .iter()
                .zip(&self.w[a..b])
                .map(|(&s, &w)| (s as usize, w))
                .collect(),
            self.bias[t],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::RunRng;

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-4.9 * x).exp())
    }

    #[test]
    fn two_synchronous_passes_by_hand() {
        // 1 input, 1 hidden with a self-link, outputs fed by the hidden neuron.
        let mut b = BrainBuilder::<f64>::new(1, 1, false);
        b.target(0.1, &[(0, 2.0), (1, -1.0)]);
        b.target(0.0, &[(1, 1.5)]);
        b.target(-0.2, &[]);
        b.target(0.3, &[(1, -0.5)]);
        let mut brain = b.finish();
        brain.activate(&[0.5]);
        // Pass 1 from h = 0; pass 2 from pass 1's h.
        let h1 = sig(0.5 * 2.0 + -0.0 + 0.1);
        let h2 = sig(0.5 * 2.0 + -h1 + 0.1);
        assert_eq!(
            brain.actions(),
            [sig(h1 * 1.5 + 0.0), sig(-0.2), sig(h1 * -0.5 + 0.3)]
        );
        // State carries over to the next step.
        brain.activate(&[0.5]);
        let h3 = sig(0.5 * 2.0 + -h2 + 0.1);
        assert_eq!(brain.actions()[0], sig(h3 * 1.5));
        brain.reset();
        brain.activate(&[0.5]);
        assert_eq!(brain.actions()[0], sig(h1 * 1.5));
    }

    /// The spec's activation written out link by link: the reference the
    /// dense brain must match bit for bit.
    struct Reference<N> {
        n_in: usize,
        n_hidden: usize,
        targets: Vec<(N, Vec<(usize, N)>)>,
        state: Vec<N>,
        out: Vec<N>,
    }

    impl<N: Scalar> Reference<N> {
        fn activate(&mut self, inputs: &[N]) {
            self.state[..self.n_in].copy_from_slice(inputs);
            for _ in 0..PASSES_PER_STEP {
                let mut next = self.state.clone();
                for (t, (bias, links)) in self.targets.iter().enumerate() {
                    let mut acc = N::ZERO;
                    for &(s, w) in links {
                        acc = acc + self.state[s] * w;
                    }
                    let v = (acc + *bias).sigmoid();
                    if t < self.n_hidden {
                        next[self.n_in + t] = v;
                    } else {
                        self.out[t - self.n_hidden] = v;
                    }
                }
                self.state = next;
            }
        }
    }

    /// Random brains of every substrate shape, with links dropped at random,
    /// inputs that are often 0, and weights big enough to saturate.
    fn dense_matches_reference<N: Scalar>() {
        let mut rng = RunRng::new(11);
        for case in 0..400 {
            let (n_in, n_hidden) = [(6, 9), (7, 9), (9, 10), (1, 1), (3, 0)][case % 5];
            let pref = case % 3 == 0;
            let n_targets = n_hidden + 3 + usize::from(pref);
            let density = rng.uniform();
            let scale = [1.0, 3.0, 12.0][case % 3];
            let mut targets = Vec::new();
            let mut b = BrainBuilder::<N>::new(n_in, n_hidden, pref);
            for t in 0..n_targets {
                let first = if t >= n_hidden && t < n_hidden + 3 {
                    n_in
                } else {
                    0
                };
                let mut links: Vec<(usize, N)> = Vec::new();
                for s in first..n_in + n_hidden {
                    if rng.uniform() < density {
                        links.push((s, N::from_f64((rng.uniform() * 2.0 - 1.0) * scale)));
                    }
                }
                let bias = N::from_f64((rng.uniform() * 2.0 - 1.0) * 3.0);
                b.target(bias, &links);
                targets.push((bias, links));
            }
            let mut dense = b.finish();
            // Every lane path this CPU has, each from its own copy.
            let mut paths: Vec<(Path, Brain<N>)> = Path::available()
                .into_iter()
                .map(|p| (p, dense.clone()))
                .collect();
            let mut reference = Reference {
                n_in,
                n_hidden,
                targets,
                state: vec![N::ZERO; n_in + n_hidden],
                out: vec![N::ZERO; 4],
            };
            for _ in 0..30 {
                let inputs: Vec<N> = (0..n_in)
                    .map(|_| match rng.below(3) {
                        0 => N::ZERO,
                        1 => N::ONE,
                        _ => N::from_f64(rng.uniform()),
                    })
                    .collect();
                dense.activate(&inputs);
                reference.activate(&inputs);
                for (path, brain) in &mut paths {
                    brain.activate_on(*path, &inputs);
                    assert_eq!(
                        brain.out.map(|v| v.to_f64().to_bits()),
                        dense.out.map(|v| v.to_f64().to_bits()),
                        "{path:?}"
                    );
                    assert_eq!(
                        brain.hidden[..n_hidden]
                            .iter()
                            .map(|v| v.to_f64().to_bits())
                            .collect::<Vec<_>>(),
                        dense.hidden[..n_hidden]
                            .iter()
                            .map(|v| v.to_f64().to_bits())
                            .collect::<Vec<_>>(),
                        "{path:?}"
                    );
                }
                for k in 0..4 {
                    let r = if k < 3 || pref {
                        reference.out[k]
                    } else {
                        N::ZERO
                    };
                    assert_eq!(
                        dense.value(k).to_f64().to_bits(),
                        r.to_f64().to_bits(),
                        "case {case} output {k}"
                    );
                }
                for h in 0..n_hidden {
                    assert_eq!(
                        dense.hidden[h].to_f64().to_bits(),
                        reference.state[n_in + h].to_f64().to_bits()
                    );
                }
            }
        }
    }

    #[test]
    fn the_builder_keeps_the_links_and_refuses_bad_ones() {
        let links = [(0, 0.5f64), (2, -1.0), (4, 2.0)];
        let mut b = BrainBuilder::<f64>::new(3, 2, false);
        for t in 0..5 {
            b.target(0.1 * t as f64, &links[..t.min(3)]);
        }
        let b = b.finish();
        assert_eq!(b.links(), 9);
        for t in 0..5 {
            assert_eq!(
                b.target_links(t),
                (links[..t.min(3)].to_vec(), 0.1 * t as f64)
            );
        }
        for bad in [
            &[(1, 1.0), (0, 1.0)][..],
            &[(0, 1.0), (0, 2.0)],
            &[(5, 1.0)],
        ] {
            let built =
                std::panic::catch_unwind(|| BrainBuilder::<f64>::new(3, 2, false).target(0.0, bad));
            assert!(built.is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_dense_brain_matches_the_link_by_link_sum_in_f64() {
        dense_matches_reference::<f64>();
    }

    #[test]
    fn the_dense_brain_matches_the_link_by_link_sum_in_f32() {
        dense_matches_reference::<f32>();
    }
}
