//! Deterministic genomes: the initial genome of `docs/spec/neat.md` 5.3, and
//! pseudo-random evolved-looking genomes for benchmarks and the fingerprint.

use crate::genome::{Activation, Genome, GenomeLimits, InputName, Link, Neuron, NeuronKind};
use crate::names::{Domain, Method};
use crate::rng::{RunRng, run_seed};

/// Half the CPPN weight range: weights lie in [-1.5, 1.5] (`docs/spec/evolution.md` section 1).
pub const WEIGHT_RANGE_HALF: f64 = 1.5;

/// The ids of an initial genome (`docs/spec/neat.md` 5.3): bias 0, inputs 1..=I,
/// outputs I+1..=I+O, and the next innovation id `1 + I + O + (1+I)*O`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InitialIds {
    /// Inputs, I.
    pub inputs: usize,
    /// Outputs, O.
    pub outputs: usize,
    /// The first id after the genome's ids.
    pub next_innovation: u64,
}

impl InitialIds {
    /// The ids for a domain, method and module count.
    pub fn new(domain: Domain, method: Method, modules: usize) -> InitialIds {
        let inputs = InputName::expected(domain, method).len();
        let outputs = method.outputs_per_module() * modules;
        InitialIds {
            inputs,
            outputs,
            next_innovation: (1 + inputs + outputs + (1 + inputs) * outputs) as u64,
        }
    }

    /// The id of link (t, s): `1 + I + O + t*(1+I) + s`.
    pub fn link_id(&self, t: usize, s: usize) -> u64 {
        (1 + self.inputs + self.outputs + t * (1 + self.inputs) + s) as u64
    }
}

/// An initial genome (`docs/spec/neat.md` 5.3): bias and every input linked to
/// every output, target-major; per link one throw-away draw, then the weight
/// `3u - 1.5`. `modules` is normally `method.initial_modules(domain)`.
pub fn initial_genome_with(
    rng: &mut RunRng,
    domain: Domain,
    method: Method,
    modules: usize,
) -> Genome {
    let ids = InitialIds::new(domain, method, modules);
    let names = InputName::expected(domain, method);
    let mut neurons = vec![Neuron {
        id: 0,
        kind: NeuronKind::Bias,
        activation: None,
        input: None,
    }];
    for (i, &name) in names.iter().enumerate() {
        neurons.push(Neuron {
            id: 1 + i as u32,
            kind: NeuronKind::Input,
            activation: None,
            input: Some(name),
        });
    }
    for t in 0..ids.outputs {
        neurons.push(Neuron {
            id: (1 + ids.inputs + t) as u32,
            kind: NeuronKind::Output,
            activation: Some(Activation::BipolarSigmoid),
            input: None,
        });
    }
    let mut links = Vec::with_capacity(ids.outputs * (1 + ids.inputs));
    for t in 0..ids.outputs {
        for s in 0..=ids.inputs {
            let _throw_away = rng.uniform();
            let weight = 2.0 * WEIGHT_RANGE_HALF * rng.uniform() - WEIGHT_RANGE_HALF;
            links.push(Link {
                innovation: ids.link_id(t, s),
                source: s as u32,
                target: (1 + ids.inputs + t) as u32,
                weight,
                enabled: true,
            });
        }
    }
    Genome::new(
        neurons,
        links,
        method.has_preference(),
        &GenomeLimits::default(),
    )
    .expect("initial genomes are valid by construction")
}

/// An initial genome drawn from a fresh generator with the given seed.
pub fn initial_genome(domain: Domain, method: Method, seed: u64) -> Genome {
    let mut rng = RunRng::new(seed);
    initial_genome_with(&mut rng, domain, method, method.initial_modules(domain))
}

/// A pseudo-random valid genome that looks evolved: an initial genome (MM
/// methods: 1 to 3 modules) with `hidden` split links (each split keeps the
/// old link, as add node does) and as many extra random links, including
/// recurrent ones. Deterministic in (domain, method, seed, hidden).
pub fn sample_genome(domain: Domain, method: Method, seed: u64, hidden: usize) -> Genome {
    let mut rng = RunRng::new(run_seed(
        seed,
        domain.as_str(),
        method.as_str(),
        hidden as u32,
    ));
    let modules = if method.is_module_mutation() {
        1 + rng.below(3)
    } else {
        method.initial_modules(domain)
    };
    let g = initial_genome_with(&mut rng, domain, method, modules);
    let mut neurons = g.neurons().to_vec();
    let mut links = g.links().to_vec();
    let mut next = InitialIds::new(domain, method, modules).next_innovation;
    for _ in 0..hidden {
        let old = links[rng.below(links.len())];
        let h = next as u32;
        let activation = Activation::ALL[rng.below(4)];
        neurons.push(Neuron {
            id: h,
            kind: NeuronKind::Hidden,
            activation: Some(activation),
            input: None,
        });
        links.push(Link {
            innovation: next + 1,
            source: old.source,
            target: h,
            weight: 1.0,
            enabled: true,
        });
        links.push(Link {
            innovation: next + 2,
            source: h,
            target: old.target,
            weight: old.weight,
            enabled: true,
        });
        next += 3;
    }
    for _ in 0..hidden {
        let source = neurons[rng.below(neurons.len())].id;
        let targets: Vec<u32> = neurons
            .iter()
            .filter(|n| matches!(n.kind, NeuronKind::Output | NeuronKind::Hidden))
            .map(|n| n.id)
            .collect();
        let target = targets[rng.below(targets.len())];
        let weight = 2.0 * WEIGHT_RANGE_HALF * rng.uniform() - WEIGHT_RANGE_HALF;
        if !links
            .iter()
            .any(|l| l.source == source && l.target == target)
        {
            links.push(Link {
                innovation: next,
                source,
                target,
                weight,
                enabled: true,
            });
            next += 1;
        }
    }
    Genome::new(
        neurons,
        links,
        method.has_preference(),
        &GenomeLimits::default(),
    )
    .expect("sample genomes are valid by construction")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn initial_ids_follow_neat_5_3() {
        // Dual task 2M: I = 4, O = 6; link (t, s) = 11 + 5t + s; next = 41.
        let ids = InitialIds::new(Domain::DualTask, Method::TwoModules, 2);
        assert_eq!(ids.link_id(0, 0), 11);
        assert_eq!(ids.link_id(5, 4), 40);
        assert_eq!(ids.next_innovation, 41);
        // Team patrol SPG: I = 6 (z and s), O = 2.
        let ids = InitialIds::new(Domain::TeamPatrol, Method::Spg, 1);
        assert_eq!((ids.inputs, ids.outputs, ids.next_innovation), (6, 2, 23));
    }

    #[test]
    fn sample_genomes_validate_for_their_method() {
        for &d in Domain::ALL {
            for &m in Method::ALL {
                for h in 0..4 {
                    let g = sample_genome(d, m, 11, h);
                    g.validate_for(d, m).unwrap();
                    assert_eq!(g.hidden_count(), h);
                    assert_eq!(
                        Genome::from_json(&g.to_json(), &GenomeLimits::default()).unwrap(),
                        g
                    );
                }
            }
        }
    }
}
