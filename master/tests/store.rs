//! The store's generation rows: what a run computes is what is read back
//! (species sizes and the champion's size included), and a database of
//! schema version 2 gains the champion's size from its stored genomes.

use common::ProfileKind;
use common::genome::{Genome, GenomeLimits};
use master::evolve::evaluate_pending;
use master::experiment::ExperimentSpec;
use master::run::{GenerationStats, Run, RunState, encode_results};
use master::store::{GenerationWrite, StepWrite, Store};

const SPEC: &str = r#"
name = "store"
seed = 3
domains = ["dual_task"]
methods = ["MMD"]
runs = 1
generations = 4
population = 40
"#;

/// Evolves the one run of [`SPEC`] for its generations, storing every
/// step; returns the database path (in `dir`) and the statistics and
/// champion JSON the run computed.
fn evolve_into(dir: &std::path::Path) -> (std::path::PathBuf, Vec<(GenerationStats, String)>) {
    let path = dir.join("store.db");
    let store = Store::open(&path).unwrap();
    let plans = ExperimentSpec::parse(SPEC).unwrap().plan().unwrap();
    let (_, ids) = store
        .create_experiment("store", 3, SPEC, &plans, "test", "test")
        .unwrap();
    let plan = &plans[0];
    let mut run = Run::new(plan.domain, plan.method, plan.config.clone(), plan.seed).unwrap();
    let mut computed = Vec::new();
    let mut evaluations = 0;
    while run.generation() < plan.generations {
        let step = run.step();
        let results = evaluate_pending(&run, ProfileKind::Corrected, 2);
        evaluations += results.len() as u64;
        let bytes = encode_results(&results);
        let record = run.next_generation(results).unwrap();
        let generation = record.as_ref().map(GenerationWrite::of);
        if let Some(r) = &record {
            computed.push((r.stats.clone(), r.champion.to_json()));
        }
        store
            .write_steps(&[&StepWrite {
                run_id: ids[0],
                step,
                results: bytes,
                generation,
                snapshot: None,
                state: RunState::Running,
                evaluations_total: evaluations,
            }])
            .unwrap();
    }
    (path, computed)
}

#[test]
fn generation_rows_keep_the_species_and_the_champions_size() {
    let dir = tempfile::tempdir().unwrap();
    let (path, computed) = evolve_into(dir.path());
    let store = Store::open_existing(&path).unwrap();
    let run = store.runs(None).unwrap()[0].id;
    let stored = store.generations(run, 1).unwrap();
    assert_eq!(stored.len(), computed.len());
    for (s, (c, json)) in stored.iter().zip(&computed) {
        assert_eq!(s, c);
        let total: u32 = s.species_sizes.iter().map(|x| x.size).sum();
        assert_eq!(
            total, 40,
            "generation {}: species sum to the population",
            s.generation
        );
        assert_eq!(s.species_sizes.len() as u32, s.species);
        assert!(s.species_sizes.windows(2).all(|w| w[0].id < w[1].id));
        let g = Genome::from_json(json, &GenomeLimits::default()).unwrap();
        assert_eq!(s.champion_neurons as usize, g.neurons().len());
        assert_eq!(s.champion_links as usize, g.links().len());
    }
}

#[test]
fn a_version_2_database_gains_the_champions_size_and_no_species_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let (path, computed) = evolve_into(dir.path());
    {
        // What a version-2 master left: no detail columns, no quarantine table.
        let conn = rusqlite::Connection::open(&path).unwrap();
        conn.execute_batch(
            "ALTER TABLE generations DROP COLUMN champion_neurons;
             ALTER TABLE generations DROP COLUMN champion_links;
             ALTER TABLE generations DROP COLUMN species_sizes;
             DROP TABLE quarantine;
             UPDATE meta SET value = '2' WHERE key = 'schema_version';",
        )
        .unwrap();
    }
    let store = Store::open(&path).unwrap();
    let run = store.runs(None).unwrap()[0].id;
    let stored = store.generations(run, 1).unwrap();
    assert_eq!(stored.len(), computed.len());
    for (s, (c, _)) in stored.iter().zip(&computed) {
        assert!(s.species_sizes.is_empty());
        assert_eq!(
            (
                s.champion_neurons,
                s.champion_links,
                s.species,
                s.champion_fitness
            ),
            (
                c.champion_neurons,
                c.champion_links,
                c.species,
                c.champion_fitness
            )
        );
    }
    drop(store);
    let conn = rusqlite::Connection::open(&path).unwrap();
    let version: String = conn
        .query_row(
            "SELECT value FROM meta WHERE key='schema_version'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(version, master::store::SCHEMA_VERSION.to_string());
}
