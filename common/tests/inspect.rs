//! The networks and the traced episode of `common::inspect`: the same
//! evaluation bits as `evaluate`, every neuron and link of the genome and
//! of each decoded brain, and activations that follow the episode.

use common::evaluate::{build_minds, evaluate};
use common::genome::{Genome, GenomeLimits, NeuronKind};
use common::inspect::{SubstrateRole, trace};
use common::profile::{Corrected, Original, Profile};
use common::sample::initial_genome;
use common::{Domain, Method, ProfileKind};

fn golden(name: &str) -> Genome {
    let path = format!("{}/tests/golden/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Genome::from_json(&text, &GenomeLimits::default()).unwrap()
}

/// Per robot, per brain: (links, inputs, hidden neurons) as decoded.
fn shapes<P: Profile>(
    genome: &Genome,
    domain: Domain,
    method: Method,
) -> Vec<Vec<(usize, usize, usize)>> {
    build_minds::<P>(genome, domain, method)
        .iter()
        .map(|m| {
            m.brains
                .iter()
                .map(|b| (b.links(), b.input_count(), b.hidden_count()))
                .collect()
        })
        .collect()
}

fn check(genome: &Genome, domain: Domain, method: Method, profile: ProfileKind) {
    let what = format!("{domain} {method} {profile}");
    let plain = evaluate(genome, domain, method, profile, true).unwrap();
    let (net, tr) = trace(genome, domain, method, profile).unwrap();
    // The same episode, bit for bit.
    assert_eq!(
        tr.evaluation.fitness.to_bits(),
        plain.fitness.to_bits(),
        "{what}"
    );
    assert_eq!(tr.evaluation, plain, "{what}");

    // The CPPN: every neuron and link of the genome; inputs at the bottom,
    // outputs on the top layer, every hidden neuron strictly between.
    assert_eq!(net.cppn.nodes.len(), genome.neurons().len(), "{what}");
    assert_eq!(net.cppn.links.len(), genome.links().len(), "{what}");
    let top = net
        .cppn
        .nodes
        .iter()
        .filter(|n| n.kind == NeuronKind::Output)
        .map(|n| n.layer)
        .max()
        .unwrap();
    for n in &net.cppn.nodes {
        match n.kind {
            NeuronKind::Bias | NeuronKind::Input => assert_eq!(n.layer, 0, "{what}"),
            NeuronKind::Output => assert_eq!(n.layer, top, "{what}"),
            NeuronKind::Hidden => assert!(n.layer > 0 && n.layer < top, "{what}"),
        }
    }
    let outputs: Vec<&str> = net
        .cppn
        .nodes
        .iter()
        .filter(|n| n.kind == NeuronKind::Output)
        .map(|n| n.label.as_str())
        .collect();
    assert_eq!(outputs[0], "W0", "{what}");
    assert_eq!(outputs[1], "B0", "{what}");
    if method.has_preference() {
        assert_eq!(outputs[2], "P0", "{what}");
    }

    // The brains: as many as decoded, each with its links and neurons.
    let decoded = match profile {
        ProfileKind::Corrected => shapes::<Corrected>(genome, domain, method),
        ProfileKind::Original => shapes::<Original>(genome, domain, method),
    };
    assert_eq!(net.robots.len(), decoded.len(), "{what}");
    for (bv, brains) in net.robots.iter().zip(&decoded) {
        assert_eq!(bv.len(), brains.len(), "{what}");
        for (v, &(links, inputs, hidden)) in bv.iter().zip(brains) {
            assert_eq!(v.links.len(), links, "{what}");
            let count = |r| v.neurons.iter().filter(|n| n.role == r).count();
            assert_eq!(count(SubstrateRole::Input), inputs, "{what}");
            assert_eq!(count(SubstrateRole::Hidden), hidden, "{what}");
            assert_eq!(count(SubstrateRole::Output), 3, "{what}");
            assert_eq!(
                count(SubstrateRole::Preference),
                usize::from(method.has_preference()),
                "{what}"
            );
            for l in &v.links {
                assert!(l.source < inputs + hidden, "{what}");
                assert!(l.target >= inputs, "{what}");
                assert!(l.weight != 0.0 && l.weight.abs() <= 3.0, "{what}");
            }
        }
    }

    // The trace: a step per recorded pose, the brain that acted, the
    // brain's values in neuron order, and activations that change.
    assert_eq!(tr.steps.len(), plain.envs.len(), "{what}");
    let mut changed = false;
    for (steps, env) in tr.steps.iter().zip(&plain.envs) {
        let poses = env.trajectory.as_ref().unwrap();
        assert_eq!(steps.len(), poses.len(), "{what}");
        assert_eq!(steps.len() as u32, env.steps, "{what}");
        for (s, p) in steps.iter().zip(poses) {
            assert_eq!(s.len(), p.brains.len(), "{what}");
            for (r, rs) in s.iter().enumerate() {
                assert_eq!(rs.brain, p.brains[r], "{what}");
                let bv = &net.robots[r][rs.brain as usize];
                assert_eq!(rs.values.len(), bv.neurons.len(), "{what}");
                let preferences = if method.has_preference() {
                    net.robots[r].len()
                } else {
                    0
                };
                assert_eq!(rs.preferences.len(), preferences, "{what}");
                for (v, n) in rs.values.iter().zip(&bv.neurons) {
                    if n.role != SubstrateRole::Input {
                        assert!((0.0..=1.0).contains(v), "{what}: sigmoid {v}");
                    }
                }
            }
        }
        changed |= steps.windows(2).any(|w| w[0][0].values != w[1][0].values);
    }
    assert!(changed, "{what}: the activations change during the episode");
}

#[test]
fn every_domain_and_method_traces_the_evaluations_bits() {
    for &domain in Domain::ALL {
        for &method in Method::ALL {
            let g = initial_genome(domain, method, 11);
            check(&g, domain, method, ProfileKind::Corrected);
        }
    }
}

#[test]
fn goldens_with_hidden_neurons_trace_in_both_profiles() {
    for (name, domain, method) in [
        (
            "dual_task-2M-h1gauss-o35",
            Domain::DualTask,
            Method::TwoModules,
        ),
        (
            "team_patrol-MT2-h1gauss-o59",
            Domain::TeamPatrol,
            Method::Mt,
        ),
        (
            "lone_patrol-1M-h1gauss-o3",
            Domain::LonePatrol,
            Method::OneModule,
        ),
        (
            "two_rooms-2M-h1gauss-o0",
            Domain::TwoRooms,
            Method::TwoModules,
        ),
    ] {
        let g = golden(name);
        assert!(g.hidden_count() > 0, "{name}");
        for profile in [ProfileKind::Original, ProfileKind::Corrected] {
            check(&g, domain, method, profile);
        }
    }
}
