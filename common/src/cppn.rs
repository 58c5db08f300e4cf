//! CPPN activation: the original's recursive query, compiled to a straight-line program.
//!
//! `docs/spec/evolution.md` section 1: per query all values are cleared to 0
//! (bias 1) and the inputs set; each output, in id order, is computed by
//! depth-first recursion over its incoming links in ascending innovation
//! order; a source that is on the recursion stack (a back edge, a
//! self-link included) contributes its cleared value 0; every other node is
//! computed once and reused. Which nodes are computed in which order, and
//! which links are back edges, depends only on the genome's structure, so
//! [`Cppn::new`] runs that recursion once and records the result as a flat
//! program; [`Cppn::query`] then evaluates it without recursion or
//! allocation. Leaving out a back edge is exact: its term `w * 0` is a
//! signed zero, and `acc + (±0) == acc` for the sums here, which start at
//! +0.0.

use crate::genome::{Activation, Genome, InputName, NeuronKind};
use crate::profile::Scalar;

/// One computed node: the slot it writes and its links.
#[derive(Debug, Clone)]
struct Op {
    slot: u32,
    activation: Activation,
    /// Range into `Cppn::terms`.
    start: u32,
    end: u32,
}

/// The query inputs of one point pair, plus z and S.
#[derive(Debug, Clone, Copy)]
pub struct QueryPoint<N> {
    /// Source x, y and target x, y.
    pub x1: N,
    pub y1: N,
    pub x2: N,
    pub y2: N,
}

/// A subset of a CPPN's ops, in program order (see [`Cppn::program_for`]).
#[derive(Debug, Clone)]
pub struct Program(Vec<u32>);

/// Most queries [`Cppn::query_program_lanes`] runs at once (the widest
/// path's f64 lanes).
pub const QUERY_LANES: usize = 8;

/// A genome's CPPN, ready to query many times.
#[derive(Debug, Clone)]
pub struct Cppn<N> {
    /// Values of every slot: 0 = bias, then inputs in id order, then computed nodes.
    values: Vec<N>,
    /// The same per lane, for [`Cppn::query_program_lanes`].
    lane_values: Vec<[N; QUERY_LANES]>,
    ops: Vec<Op>,
    /// (source slot, weight), per op in innovation order, back edges left out.
    terms: Vec<(u32, N)>,
    /// Slot of each input name that the genome has, by `InputName` order.
    input_slots: [Option<u32>; 6],
    /// Slot of each output, in output-id order.
    output_slots: Vec<u32>,
}

fn input_index(n: InputName) -> usize {
    match n {
        InputName::X1 => 0,
        InputName::Y1 => 1,
        InputName::X2 => 2,
        InputName::Y2 => 3,
        InputName::Z => 4,
        InputName::S => 5,
    }
}

impl<N: Scalar> Cppn<N> {
    /// Compiles a (structurally valid) genome; weights are rounded to N.
    pub fn new(genome: &Genome) -> Cppn<N> {
        let neurons = genome.neurons();
        let index_of = |id: u32| neurons.binary_search_by_key(&id, |n| n.id).ok();
        // Incoming enabled links per neuron index, in innovation order (links are sorted).
        let mut incoming: Vec<Vec<(usize, f64)>> = vec![Vec::new(); neurons.len()];
        for l in genome.links() {
            if !l.enabled {
                continue;
            }
            if let (Some(s), Some(t)) = (index_of(l.source), index_of(l.target)) {
                incoming[t].push((s, l.weight));
            }
        }
        // Slots: bias 0, inputs 1.., then computed nodes on first computation.
        let mut slot: Vec<Option<u32>> = vec![None; neurons.len()];
        let mut input_slots = [None; 6];
        let mut next = 1u32;
        for (i, n) in neurons.iter().enumerate() {
            match n.kind {
                NeuronKind::Bias => slot[i] = Some(0),
                NeuronKind::Input => {
                    slot[i] = Some(next);
                    if let Some(name) = n.input {
                        input_slots[input_index(name)] = Some(next);
                    }
                    next += 1;
                }
                _ => {}
            }
        }
        let mut ops = Vec::new();
        let mut terms = Vec::new();
        let mut on_stack = vec![false; neurons.len()];
        // Explicit DFS stack of (neuron index, next incoming link to look at),
        // so that deep hostile genomes cannot overflow the thread stack.
        let mut stack: Vec<(usize, usize)> = Vec::new();
        let mut output_slots = Vec::new();
        for root in (0..neurons.len()).filter(|&i| neurons[i].kind == NeuronKind::Output) {
            if slot[root].is_none() {
                on_stack[root] = true;
                stack.push((root, 0));
            }
            while let Some(&mut (node, ref mut pos)) = stack.last_mut() {
                if let Some(&(src, _)) = incoming[node].get(*pos) {
                    *pos += 1;
                    if slot[src].is_none() && !on_stack[src] {
                        on_stack[src] = true;
                        stack.push((src, 0));
                    }
                    continue;
                }
                // All sources done: emit the op with this node's terms. A source
                // without a slot now is on the stack (a back edge): left out.
                let start = terms.len() as u32;
                for &(src, w) in &incoming[node] {
                    if let Some(s) = slot[src]
                        && !on_stack[src]
                    {
                        terms.push((s, N::from_f64(w)));
                    }
                }
                // A self-link is on the stack while its node is computed.
                let s = next;
                next += 1;
                slot[node] = Some(s);
                on_stack[node] = false;
                ops.push(Op {
                    slot: s,
                    activation: neurons[node]
                        .activation
                        .unwrap_or(Activation::BipolarSigmoid),
                    start,
                    end: terms.len() as u32,
                });
                stack.pop();
            }
            output_slots.push(slot[root].expect("every output is computed"));
        }
        let mut values = vec![N::ZERO; next as usize];
        values[0] = N::ONE;
        let mut lane_values = vec![[N::ZERO; QUERY_LANES]; next as usize];
        lane_values[0] = [N::ONE; QUERY_LANES];
        Cppn {
            values,
            lane_values,
            ops,
            terms,
            input_slots,
            output_slots,
        }
    }

    /// Number of outputs (O).
    pub fn outputs(&self) -> usize {
        self.output_slots.len()
    }

    /// Queries one point pair with z and S (ignored when the genome lacks
    /// those inputs) and writes every output, in output-id order, to `out`.
    #[inline]
    pub fn query(&mut self, p: QueryPoint<N>, z: N, s: N, out: &mut [N]) {
        self.run(0..self.ops.len(), p, z, s, out);
    }

    /// The ops the outputs selected by `needed` (by output index) depend on,
    /// in program order: querying with it computes those outputs with the
    /// same bits as [`Cppn::query`] and skips every other node.
    pub fn program_for(&self, needed: impl Fn(usize) -> bool) -> Program {
        let mut need = vec![false; self.values.len()];
        for (j, &slot) in self.output_slots.iter().enumerate() {
            if needed(j) {
                need[slot as usize] = true;
            }
        }
        // Sources always come earlier in the program, so one backward pass
        // finds every dependency.
        let mut keep = vec![false; self.ops.len()];
        for (i, op) in self.ops.iter().enumerate().rev() {
            if need[op.slot as usize] {
                keep[i] = true;
                for &(src, _) in &self.terms[op.start as usize..op.end as usize] {
                    need[src as usize] = true;
                }
            }
        }
        Program(
            (0..self.ops.len() as u32)
                .filter(|&i| keep[i as usize])
                .collect(),
        )
    }

    /// [`Cppn::query`] running only `program` (from [`Cppn::program_for`]):
    /// the outputs it was made for are exact, the others in `out` are stale.
    #[inline]
    pub fn query_program(
        &mut self,
        program: &Program,
        p: QueryPoint<N>,
        z: N,
        s: N,
        out: &mut [N],
    ) {
        self.run(program.0.iter().map(|&k| k as usize), p, z, s, out);
    }

    /// [`Cppn::query_program`] of the first `n <= W` of `points` at once, the
    /// queries in SIMD lanes (each lane does the scalar query's operations in
    /// its order; activations through `Scalar::cppn_batch`): query q's
    /// outputs go to `out[q * O..(q + 1) * O]`. `W` is 4 or 8 inside a
    /// function compiled with AVX2+FMA or AVX-512, else 0 ... 8 works but
    /// without lanes.
    ///
    /// # Panics
    /// If `n` exceeds `W` (or [`QUERY_LANES`]) or `out` is too short.
    #[inline(always)]
    pub fn query_program_lanes<const W: usize>(
        &mut self,
        program: &Program,
        points: impl Fn(usize) -> QueryPoint<N>,
        n: usize,
        z: N,
        s: N,
        out: &mut [N],
    ) {
        assert!(n <= W && W <= QUERY_LANES && n > 0);
        let o = self.output_slots.len();
        let v = &mut self.lane_values;
        // Lanes past n repeat query 0 (their results are dropped).
        let p: [QueryPoint<N>; QUERY_LANES] =
            std::array::from_fn(|q| points(if q < n { q } else { 0 }));
        for (i, slot) in self.input_slots.iter().enumerate() {
            if let Some(slot) = *slot {
                v[slot as usize] = std::array::from_fn(|q| match i {
                    0 => p[q].x1,
                    1 => p[q].y1,
                    2 => p[q].x2,
                    3 => p[q].y2,
                    4 => z,
                    _ => s,
                });
            }
        }
        for &k in &program.0 {
            let op = &self.ops[k as usize];
            let mut acc = [N::ZERO; QUERY_LANES];
            for &(src, w) in &self.terms[op.start as usize..op.end as usize] {
                let x = &v[src as usize];
                for q in 0..W {
                    acc[q] = acc[q] + w * x[q];
                }
            }
            v[op.slot as usize] = N::cppn_batch::<W>(op.activation, &acc);
        }
        for q in 0..n {
            for (j, &slot) in self.output_slots.iter().enumerate() {
                out[q * o + j] = v[slot as usize][q];
            }
        }
    }

    /// Evaluates the ops `ops` (ascending indices) and writes every output.
    #[inline(always)]
    fn run(
        &mut self,
        ops: impl Iterator<Item = usize>,
        p: QueryPoint<N>,
        z: N,
        s: N,
        out: &mut [N],
    ) {
        // No clearing is needed: every op writes its slot before any later op
        // reads it, and back edges (which would read a cleared 0) are left out.
        let v = &mut self.values;
        for (i, value) in [p.x1, p.y1, p.x2, p.y2, z, s].into_iter().enumerate() {
            if let Some(slot) = self.input_slots[i] {
                v[slot as usize] = value;
            }
        }
        for k in ops {
            let op = &self.ops[k];
            let mut acc = N::ZERO;
            for &(src, w) in &self.terms[op.start as usize..op.end as usize] {
                acc = acc + w * v[src as usize];
            }
            v[op.slot as usize] = match op.activation {
                Activation::BipolarSigmoid => acc.bipolar_sigmoid(),
                Activation::Gaussian => acc.gaussian(),
                Activation::Abs => acc.abs(),
                Activation::Sine => acc.sine(),
            };
        }
        for (o, &slot) in out.iter_mut().zip(&self.output_slots) {
            *o = v[slot as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::genome::{GenomeLimits, Link, Neuron};
    /// A program for some outputs computes them with the bits of the full
    /// query, on sample genomes of every method with hidden nodes.
    #[test]
    fn a_partial_program_gives_the_full_querys_bits() {
        use crate::names::{Domain, Method};
        for &method in Method::ALL {
            for seed in 0..20 {
                let g = crate::sample::sample_genome(Domain::DualTask, method, seed, 4);
                let mut full = Cppn::<f64>::new(&g);
                let mut part = full.clone();
                let o = full.outputs();
                for role in 0..3 {
                    let program = part.program_for(|j| j % 3 == role);
                    for q in 0..10 {
                        let t = q as f64 * 0.17 - 0.8;
                        let p = QueryPoint {
                            x1: t,
                            y1: -t,
                            x2: 0.3 * t,
                            y2: 1.0 - t,
                        };
                        let (mut a, mut b) = (vec![0.0; o], vec![0.0; o]);
                        full.query(p, 0.5, 1.0, &mut a);
                        part.query_program(&program, p, 0.5, 1.0, &mut b);
                        for j in (0..o).filter(|j| j % 3 == role) {
                            assert_eq!(
                                a[j].to_bits(),
                                b[j].to_bits(),
                                "{method} seed {seed} output {j}"
                            );
                        }
                    }
                }
            }
        }
    }

    fn n(
        id: u32,
        kind: NeuronKind,
        activation: Option<Activation>,
        input: Option<InputName>,
    ) -> Neuron {
        Neuron {
            id,
            kind,
            activation,
            input,
        }
    }

    fn l(innovation: u64, source: u32, target: u32, weight: f64) -> Link {
        Link {
            innovation,
            source,
            target,
            weight,
            enabled: true,
        }
    }

    /// bias 0, x1 1, y1 2, x2 3, y2 4, outputs W 5 and B 6, hidden h 7 (Gaussian).
    /// W <- h (0.8), W <- y2 (1.2); h <- x1 (0.5), h <- bias (-0.3),
    /// h <- W (0.9, a back edge while W is computed), h <- h (0.4, a self-link);
    /// B <- x2 (0.7), B <- h (-1.1, h is computed by then and reused).
    fn hand_genome() -> Genome {
        use InputName::*;
        use NeuronKind::*;
        let neurons = vec![
            n(0, Bias, None, None),
            n(1, Input, None, Some(X1)),
            n(2, Input, None, Some(Y1)),
            n(3, Input, None, Some(X2)),
            n(4, Input, None, Some(Y2)),
            n(5, Output, Some(Activation::BipolarSigmoid), None),
            n(6, Output, Some(Activation::BipolarSigmoid), None),
            n(7, Hidden, Some(Activation::Gaussian), None),
        ];
        let links = vec![
            l(10, 7, 5, 0.8),
            l(11, 4, 5, 1.2),
            l(12, 1, 7, 0.5),
            l(13, 0, 7, -0.3),
            l(14, 5, 7, 0.9),
            l(15, 7, 7, 0.4),
            l(16, 3, 6, 0.7),
            l(17, 7, 6, -1.1),
        ];
        Genome::new(neurons, links, false, &GenomeLimits::default()).unwrap()
    }

    #[test]
    fn query_of_a_hand_built_genome_matches_a_hand_calculation() {
        let (x1, y1, x2, y2) = (0.25, -0.5, 0.75, 1.0);
        let bipolar = |x: f64| 2.0 / (1.0 + (-4.9 * x).exp()) - 1.0;
        let gauss = |x: f64| 2.0 * (-(2.5 * x) * (2.5 * x)).exp() - 1.0;
        // h: x1 and bias only (W is on the stack, h is its own back edge).
        let h = gauss(0.0 + 0.5 * x1 + -0.3 * 1.0);
        let w = bipolar(0.0 + 0.8 * h + 1.2 * y2);
        let b = bipolar(0.0 + 0.7 * x2 + -1.1 * h);
        let mut c = Cppn::<f64>::new(&hand_genome());
        let mut out = [0.0; 2];
        c.query(QueryPoint { x1, y1, x2, y2 }, 0.0, 0.0, &mut out);
        assert_eq!(out, [w, b]);
    }

    #[test]
    fn original_query_is_in_f32() {
        let (x1, x2, y2) = (0.25f32, 0.75f32, 1.0f32);
        let bipolar = |x: f32| 2.0f32 / (1.0f32 + ((-4.9f32 * x) as f64).exp() as f32) - 1.0f32;
        let gauss = |x: f32| {
            let t = x as f64 * 2.5;
            (2.0 * (-(t * t)).exp() - 1.0) as f32
        };
        let h = gauss(0.0f32 + 0.5f32 * x1 + (-0.3f64 as f32) * 1.0f32);
        let w = bipolar(0.0f32 + 0.8f64 as f32 * h + 1.2f64 as f32 * y2);
        let b = bipolar(0.0f32 + 0.7f64 as f32 * x2 + (-1.1f64 as f32) * h);
        let mut c = Cppn::<f32>::new(&hand_genome());
        let mut out = [0.0f32; 2];
        c.query(
            QueryPoint {
                x1,
                y1: -0.5,
                x2,
                y2,
            },
            0.0,
            0.0,
            &mut out,
        );
        assert_eq!(out, [w, b]);
    }

    #[test]
    fn repeated_queries_do_not_leak_state() {
        let mut c = Cppn::<f64>::new(&hand_genome());
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        c.query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 0.4,
            },
            0.0,
            0.0,
            &mut a,
        );
        c.query(
            QueryPoint {
                x1: -1.0,
                y1: 1.0,
                x2: -1.0,
                y2: 1.0,
            },
            0.0,
            0.0,
            &mut b,
        );
        c.query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 0.4,
            },
            0.0,
            0.0,
            &mut b,
        );
        assert_eq!(a, b);
    }

    #[test]
    fn disabled_links_are_ignored() {
        let g = hand_genome();
        let mut links = g.links().to_vec();
        links[1].enabled = false; // y2 -> W
        let g2 = Genome::new(g.neurons().to_vec(), links, false, &GenomeLimits::default()).unwrap();
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        Cppn::<f64>::new(&g2).query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 0.0,
            },
            0.0,
            0.0,
            &mut a,
        );
        Cppn::<f64>::new(&g).query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 0.0,
            },
            0.0,
            0.0,
            &mut b,
        );
        assert_eq!(a, b, "with y2 = 0 the disabled link changes nothing");
        Cppn::<f64>::new(&g2).query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 1.0,
            },
            0.0,
            0.0,
            &mut a,
        );
        Cppn::<f64>::new(&g).query(
            QueryPoint {
                x1: 0.1,
                y1: 0.2,
                x2: 0.3,
                y2: 1.0,
            },
            0.0,
            0.0,
            &mut b,
        );
        assert_ne!(a[0], b[0]);
        assert_eq!(a[1], b[1]);
    }
}
