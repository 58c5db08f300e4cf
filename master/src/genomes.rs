//! A run's genomes as the workers receive them: each pending genome's wire bytes, made once per generation, patched from a parent's where only weights differ.
//!
//! Every genome a generation sends is encoded once ([`WireGenomes::pending`])
//! and each lease shares those bytes. An offspring whose structure is a
//! parent's ([`Run::reweighted`]: a weight mutant, or a crossover child
//! that took every gene from one parent) has that parent's bytes with
//! other weights, so its bytes are the parent's copied with each link's
//! weight written at the offsets the parent's bytes were found to have
//! ([`proto::encoded::WeightLayout`], shared down the lineage): the
//! encoder's work for nearly all of each generation's new genomes becomes
//! a copy (`docs/performance.md` section 3, seventh, ninth and tenth
//! rounds). The bytes are the same either way
//! (`tests::patched_generations_are_the_encoded_ones`), so
//! nothing a worker sees, and no history, depends on which way they were
//! made. Keeping the members' bytes from one generation to the next costs
//! only the elites' (the pending genomes' bytes are held for the leases
//! anyway); a restored run starts without them and encodes its first
//! generation whole.

use prost::bytes::Bytes;
use proto::encoded::{WeightLayout, encode_core_genome};
use rustc_hash::FxHashMap;

use crate::run::Run;

/// One member's wire bytes, and where their weights are when every link
/// has a weight field (no weight is 0), the layout a patch needs of a
/// parent.
#[derive(Debug, Clone)]
struct Source {
    bytes: Bytes,
    layout: Option<WeightLayout>,
}

/// A run's wire genomes for one generation.
#[derive(Debug, Default, Clone)]
pub struct WireGenomes {
    /// The pending genomes' bytes, in [`Run::pending`] order.
    pub pending: Vec<Bytes>,
    /// Every member's bytes that are known, by genome id: the next
    /// generation's parents.
    sources: FxHashMap<u64, Source>,
    /// How many of `pending` were patched from a parent's bytes.
    patched: usize,
}

impl WireGenomes {
    /// The run's pending genomes, each encoded.
    pub fn of(run: &Run) -> WireGenomes {
        WireGenomes::next(run, &WireGenomes::default())
    }

    /// The run's pending genomes after a reproduction, `previous` being the
    /// generation before's: an offspring that is a parent's with other
    /// weights, the parent's bytes being there, is patched from them, any
    /// other genome encoded. The members that stay on (elites) keep their
    /// bytes for the generation after.
    pub fn next(run: &Run, previous: &WireGenomes) -> WireGenomes {
        // In birth order, so by ascending child id.
        let reweighted = run.reweighted();
        let parent = |id: u64| {
            reweighted
                .binary_search_by_key(&id, |&(child, _)| child)
                .ok()
                .map(|k| reweighted[k].1)
        };
        let individuals = &run.population().individuals;
        let mut wire = WireGenomes {
            pending: Vec::with_capacity(individuals.len()),
            sources: FxHashMap::with_capacity_and_hasher(individuals.len(), Default::default()),
            patched: 0,
        };
        for x in individuals {
            if x.result.is_some() {
                if let Some(s) = previous.sources.get(&x.id) {
                    wire.sources.insert(x.id, s.clone());
                }
                continue;
            }
            let patched = parent(x.id)
                .and_then(|p| previous.sources.get(&p))
                .and_then(|s| {
                    let layout = s.layout.as_ref()?;
                    Some((layout.patch(&s.bytes, &x.genome)?, layout))
                });
            let source = match patched {
                // A patch succeeds only when no weight of the child is 0,
                // so the child's bytes have the parent's layout.
                Some((bytes, layout)) => {
                    wire.patched += 1;
                    Source {
                        bytes,
                        layout: Some(layout.clone()),
                    }
                }
                None => {
                    let bytes = encode_core_genome(&x.genome);
                    let layout = WeightLayout::of(&bytes, &x.genome);
                    Source { bytes, layout }
                }
            };
            wire.pending.push(source.bytes.clone());
            wire.sources.insert(x.id, source);
        }
        wire
    }

    /// The wire bytes of member `id`, when known: every pending genome's,
    /// and the elites' that the generation before had.
    pub fn bytes(&self, id: u64) -> Option<&[u8]> {
        self.sources.get(&id).map(|s| &s.bytes[..])
    }

    /// How many pending genomes were patched from their parent's bytes.
    pub fn patched(&self) -> usize {
        self.patched
    }
}

#[cfg(test)]
mod tests {
    use common::{Domain, Method};

    use super::*;
    use crate::neat::config::NeatConfig;
    use crate::neat::population::EvalResult;

    /// A deterministic stand-in fitness per genome, so that the runs evolve.
    fn results(run: &Run) -> Vec<EvalResult> {
        run.pending()
            .iter()
            .map(|(id, g)| EvalResult {
                fitness: 1.0 + (g.links().len() as f64) + (*id % 7) as f64 * 0.25,
                brain_steps: Default::default(),
            })
            .collect()
    }

    /// Over generations of real reproduction, each generation's bytes made
    /// with patches are the bytes of encoding each pending genome; most
    /// offspring that are a parent's with other weights are patched, among
    /// them crossover children, a snapshot taking its genomes from them is
    /// the encoded one, and a restored run (no lineage, no sources)
    /// encodes everything.
    #[test]
    fn patched_generations_are_the_encoded_ones() {
        for (k, (&d, &m)) in Domain::ALL
            .iter()
            .zip(Method::ALL.iter().step_by(2))
            .enumerate()
        {
            let config = NeatConfig {
                population: 60,
                ..NeatConfig::default()
            };
            let mut run = Run::new(d, m, config, 17 + k as u64).expect("a run");
            let mut wire = WireGenomes::of(&run);
            let (mut patched, mut reweighted, mut crossed) = (0, 0, 0);
            for generation in 0..12 {
                run.next_generation(results(&run)).expect("a generation");
                wire = WireGenomes::next(&run, &wire);
                let encoded: Vec<Bytes> = run
                    .pending()
                    .iter()
                    .map(|(_, g)| encode_core_genome(g))
                    .collect();
                assert_eq!(wire.pending, encoded, "{d:?} {m:?} generation {generation}");
                // A snapshot made from the wire bytes is the one that
                // encodes every genome, and every pending genome's bytes
                // are at hand for it.
                assert!(
                    run.pending()
                        .iter()
                        .all(|(id, _)| wire.bytes(*id).is_some())
                );
                assert_eq!(
                    run.checkpoint_bytes_with(|id| wire.bytes(id)),
                    run.checkpoint_bytes(),
                    "{d:?} {m:?} generation {generation}"
                );
                patched += wire.patched();
                reweighted += run.reweighted().len();
                let individuals = &run.population().individuals;
                crossed += run
                    .reweighted()
                    .iter()
                    .filter(|(child, _)| {
                        let x = individuals.iter().find(|x| x.id == *child);
                        x.expect("a pending child").parent_species[1].is_some()
                    })
                    .count();
                let restored = Run::restore(run.checkpoint()).expect("restores");
                let fresh = WireGenomes::next(&restored, &wire);
                assert_eq!(fresh.patched(), 0);
                assert_eq!(fresh.pending, encoded);
            }
            assert!(
                patched > 0 && patched * 10 >= reweighted * 8,
                "{d:?} {m:?}: {patched} of {reweighted} reweighted offspring patched"
            );
            assert!(crossed > 0, "{d:?} {m:?}: no crossover child reweighted");
        }
    }
}
