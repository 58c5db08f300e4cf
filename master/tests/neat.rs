//! The NEAT engine: each operator's rules, crossover across module counts,
//! a population kept at exactly N, every genome valid, the species count
//! held near its target, checkpoints that continue identically, and an
//! in-process evolution that solves the dual task.

use std::collections::HashMap;

use common::evaluate::build_minds;
use common::genome::{Genome, GenomeLimits, Link, NeuronKind, Weights};
use common::profile::Corrected;
use common::rng::{RunRng, splitmix64};
use common::sample::{InitialIds, initial_genome};
use common::{Domain, Method, ProfileKind};
use master::evolve::{evaluate_pending, evolve};
use master::neat::config::{NeatConfig, OperatorWeights};
use master::neat::crossover::crossover;
use master::neat::mutate::{
    Draft, Innovations, ModuleMutation, add_link, add_node, module_gate_open, module_mutation,
    mutant, mutate, mutate_weights,
};
use master::neat::population::EvalResult;
use master::run::{GenerationRecord, Run, encode_results};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn next_id(domain: Domain, method: Method) -> u64 {
    InitialIds::new(domain, method, method.initial_modules(domain)).next_innovation
}

#[test]
fn add_node_keeps_the_old_link_and_adds_weight_one_and_the_old_weight() {
    let g = initial_genome(Domain::DualTask, Method::OneModule, 3);
    for seed in 0..20 {
        let mut rng = RunRng::new(seed);
        let mut inn = Innovations::new(next_id(Domain::DualTask, Method::OneModule));
        let mut d = Draft::of(&g);
        add_node(&mut rng, &mut d, &mut inn);
        let child = d.finish().unwrap();
        assert_eq!(child.links().len(), g.links().len() + 2);
        for old in g.links() {
            assert!(
                child.links().contains(old),
                "old link {} unchanged",
                old.innovation
            );
        }
        let h = child
            .neurons()
            .iter()
            .find(|n| n.kind == NeuronKind::Hidden)
            .unwrap();
        let into: Vec<&Link> = child.links().iter().filter(|l| l.target == h.id).collect();
        let out: Vec<&Link> = child.links().iter().filter(|l| l.source == h.id).collect();
        assert_eq!((into.len(), out.len()), (1, 1));
        assert_eq!(into[0].weight, 1.0);
        let split = g
            .links()
            .iter()
            .find(|l| l.source == into[0].source && l.target == out[0].target)
            .unwrap();
        assert_eq!(out[0].weight, split.weight);
        assert_eq!(
            (h.id as u64, into[0].innovation, out[0].innovation),
            (inn.next - 3, inn.next - 2, inn.next - 1)
        );
    }
}

#[test]
fn structural_ids_are_reused_within_a_generation_only() {
    let g = initial_genome(Domain::DualTask, Method::OneModule, 3);
    let cfg = NeatConfig::default();
    let mut inn = Innovations::new(next_id(Domain::DualTask, Method::OneModule));
    let mut rng = RunRng::new(9);
    let mut split_ids: HashMap<(u32, u32), (u32, Vec<u64>)> = HashMap::new();
    let mut pair_ids: HashMap<(u32, u32), u64> = HashMap::new();
    for _ in 0..60 {
        let mut d = Draft::of(&g);
        add_node(&mut rng, &mut d, &mut inn);
        let c = d.finish().unwrap();
        let h = c
            .neurons()
            .iter()
            .find(|n| n.kind == NeuronKind::Hidden)
            .unwrap()
            .id;
        let into = c.links().iter().find(|l| l.target == h).unwrap();
        let out = c.links().iter().find(|l| l.source == h).unwrap();
        let key = (into.source, out.target);
        let ids = (h, vec![into.innovation, out.innovation]);
        assert_eq!(
            split_ids.entry(key).or_insert_with(|| ids.clone()),
            &ids,
            "same split, same ids"
        );
        let mut d = Draft::of(&g);
        if add_link(&mut rng, &mut d, &mut inn, &cfg) {
            let new = *d.links.iter().find(|l| !g.links().contains(l)).unwrap();
            let id = *pair_ids
                .entry((new.source, new.target))
                .or_insert(new.innovation);
            assert_eq!(id, new.innovation, "same new pair, same id");
        }
    }
    assert!(
        split_ids.len() > 3 && pair_ids.len() > 1,
        "several distinct changes were made"
    );
    let mut all: Vec<u64> = split_ids
        .values()
        .flat_map(|(h, l)| [*h as u64, l[0], l[1]])
        .collect();
    all.extend(pair_ids.values());
    let n = all.len();
    all.sort_unstable();
    all.dedup();
    assert_eq!(all.len(), n, "distinct changes get distinct ids");
    // A new generation clears the tables: the same split gets new ids.
    inn.clear_tables();
    let before = inn.next;
    let mut d = Draft::of(&g);
    add_node(&mut RunRng::new(1), &mut d, &mut inn);
    assert_eq!(inn.next, before + 3);
}

fn mm_genome(domain: Domain, hidden_splits: usize, seed: u64) -> (Genome, Innovations) {
    let g = initial_genome(domain, Method::MmD, seed);
    let mut inn = Innovations::new(next_id(domain, Method::MmD));
    let mut d = Draft::of(&g);
    let mut rng = RunRng::new(seed);
    for _ in 0..hidden_splits {
        add_node(&mut rng, &mut d, &mut inn);
    }
    (d.finish().unwrap(), inn)
}

#[test]
fn mm_d_copies_a_module_into_an_identical_brain() {
    for domain in [Domain::DualTask, Domain::TeamPatrol] {
        let (g, mut inn) = mm_genome(domain, 2, 4);
        let mut d = Draft::of(&g);
        module_mutation(
            &mut RunRng::new(2),
            &mut d,
            &mut inn,
            ModuleMutation::Duplicate,
            0.375,
        );
        let g2 = d.finish().unwrap();
        g2.validate_for(domain, Method::MmD).unwrap();
        assert_eq!(g2.modules(), 2);
        let targets = if domain.is_patrol() {
            9 + 3 + 1
        } else {
            10 + 3 + 1
        };
        for mind in build_minds::<Corrected>(&g2, domain, Method::MmD) {
            let (a, b) = (&mind.brains[0], &mind.brains[1]);
            assert_eq!(a.links(), b.links());
            for t in 0..targets {
                assert_eq!(a.target_links(t), b.target_links(t), "target {t}");
            }
        }
        // Identical brains: equal preferences every step, so brain 0 always acts.
        let e = common::evaluate::evaluate(&g2, domain, Method::MmD, ProfileKind::Corrected, false)
            .unwrap();
        assert!(e.brain_steps.iter().all(|r| r[1] == 0));
    }
}

#[test]
fn mm_p_links_weigh_one_from_the_copied_outputs() {
    let (g, mut inn) = mm_genome(Domain::TwoRooms, 2, 5);
    let old = g.output_ids();
    let mut d = Draft::of(&g);
    module_mutation(
        &mut RunRng::new(3),
        &mut d,
        &mut inn,
        ModuleMutation::Previous,
        0.375,
    );
    let g2 = d.finish().unwrap();
    let new: Vec<u32> = g2
        .output_ids()
        .into_iter()
        .filter(|o| !old.contains(o))
        .collect();
    assert_eq!(new.len(), 3);
    for (r, &o) in new.iter().enumerate() {
        let into: Vec<&Link> = g2.links().iter().filter(|l| l.target == o).collect();
        assert_eq!(into.len(), 1);
        assert_eq!(into[0].weight, 1.0);
        assert_eq!(into[0].source, old[r], "role {r} copies role {r}");
    }
    // Ids interleave: neuron, its links, next neuron.
    let l0 = g2
        .links()
        .iter()
        .find(|l| l.target == new[0])
        .unwrap()
        .innovation;
    assert_eq!((new[0] as u64 + 1, new[1] as u64), (l0, l0 + 1));
}

#[test]
fn mm_r_makes_at_most_the_copied_outputs_in_degree() {
    for seed in 0..30 {
        let (g, mut inn) = mm_genome(Domain::DualTask, 3, seed);
        let old = g.output_ids();
        let mut d = Draft::of(&g);
        module_mutation(
            &mut RunRng::new(seed),
            &mut d,
            &mut inn,
            ModuleMutation::Random,
            0.375,
        );
        let g2 = d.finish().unwrap();
        g2.validate_for(Domain::DualTask, Method::MmR).unwrap();
        let new: Vec<u32> = g2
            .output_ids()
            .into_iter()
            .filter(|o| !old.contains(o))
            .collect();
        for (r, &o) in new.iter().enumerate() {
            let degree = g.links().iter().filter(|l| l.target == old[r]).count();
            let made = g2.links().iter().filter(|l| l.target == o).count();
            assert!(made <= degree, "role {r}: {made} > {degree}");
            assert!(
                g2.links()
                    .iter()
                    .filter(|l| l.target == o)
                    .all(|l| l.weight.abs() <= 0.375)
            );
        }
    }
}

#[test]
fn crossover_of_one_and_three_modules_is_valid_both_ways() {
    let (g1, mut inn) = mm_genome(Domain::DualTask, 3, 6);
    let mut d = Draft::of(&g1);
    let mut rng = RunRng::new(8);
    module_mutation(&mut rng, &mut d, &mut inn, ModuleMutation::Duplicate, 0.375);
    module_mutation(&mut rng, &mut d, &mut inn, ModuleMutation::Random, 0.375);
    let g3 = d.finish().unwrap();
    assert_eq!((g1.modules(), g3.modules()), (1, 3));
    for seed in 0..20 {
        let mut rng = RunRng::new(seed);
        for (a, fa, b, fb) in [
            (&g1, 0.5, &g3, 0.7),
            (&g3, 0.5, &g1, 0.7),
            (&g1, 0.6, &g3, 0.6),
        ] {
            let (c, _) = crossover(&mut rng, a, fa, b, fb, 0.1).unwrap();
            c.validate_for(Domain::DualTask, Method::MmR).unwrap();
            // All of parent 1's outputs survive.
            for o in a.output_ids() {
                assert!(c.output_ids().contains(&o));
            }
            assert!(c.modules() >= a.modules());
        }
    }
}

#[test]
fn weight_mutation_keeps_weights_in_range() {
    let g = initial_genome(Domain::LonePatrol, Method::ThreeModules, 2);
    let cfg = NeatConfig::default();
    let mut rng = RunRng::new(4);
    let mut d = Draft::of(&g);
    for _ in 0..500 {
        mutate_weights(&mut rng, &mut Weights::of(&mut d.links), &cfg);
    }
    assert!(d.links.iter().all(|l| l.weight.abs() <= 1.5));
    assert!(
        d.links
            .iter()
            .zip(g.links())
            .any(|(a, b)| a.weight != b.weight)
    );
}

/// A population of `population` aiming at `min`-`max` species, its
/// structural operators boosted (weights 0.4, add link, add node and module
/// mutation 0.2 each) so that a few generations exercise them all.
fn boosted(population: usize, min: usize, max: usize) -> NeatConfig {
    NeatConfig {
        population,
        target_species_min: min,
        target_species_max: max,
        operators: OperatorWeights {
            weights: 0.4,
            add_link: 0.2,
            add_node: 0.2,
            module: 0.2,
        },
        ..NeatConfig::default()
    }
}

#[test]
fn mutant_answers_as_mutate_and_finish_like_do() {
    // Parents of every shape: evolved with the structural operators
    // boosted, for a method without modules and the three MM methods (whose
    // gate decides whether the module mutation is in the roulette).
    let cfg = boosted(40, 3, 5);
    let (mut reweighted, mut structural, mut gates) = (0, 0, [0; 2]);
    for (k, method) in [Method::OneModule, Method::MmP, Method::MmR, Method::MmD]
        .into_iter()
        .enumerate()
    {
        let domain = Domain::DualTask;
        let mm = ModuleMutation::of(method);
        let mut run = Run::new(domain, method, cfg.clone(), 90 + k as u64).unwrap();
        let mut inn = Innovations::new(1 << 20);
        for generation in 0..12 {
            for (i, (_, parent)) in run.pending().into_iter().enumerate() {
                // The gate written as the spec reads: H + 1 >= O.
                let d = Draft::of(parent);
                let plain = d.hidden() + 1 >= d.output_ids().len();
                assert_eq!(module_gate_open(&d), plain);
                gates[plain as usize] += 1;
                let seed = splitmix64((generation << 16 | i) as u64 ^ k as u64);
                let (mut rng_a, mut inn_a) = (RunRng::new(seed), inn.clone());
                let mut d = Draft::of(parent);
                mutate(&mut rng_a, &mut d, &mut inn_a, &cfg, mm);
                let a = d.finish_like(parent).unwrap();
                let (mut rng_b, mut inn_b) = (RunRng::new(seed), inn.clone());
                let b = mutant(&mut rng_b, parent, &mut inn_b, &cfg, mm).unwrap();
                assert_eq!(a, b, "generation {generation}, parent {i}");
                assert_eq!(inn_a, inn_b);
                assert_eq!(rng_a.uniform().to_bits(), rng_b.uniform().to_bits());
                if a.1 {
                    reweighted += 1;
                } else {
                    structural += 1;
                }
                inn = inn_a;
            }
            inn.clear_tables();
            let results = random_fitness(&run, 5);
            run.next_generation(results).unwrap();
        }
    }
    // Both paths, and both sides of the gate, were taken often.
    assert!(
        reweighted > 500 && structural > 500,
        "{reweighted}, {structural}"
    );
    assert!(gates[0] > 50 && gates[1] > 50, "{gates:?}");
}

/// A random fitness landscape: each genome id's fitness is a fixed pseudo-random number.
fn random_fitness(run: &Run, seed: u64) -> Vec<EvalResult> {
    run.pending()
        .iter()
        .map(|(id, _)| {
            let u = (splitmix64(id ^ seed) >> 11) as f64 / (1u64 << 53) as f64;
            EvalResult {
                fitness: u.max(1e-7),
                brain_steps: vec![vec![1]].into(),
            }
        })
        .collect()
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    )
}

#[test]
fn every_genome_ever_produced_validates_and_the_population_stays_n() {
    let methods = prop::sample::select(Method::ALL.to_vec());
    let domains = prop::sample::select(Domain::ALL.to_vec());
    runner(8)
        .run(
            &(methods, domains, any::<u64>()),
            |(method, domain, seed)| {
                // Structural operators boosted so that 25 generations exercise them all.
                let cfg = boosted(60, 5, 7);
                let mut run = Run::new(domain, method, cfg, seed).unwrap();
                for _ in 0..25 {
                    for (id, g) in run.pending() {
                        g.validate_for(domain, method)
                            .map_err(|e| TestCaseError::fail(format!("genome {id}: {e}")))?;
                        Genome::from_json(&g.to_json(), &GenomeLimits::default()).unwrap();
                    }
                    let results = random_fitness(&run, seed);
                    run.next_generation(results).unwrap();
                    prop_assert_eq!(run.population().individuals.len(), 60);
                }
                Ok(())
            },
        )
        .unwrap();
}

#[test]
fn species_count_stays_near_its_target_on_a_random_landscape() {
    let domains = prop::sample::select(vec![Domain::DualTask, Domain::LonePatrol]);
    runner(4)
        .run(&(domains, any::<u64>()), |(domain, seed)| {
            let mut run =
                Run::new(domain, Method::OneModule, NeatConfig::paper(domain), seed).unwrap();
            let (mut within, mut seen) = (0, 0);
            while run.generation() < 100 {
                let results = random_fitness(&run, seed);
                if let Some(r) = run.next_generation(results).unwrap()
                    && r.stats.generation >= 50
                {
                    seen += 1;
                    if (40..=60).contains(&r.stats.species) {
                        within += 1;
                    }
                }
            }
            prop_assert_eq!(seen, 51);
            prop_assert!(
                within * 10 >= seen * 9,
                "species within 40-60 in only {} of {} generations",
                within,
                seen
            );
            Ok(())
        })
        .unwrap();
}

fn small_run(seed: u64) -> Run {
    let cfg = NeatConfig {
        population: 50,
        target_species_min: 4,
        target_species_max: 6,
        ..NeatConfig::default()
    };
    Run::new(Domain::DualTask, Method::MmR, cfg, seed).unwrap()
}

fn step(run: &mut Run) -> Option<GenerationRecord> {
    let results = evaluate_pending(run, ProfileKind::Corrected, 2);
    run.next_generation(results).unwrap()
}

#[test]
fn a_restored_checkpoint_continues_identically() {
    let mut a = small_run(77);
    let mut history_a = Vec::new();
    for _ in 0..41 {
        history_a.extend(step(&mut a));
    }
    let mut b = small_run(77);
    let mut history_b = Vec::new();
    for _ in 0..21 {
        history_b.extend(step(&mut b));
    }
    let bytes = b.checkpoint_bytes();
    drop(b);
    let mut c = Run::restore_bytes(&bytes).unwrap();
    for _ in 0..20 {
        history_b.extend(step(&mut c));
    }
    assert_eq!(history_a.len(), 40);
    assert_eq!(history_a, history_b);
    assert_eq!(a.checkpoint_bytes(), c.checkpoint_bytes());
}

#[test]
fn a_snapshot_plus_the_results_log_rebuilds_the_run() {
    // The master stores a snapshot every few steps and each step's results
    // in between; replaying the log onto the snapshot must give the state
    // the live run reached, bit for bit, and carry on identically.
    let mut live = small_run(78);
    let mut log = Vec::new();
    let mut snapshot = None;
    for k in 0..30u32 {
        assert_eq!(live.step(), k);
        if k == 12 {
            snapshot = Some(live.checkpoint_bytes());
        }
        let results = evaluate_pending(&live, ProfileKind::Corrected, 2);
        log.push((k, encode_results(&results)));
        live.next_generation(results).unwrap();
    }
    let mut rebuilt = Run::restore_bytes(&snapshot.unwrap()).unwrap();
    assert_eq!(rebuilt.step(), 12);
    // Steps before the snapshot are skipped, the rest applied in order.
    rebuilt
        .replay(log.iter().map(|(k, b)| (*k, b.as_slice())))
        .unwrap();
    assert_eq!(rebuilt.step(), 30);
    assert_eq!(rebuilt.checkpoint_bytes(), live.checkpoint_bytes());
    for _ in 0..5 {
        assert_eq!(step(&mut rebuilt), step(&mut live));
    }
    // A hole in the log and a damaged entry are errors, not a silent fork.
    let mut gap = Run::restore_bytes(&live.checkpoint_bytes()).unwrap();
    let next = gap.step();
    let results = encode_results(&evaluate_pending(&gap, ProfileKind::Corrected, 2));
    let e = gap
        .replay([(next + 1, results.as_slice())])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&format!("from step {next} to step {}", next + 1)),
        "{e}"
    );
    let e = gap
        .replay([(next, &results[..results.len() - 3])])
        .unwrap_err()
        .to_string();
    assert!(e.contains(&format!("stored results of step {next}")), "{e}");
    let e = gap
        .replay([(next, &b"nonsense"[..])])
        .unwrap_err()
        .to_string();
    assert!(e.contains("wrong magic"), "{e}");
    assert_eq!(gap.step(), next, "nothing was applied");
}

#[test]
fn results_of_the_wrong_shape_are_refused() {
    let mut run = small_run(1);
    let e = run.next_generation(vec![]).unwrap_err().to_string();
    assert!(e.contains("expected 50 evaluation results"), "{e}");
    let mut bad = random_fitness(&run, 1);
    bad[3].fitness = f64::NAN;
    assert!(
        run.next_generation(bad)
            .unwrap_err()
            .to_string()
            .contains("result 3")
    );
    assert_eq!(run.generation(), 0, "nothing was applied");
    assert_eq!(run.pending().len(), 50);
    let mut c = run.checkpoint();
    c.version = 99;
    let e = Run::restore(c).unwrap_err().to_string();
    assert!(e.contains("version 99"), "{e}");
    let mut v: serde_json::Value = serde_json::from_slice(&run.checkpoint_json()).unwrap();
    v["version"] = 99.into();
    let e = Run::restore_bytes(v.to_string().as_bytes())
        .unwrap_err()
        .to_string();
    assert!(e.contains("version 99"), "{e}");
    assert!(Run::restore_bytes(b"{").is_err());
}

#[test]
fn both_checkpoint_formats_restore_the_same_run_and_damage_is_refused() {
    let mut run = small_run(5);
    for _ in 0..6 {
        let results = random_fitness(&run, 9);
        run.next_generation(results).unwrap();
    }
    let v2 = run.checkpoint_bytes();
    let v1 = run.checkpoint_json();
    assert!(v2.starts_with(master::run::CHECKPOINT_MAGIC) && v1.starts_with(b"{"));
    assert!(
        v2.len() * 2 < v1.len(),
        "v2 {} bytes, v1 {}",
        v2.len(),
        v1.len()
    );
    let mut from_v2 = Run::restore_bytes(&v2).unwrap();
    let mut from_v1 = Run::restore_bytes(&v1).unwrap();
    assert_eq!(from_v2.checkpoint_bytes(), v2);
    assert_eq!(from_v1.checkpoint_bytes(), v2);
    assert_eq!(from_v2.checkpoint_json(), v1);
    // All three continue identically.
    for g in 0..4 {
        let results = random_fitness(&run, 100 + g);
        run.next_generation(results.clone()).unwrap();
        from_v2.next_generation(results.clone()).unwrap();
        from_v1.next_generation(results).unwrap();
    }
    assert_eq!(from_v2.checkpoint_bytes(), run.checkpoint_bytes());
    assert_eq!(from_v1.checkpoint_bytes(), run.checkpoint_bytes());
    // Every truncation and trailing bytes are errors, never a different run.
    for cut in [0, 3, 6, 9, 20, v2.len() / 2, v2.len() - 1] {
        assert!(Run::restore_bytes(&v2[..cut]).is_err(), "cut at {cut}");
    }
    let mut longer = v2.clone();
    longer.push(0);
    assert!(Run::restore_bytes(&longer).is_err());
}

#[test]
fn mt_solves_the_dual_task_in_process() {
    // The paper: MT solves every dual-task run in under 100 generations.
    let (domain, method) = (Domain::DualTask, Method::Mt);
    let seed = Run::seed_for(1, domain, method, 0);
    let mut run = Run::new(domain, method, NeatConfig::paper(domain), seed).unwrap();
    let mut solved = None;
    evolve(&mut run, ProfileKind::Corrected, 2, 300, Some(1.0), |r| {
        if r.stats.champion_fitness >= 1.0 {
            solved = Some(r.stats.generation);
        }
    })
    .unwrap();
    let g = solved.expect("MT reaches fitness 1.0 within 300 generations");
    assert!(g < 300);
}

#[test]
fn stored_results_keep_the_nested_brain_steps_form() {
    // The master holds brain steps flat (common::brain_steps::BrainSteps),
    // but result logs and checkpoints written by earlier builds hold them
    // as Vec<Vec<u64>>: the bytes must be the nested form's, both ways.
    use master::run::{RESULTS_MAGIC, decode_results};
    #[derive(serde::Serialize)]
    struct Nested {
        fitness: f64,
        brain_steps: Vec<Vec<u64>>,
    }
    let rows: Vec<Vec<Vec<u64>>> = vec![
        vec![],
        vec![vec![450]],
        vec![vec![3, 0, 1 << 40]],
        vec![vec![1, 2, 3, 4, 5, 6]],
        vec![vec![1, 2], vec![], vec![7, 8, 9]],
    ];
    let results: Vec<EvalResult> = rows
        .iter()
        .enumerate()
        .map(|(k, r)| EvalResult {
            fitness: 1.0 + k as f64 / 3.0,
            brain_steps: r.clone().into(),
        })
        .collect();
    let nested: Vec<Nested> = rows
        .iter()
        .enumerate()
        .map(|(k, r)| Nested {
            fitness: 1.0 + k as f64 / 3.0,
            brain_steps: r.clone(),
        })
        .collect();
    let mut expected = RESULTS_MAGIC.to_vec();
    expected.extend(postcard::to_allocvec(&nested).unwrap());
    let bytes = encode_results(&results);
    assert_eq!(bytes, expected);
    assert_eq!(decode_results(3, &bytes).unwrap(), results);
}
