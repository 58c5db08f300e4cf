//! CPPN activation: the original's recursive query, compiled to a straight-line program.
//!
//! `spec/evolution.md` section 1: per query all values are cleared to 0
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

/// A genome's CPPN, ready to query many times.
#[derive(Debug, Clone)]
pub struct Cppn<N> {
    /// Values of every slot: 0 = bias, then inputs in id order, then computed nodes.
    values: Vec<N>,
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
        Cppn {
            values,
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
        // No clearing is needed: every op writes its slot before any later op
        // reads it, and back edges (which would read a cleared 0) are left out.
        let v = &mut self.values;
        for (i, value) in [p.x1, p.y1, p.x2, p.y2, z, s].into_iter().enumerate() {
            if let Some(slot) = self.input_slots[i] {
                v[slot as usize] = value;
            }
        }
        for op in &self.ops {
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
