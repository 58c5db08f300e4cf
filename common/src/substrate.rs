//! Substrate layouts and decoding: one CPPN query per point pair, shared by every module.
//!
//! `docs/spec/evolution.md` section 2. Neurons sit at fixed coordinates per
//! domain (rangefinders at y = -1, signal or pie slices, hidden at y = 0,
//! outputs at y = 1, preference at (0, 0.8)). A module's brain has a link
//! s -> t when `|W(s, t)| > 0.2`, weight `((|W| - 0.2) / 0.8) * 3 * sign(W)`;
//! every non-input neuron gets bias `3 * B(0, 0, t)`; links into the
//! preference neuron use the module's P output; the patrol domains
//! normalise each target's positive and negative weights to sum to +-3.
//! [`Decoder::decode`] runs every query once, reads each module's outputs
//! from the same query results, and builds all the brains.

use crate::brain::{Brain, BrainBuilder};
use crate::cppn::{Cppn, Program, QueryPoint};
use crate::math::lanes::Path;
use crate::names::{Domain, Method};
use crate::profile::{Profile, Scalar};

/// Substrate link expression threshold on |W| (`docs/spec/evolution.md` section 2).
pub const WEIGHT_THRESHOLD: f64 = 0.2;
/// Divisor of the thresholded weight, `1 - WEIGHT_THRESHOLD` as written (section 2).
pub const WEIGHT_SPAN: f64 = 0.8;
/// Substrate weights and biases are scaled to +-3 (section 2).
pub const WEIGHT_SCALE: f64 = 3.0;
/// Each bias is `B * 3` (section 2).
pub const BIAS_SCALE: f64 = 3.0;
/// Patrol normalisation: positive and negative weights of a target sum to +-3 (section 2).
pub const NORMALISED_SUM: f64 = 3.0;

/// y of the rangefinders (section 2 table).
pub const Y_RANGEFINDERS: f64 = -1.0;
/// Position of the team-patrol signal input (section 2 table).
pub const SIGNAL_POSITION: (f64, f64) = (0.0, -0.8);
/// y of the four pie slices (section 2 table).
pub const Y_PIE_SLICES: f64 = -1.2;
/// y of the hidden layer (section 2 table).
pub const Y_HIDDEN: f64 = 0.0;
/// y of the outputs left, forward, right (section 2 table).
pub const Y_OUTPUTS: f64 = 1.0;
/// Position of the preference neuron (section 2 table).
pub const PREFERENCE_POSITION: (f64, f64) = (0.0, 0.8);
/// Rangefinders of the patrol robot (section 2 table; `docs/spec/domains.md` 2).
pub const PATROL_RANGEFINDERS: usize = 6;
/// Hidden neurons of the patrol substrates (section 2 table).
pub const PATROL_HIDDEN: usize = 9;
/// Rangefinders of the maze robot (section 2 table; `docs/spec/domains.md` 3).
pub const MAZE_RANGEFINDERS: usize = 5;
/// Pie slices of the maze robot (section 2 table).
pub const PIE_SLICES: usize = 4;
/// Hidden neurons of the dual-task and two-rooms substrates (section 2 table).
pub const MAZE_HIDDEN: usize = 10;
/// Action outputs: left, forward, right.
pub const ACTION_OUTPUTS: usize = 3;

/// Neuron coordinates of one substrate, in the profile's number type.
#[derive(Debug, Clone)]
pub struct Layout<N> {
    /// Inputs in summation order: rangefinders, then signal or pie slices.
    pub inputs: Vec<(N, N)>,
    /// Hidden neurons.
    pub hidden: Vec<(N, N)>,
    /// Outputs left, forward, right.
    pub outputs: Vec<(N, N)>,
    /// The preference neuron, for preference methods.
    pub preference: Option<(N, N)>,
    /// Whether each target's weights are normalised (patrol domains).
    pub normalise: bool,
}

fn row<N: Scalar>(xs: Vec<N>, y: N) -> Vec<(N, N)> {
    xs.into_iter().map(|x| (x, y)).collect()
}

impl<N: Scalar> Layout<N> {
    /// The layout of a domain and method under profile P.
    pub fn new<P: Profile<Net = N>>(domain: Domain, method: Method) -> Layout<N> {
        let mut inputs;
        let hidden;
        if domain.is_patrol() {
            inputs = row(
                P::substrate_xs(PATROL_RANGEFINDERS),
                P::substrate_y(Y_RANGEFINDERS),
            );
            if has_signal_input(domain, method) {
                inputs.push((
                    P::substrate_y(SIGNAL_POSITION.0),
                    P::substrate_y(SIGNAL_POSITION.1),
                ));
            }
            hidden = row(P::substrate_xs(PATROL_HIDDEN), P::substrate_y(Y_HIDDEN));
        } else {
            inputs = row(
                P::substrate_xs(MAZE_RANGEFINDERS),
                P::substrate_y(Y_RANGEFINDERS),
            );
            inputs.extend(row(
                P::substrate_xs(PIE_SLICES),
                P::substrate_y(Y_PIE_SLICES),
            ));
            hidden = row(P::substrate_xs(MAZE_HIDDEN), P::substrate_y(Y_HIDDEN));
        }
        Layout {
            inputs,
            hidden,
            outputs: row(P::substrate_xs(ACTION_OUTPUTS), P::substrate_y(Y_OUTPUTS)),
            preference: method.has_preference().then(|| {
                (
                    P::substrate_y(PREFERENCE_POSITION.0),
                    P::substrate_y(PREFERENCE_POSITION.1),
                )
            }),
            normalise: domain.is_patrol(),
        }
    }
}

/// Whether the substrate has the team-patrol signal input: team patrol with
/// 1M, 2M, 3M or MM; MT and SPG switch brains at the signal instead
/// (`docs/spec/domains.md` section 2a).
pub fn has_signal_input(domain: Domain, method: Method) -> bool {
    domain == Domain::TeamPatrol && !matches!(method, Method::Mt | Method::Spg)
}

/// The substrate weight of a CPPN output W, or None when the link is not expressed.
#[inline]
pub fn expressed_weight<N: Scalar>(w: N) -> Option<N> {
    let w = w.to_f64();
    let a = w.abs();
    (a > WEIGHT_THRESHOLD)
        .then(|| N::from_f64(((a - WEIGHT_THRESHOLD) / WEIGHT_SPAN) * WEIGHT_SCALE * w.signum()))
}

/// Normalises one target's weights in place: positives to sum `NORMALISED_SUM`,
/// negatives to sum `-NORMALISED_SUM` (computed in f64, rounded to N).
pub fn normalise<N: Scalar>(links: &mut [(usize, N)]) {
    let (mut pos, mut neg) = (0.0f64, 0.0f64);
    for &(_, w) in links.iter() {
        let w = w.to_f64();
        if w > 0.0 {
            pos += w;
        } else if w < 0.0 {
            neg += w.abs();
        }
    }
    for (_, w) in links.iter_mut() {
        let v = w.to_f64();
        if v > 0.0 {
            *w = N::from_f64((v / pos) * NORMALISED_SUM);
        } else if v < 0.0 {
            *w = N::from_f64((v / neg) * NORMALISED_SUM);
        }
    }
}

/// Decodes a genome's modules into brains, sharing the CPPN queries.
#[derive(Debug)]
pub struct Decoder<N> {
    layout: Layout<N>,
    cppn: Cppn<N>,
    k: usize,
    /// Query results, `outputs` values per query, in the order of `queries`.
    results: Vec<N>,
    /// The query points: per target, its bias query then its link queries.
    plan: Vec<TargetPlan<N>>,
    /// The CPPN ops that the B outputs, the W outputs and the P outputs need:
    /// a bias query reads only B, a link query only W (P for the preference
    /// neuron), so each runs only what its outputs depend on (same bits).
    bias_ops: Program,
    weight_ops: Program,
    preference_ops: Program,
}

#[derive(Debug, Clone)]
struct TargetPlan<N> {
    bias_point: QueryPoint<N>,
    /// (source index into [inputs | hidden], query point).
    links: Vec<(usize, QueryPoint<N>)>,
    /// Whether this is the preference neuron (its links use P).
    preference: bool,
}

impl<N: Scalar> Decoder<N> {
    /// Prepares decoding for a genome compiled as `cppn`.
    pub fn new(layout: Layout<N>, cppn: Cppn<N>, k: usize) -> Decoder<N> {
        let n_in = layout.inputs.len();
        let sources: Vec<(N, N)> = layout
            .inputs
            .iter()
            .chain(&layout.hidden)
            .copied()
            .collect();
        let point = |s: (N, N), t: (N, N)| QueryPoint {
            x1: s.0,
            y1: s.1,
            x2: t.0,
            y2: t.1,
        };
        // A target's links come from `sources[first..]`.
        let target = |t: (N, N), first: usize, preference: bool| TargetPlan {
            bias_point: point((N::ZERO, N::ZERO), t),
            links: sources
                .iter()
                .enumerate()
                .skip(first)
                .map(|(i, &s)| (i, point(s, t)))
                .collect(),
            preference,
        };
        // Hidden targets: inputs, then hidden (self-links included); outputs:
        // hidden only; the preference neuron: inputs and hidden, weights from P.
        let mut plan: Vec<TargetPlan<N>> = Vec::new();
        plan.extend(layout.hidden.iter().map(|&t| target(t, 0, false)));
        plan.extend(layout.outputs.iter().map(|&t| target(t, n_in, false)));
        plan.extend(layout.preference.map(|t| target(t, 0, true)));
        let queries: usize = plan.iter().map(|t| 1 + t.links.len()).sum();
        let results = vec![N::ZERO; queries * cppn.outputs()];
        // Output j of module j / k has role j % k: W, B, then P.
        let bias_ops = cppn.program_for(|j| j % k == 1);
        let weight_ops = cppn.program_for(|j| j % k == 0);
        let preference_ops = cppn.program_for(|j| j % k == 2);
        Decoder {
            layout,
            cppn,
            k,
            results,
            plan,
            bias_ops,
            weight_ops,
            preference_ops,
        }
    }

    /// CPPN queries per decode (for benchmarks).
    pub fn queries(&self) -> usize {
        self.plan.iter().map(|t| 1 + t.links.len()).sum()
    }

    /// Decodes the given modules with CPPN inputs z and S, from one set of
    /// queries, the link queries in SIMD lanes where the CPU has them.
    pub fn decode(&mut self, modules: &[usize], z: f64, s: f64) -> Vec<Brain<N>> {
        match Path::detect() {
            // SAFETY: the detected path's features are present.
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => unsafe { self.decode_avx512(modules, z, s) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => unsafe { self.decode_avx2(modules, z, s) },
            _ => self.decode_with::<0>(modules, z, s),
        }
    }

    /// [`Decoder::decode`] on a given lane path (the tests run every path the CPU has).
    ///
    /// # Panics
    /// If the CPU lacks the path.
    pub fn decode_on(&mut self, path: Path, modules: &[usize], z: f64, s: f64) -> Vec<Brain<N>> {
        match path {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => {
                assert!(std::arch::is_x86_feature_detected!("avx512f"));
                // SAFETY: AVX-512F checked (FMA is implied by the path).
                unsafe { self.decode_avx512(modules, z, s) }
            }
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => {
                assert!(std::arch::is_x86_feature_detected!("avx2"));
                // SAFETY: AVX2 checked (FMA is implied by the path).
                unsafe { self.decode_avx2(modules, z, s) }
            }
            _ => self.decode_with::<0>(modules, z, s),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
    unsafe fn decode_avx512(&mut self, modules: &[usize], z: f64, s: f64) -> Vec<Brain<N>> {
        self.decode_with::<8>(modules, z, s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn decode_avx2(&mut self, modules: &[usize], z: f64, s: f64) -> Vec<Brain<N>> {
        self.decode_with::<4>(modules, z, s)
    }

    /// The queries `W` link queries at a time (0: one by one), then the brains.
    #[inline(always)]
    fn decode_with<const W: usize>(&mut self, modules: &[usize], z: f64, s: f64) -> Vec<Brain<N>> {
        let (z, s) = (N::from_f64(z), N::from_f64(s));
        let o = self.cppn.outputs();
        let mut at = 0;
        for t in &self.plan {
            self.cppn.query_program(
                &self.bias_ops,
                t.bias_point,
                z,
                s,
                &mut self.results[at..at + o],
            );
            at += o;
            let ops = if t.preference {
                &self.preference_ops
            } else {
                &self.weight_ops
            };
            if W == 0 {
                for (_, p) in &t.links {
                    self.cppn
                        .query_program(ops, *p, z, s, &mut self.results[at..at + o]);
                    at += o;
                }
            } else {
                for chunk in t.links.chunks(W) {
                    let n = chunk.len();
                    self.cppn.query_program_lanes::<W>(
                        ops,
                        |q| chunk[q].1,
                        n,
                        z,
                        s,
                        &mut self.results[at..at + n * o],
                    );
                    at += n * o;
                }
            }
        }
        let n_in = self.layout.inputs.len();
        let n_hidden = self.layout.hidden.len();
        let pref = self.layout.preference.is_some();
        let mut brains = Vec::with_capacity(modules.len());
        let mut links: Vec<(usize, N)> = Vec::new();
        for &m in modules {
            let (w_out, b_out, p_out) = (m * self.k, m * self.k + 1, m * self.k + 2);
            let mut builder = BrainBuilder::new(n_in, n_hidden, pref);
            let mut at = 0;
            for t in &self.plan {
                let bias = N::from_f64(self.results[at + b_out].to_f64() * BIAS_SCALE);
                at += o;
                let weight_out = if t.preference { p_out } else { w_out };
                links.clear();
                for &(src, _) in &t.links {
                    if let Some(w) = expressed_weight(self.results[at + weight_out]) {
                        links.push((src, w));
                    }
                    at += o;
                }
                if self.layout.normalise {
                    normalise(&mut links);
                }
                builder.target(bias, &links);
            }
            brains.push(builder.finish());
        }
        brains
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn threshold_and_scaling() {
        assert_eq!(expressed_weight(0.2f64), None);
        assert_eq!(expressed_weight(-0.2f64), None);
        assert_eq!(expressed_weight(0.1f64), None);
        assert_eq!(expressed_weight(1.0f64), Some(3.0));
        assert_eq!(expressed_weight(-1.0f64), Some(-3.0));
        assert_eq!(expressed_weight(0.6f64), Some(((0.6 - 0.2) / 0.8) * 3.0));
        // original: the f32 output widened, compared with the f64 0.2, rounded to f32.
        let w = 0.2f32; // f32(0.2) = 0.20000000298... > 0.2 in f64
        assert_eq!(
            expressed_weight(w),
            Some(((w as f64 - 0.2) / 0.8 * 3.0) as f32)
        );
    }

    #[test]
    fn patrol_normalisation_sums_to_three() {
        let mut links = vec![(0, 1.0f64), (1, -0.5), (2, 2.0), (3, -1.5)];
        normalise(&mut links);
        assert_eq!(links[0].1, (1.0 / 3.0) * 3.0);
        assert_eq!(links[2].1, (2.0 / 3.0) * 3.0);
        assert_eq!(links[1].1, (-0.5 / 2.0) * 3.0);
        assert_eq!(links[3].1, (-1.5 / 2.0) * 3.0);
        let pos: f64 = links.iter().map(|l| l.1).filter(|&w| w > 0.0).sum();
        let neg: f64 = links.iter().map(|l| l.1).filter(|&w| w < 0.0).sum();
        assert!((pos - 3.0).abs() < 1e-12 && (neg + 3.0).abs() < 1e-12);
    }
}

/// Lane decoding against one-by-one decoding: every brain, link and bias the
/// same bits on every path, for sample genomes of every domain, method and
/// profile with up to 6 hidden CPPN nodes (every activation function).
#[cfg(test)]
mod lane_tests {
    use super::*;
    use crate::profile::{Corrected, Original, Profile};
    use crate::sample::sample_genome;

    fn check<P: Profile>() {
        for &domain in Domain::ALL {
            for &method in Method::ALL {
                for seed in 0..6u64 {
                    let g = sample_genome(domain, method, 900 + seed, seed as usize);
                    let k = method.outputs_per_module();
                    let decode = |path: Path| {
                        let layout = Layout::new::<P>(domain, method);
                        let mut d = Decoder::new(layout, Cppn::<P::Net>::new(&g), k);
                        let modules: Vec<usize> = (0..g.modules()).collect();
                        d.decode_on(path, &modules, -1.0, 0.5)
                    };
                    let want = decode(Path::Portable);
                    for path in Path::available() {
                        let got = decode(path);
                        assert_eq!(got.len(), want.len());
                        for (b, (x, y)) in got.iter().zip(&want).enumerate() {
                            assert_eq!(
                                x.links(),
                                y.links(),
                                "{domain:?} {method:?} {path:?} brain {b}"
                            );
                            for t in 0.. {
                                let Some((lx, bx)) = x.try_target_links(t) else {
                                    break;
                                };
                                let (ly, by) = y.target_links(t);
                                assert_eq!(bx.to_f64().to_bits(), by.to_f64().to_bits());
                                let bits = |l: &[(usize, P::Net)]| -> Vec<(usize, u64)> {
                                    l.iter().map(|&(s, w)| (s, w.to_f64().to_bits())).collect()
                                };
                                assert_eq!(
                                    bits(&lx),
                                    bits(&ly),
                                    "{domain:?} {method:?} {:?} {path:?} target {t}",
                                    P::KIND
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn lane_decoding_has_the_bits_of_one_by_one_in_f64() {
        check::<Corrected>();
    }

    #[test]
    fn lane_decoding_has_the_bits_of_one_by_one_in_f32() {
        check::<Original>();
    }
}
