//! Crossover of two parents (`docs/spec/neat.md` 5.6), copying genes so parents never change.

use rustc_hash::FxHashMap as HashMap;

use common::genome::{Genome, GenomeError, Link, Neuron, NeuronKind};
use common::rng::RunRng;

use super::mutate::Draft;

/// Probability that a matched gene comes from parent 1 (`u <= 0.5`, `docs/spec/neat.md` 5.6).
pub const MATCHED_FROM_FIRST: f64 = 0.5;
/// Probability that parent 1 dominates when the fitnesses are equal.
pub const TIE_FIRST_DOMINANT: f64 = 0.5;

/// The child of parent 1 (`g1`, fitness `f1`) and parent 2.
///
/// Draws: the tie test (only when f1 == f2), the combine flag (`u <
/// combine`), then one draw per matched gene in innovation order.
pub fn crossover(
    rng: &mut RunRng,
    g1: &Genome,
    f1: f64,
    g2: &Genome,
    f2: f64,
    combine: f64,
) -> Result<Genome, GenomeError> {
    let first_dominant = if f1 > f2 {
        true
    } else if f2 > f1 {
        false
    } else {
        rng.uniform() < TIE_FIRST_DOMINANT
    };
    let combine = rng.uniform() < combine;
    let (a, b) = (g1.links(), g2.links());
    let mut child: Vec<Link> = Vec::with_capacity(a.len().max(b.len()));
    let mut by_pair: HashMap<(u32, u32), usize> =
        HashMap::with_capacity_and_hasher(a.len() + b.len(), Default::default());
    let mut add = |gene: &Link, overwrite: bool| match by_pair.get(&(gene.source, gene.target)) {
        Some(&k) => {
            if overwrite {
                child[k].weight = gene.weight;
            }
        }
        None => {
            by_pair.insert((gene.source, gene.target), child.len());
            child.push(*gene);
        }
    };
    let (mut i, mut j) = (0, 0);
    while i < a.len() || j < b.len() {
        if i < a.len() && j < b.len() && a[i].innovation == b[j].innovation {
            let gene = if rng.uniform() <= MATCHED_FROM_FIRST {
                &a[i]
            } else {
                &b[j]
            };
            add(gene, true);
            i += 1;
            j += 1;
        } else if j >= b.len() || (i < a.len() && a[i].innovation < b[j].innovation) {
            if first_dominant {
                add(&a[i], true);
            } else if combine {
                add(&a[i], false);
            }
            i += 1;
        } else {
            if !first_dominant {
                add(&b[j], true);
            } else if combine {
                add(&b[j], false);
            }
            j += 1;
        }
    }
    // Neurons: parent 1's bias, inputs and outputs, then every endpoint of a
    // child link, from parent 1 where it has the id, else from parent 2.
    let mut neurons: Vec<Neuron> = g1
        .neurons()
        .iter()
        .filter(|n| n.kind != NeuronKind::Hidden)
        .copied()
        .collect();
    // Each endpoint once, in id order; parent 1's non-hidden neurons are in
    // id order too (a genome's neurons are), so both lookups are binary
    // searches. The order of `neurons` is Draft::finish's to fix (by id).
    let mut ends: Vec<u32> = child.iter().flat_map(|l| [l.source, l.target]).collect();
    ends.sort_unstable();
    ends.dedup();
    let fixed = neurons.len();
    for id in ends {
        if neurons[..fixed]
            .binary_search_by_key(&id, |n| n.id)
            .is_err()
            && let Some(&n) = g1.neuron(id).or_else(|| g2.neuron(id))
        {
            neurons.push(n);
        }
    }
    // Matched and unmatched genes were taken in ascending innovation order.
    debug_assert!(child.is_sorted_by_key(|l| l.innovation));
    Draft {
        neurons,
        links: child,
        preference: g1.module_width() == 3,
    }
    .finish()
}
