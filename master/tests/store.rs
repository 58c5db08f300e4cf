//! The store's generation rows: what a run computes is what is read back
//! (species sizes and the champion's size included), a database of schema
//! version 2 gains the champion's size from its stored genomes, each
//! champion genome is stored once per run and a version-6 database's
//! champions move into that table with every row's JSON kept, and a
//! quarantined worker's results are traced to the steps that applied them,
//! and snapshots are stored compressed and read back bit for bit.

use common::ProfileKind;
use common::genome::{Genome, GenomeLimits};
use master::evolve::evaluate_pending;
use master::experiment::ExperimentSpec;
use master::genomes::WireGenomes;
use master::run::{GenerationStats, Run, RunState, encode_results};
use master::store::{GenerationWrite, SnapshotWrite, StepWrite, Store, StoreError, Suspect};

const SPEC: &str = r#"
name = "store"
seed = 3
domains = ["dual_task"]
methods = ["MMD"]
runs = 1
generations = 4
population = 40
"#;

/// Who evaluated step `step`'s genomes in [`evolve_into`]: "a" 10 of the
/// even steps' genomes and none of the odd ones', "b" the rest.
fn contributors(step: u32) -> Vec<(String, u32)> {
    if step.is_multiple_of(2) {
        vec![("a".into(), 10), ("b".into(), 30)]
    } else {
        vec![("b".into(), 40)]
    }
}

/// A new database in `dir` holding [`SPEC`]'s experiment: its path, the
/// store, the run's id and its plan.
fn store_with_run(
    dir: &std::path::Path,
) -> (std::path::PathBuf, Store, u64, master::experiment::RunPlan) {
    let path = dir.join("store.db");
    let store = Store::open(&path).unwrap();
    let plans = ExperimentSpec::parse(SPEC).unwrap().plan().unwrap();
    let (_, ids) = store
        .create_experiment("store", 3, SPEC, &plans, "test", "test")
        .unwrap();
    (path, store, ids[0], plans[0].clone())
}

/// Evolves the one run of [`SPEC`] for its generations, storing every
/// step; returns the database path (in `dir`) and the statistics and
/// champion JSON the run computed.
fn evolve_into(dir: &std::path::Path) -> (std::path::PathBuf, Vec<(GenerationStats, String)>) {
    evolve_generations(dir, 4)
}

/// [`evolve_into`] for `generations` generations. Rows are written as the
/// service writes them: each with the run's last stored champion, so a
/// champion that stays is not stored again.
fn evolve_generations(
    dir: &std::path::Path,
    generations: u32,
) -> (std::path::PathBuf, Vec<(GenerationStats, String)>) {
    let (path, store, id, plan) = store_with_run(dir);
    let mut run = Run::new(plan.domain, plan.method, plan.config.clone(), plan.seed).unwrap();
    let mut computed = Vec::new();
    let mut evaluations = 0;
    let mut last: Option<(u64, std::sync::Arc<str>)> = None;
    while run.generation() < generations {
        let step = run.step();
        let results = evaluate_pending(&run, ProfileKind::Corrected, 2);
        evaluations += results.len() as u64;
        let bytes = encode_results(&results);
        let record = run.next_generation(results).unwrap();
        let generation = record
            .as_ref()
            .map(|r| GenerationWrite::after(r, last.as_ref()));
        if let Some(r) = &record {
            computed.push((r.stats.clone(), r.champion.to_json()));
        }
        if let Some(g) = &generation {
            last = Some((g.champion_id, std::sync::Arc::clone(&g.champion_json)));
        }
        store
            .write_steps(&[&StepWrite {
                run_id: id,
                step,
                results: bytes,
                generation,
                snapshot: None,
                state: RunState::Running,
                evaluations_total: evaluations,
                contributors: contributors(step),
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
        back_to_version_6(&conn);
        conn.execute_batch(
            "ALTER TABLE generations DROP COLUMN champion_neurons;
             ALTER TABLE generations DROP COLUMN champion_links;
             ALTER TABLE generations DROP COLUMN species_sizes;
             DROP TABLE quarantine;
             DROP TABLE contributions;
             ALTER TABLE checkpoints DROP COLUMN compression;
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
    assert_eq!(
        schema_version(&conn),
        master::store::SCHEMA_VERSION.to_string()
    );
}

/// The columns of version 6's `generations` table, in its order: what the
/// version-7 view must show a query written for the table.
const VERSION_6_COLUMNS: [&str; 15] = [
    "run_id",
    "generation",
    "champion_fitness",
    "best_fitness",
    "mean_fitness",
    "species",
    "champion_modules",
    "champion_brains_used",
    "evaluations",
    "champion_id",
    "champion_genome",
    "champion_brain_steps",
    "champion_neurons",
    "champion_links",
    "species_sizes",
];

/// Turns a current database back into what a version-6 master left: one
/// `generations` table (a rowid table, as version 1 made it and version 3
/// extended it) whose rows each hold their champion's JSON, no
/// `champions` table.
fn back_to_version_6(conn: &rusqlite::Connection) {
    conn.execute_batch(
        "CREATE TABLE v6 (
            run_id INTEGER NOT NULL REFERENCES runs(id), generation INTEGER NOT NULL,
            champion_fitness REAL NOT NULL, best_fitness REAL NOT NULL, mean_fitness REAL NOT NULL,
            species INTEGER NOT NULL, champion_modules INTEGER NOT NULL, champion_brains_used INTEGER NOT NULL,
            evaluations INTEGER NOT NULL, champion_id INTEGER NOT NULL, champion_genome TEXT NOT NULL,
            champion_brain_steps TEXT NOT NULL, PRIMARY KEY (run_id, generation));
         ALTER TABLE v6 ADD COLUMN champion_neurons INTEGER NOT NULL DEFAULT 0;
         ALTER TABLE v6 ADD COLUMN champion_links INTEGER NOT NULL DEFAULT 0;
         ALTER TABLE v6 ADD COLUMN species_sizes TEXT NOT NULL DEFAULT '';
         INSERT INTO v6 SELECT * FROM generations;
         DROP VIEW generations;
         DROP TABLE generation_rows;
         DROP TABLE champions;
         ALTER TABLE v6 RENAME TO generations;
         UPDATE meta SET value = '6' WHERE key = 'schema_version';",
    )
    .unwrap();
}

/// The schema version a database file records.
fn schema_version(conn: &rusqlite::Connection) -> String {
    conn.query_row(
        "SELECT value FROM meta WHERE key='schema_version'",
        [],
        |r| r.get(0),
    )
    .unwrap()
}

/// Column names of a table or view.
fn columns(conn: &rusqlite::Connection, name: &str) -> Vec<String> {
    let mut st = conn
        .prepare(&format!("SELECT name FROM pragma_table_info('{name}')"))
        .unwrap();
    st.query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
}

/// How many different champion genomes a run computed.
fn distinct_champions(computed: &[(GenerationStats, String)]) -> usize {
    let jsons: std::collections::BTreeSet<&String> = computed.iter().map(|(_, j)| j).collect();
    jsons.len()
}

/// How many rows `champions` holds.
fn champion_rows(conn: &rusqlite::Connection) -> usize {
    conn.query_row("SELECT count(*) FROM champions", [], |r| r.get::<_, i64>(0))
        .unwrap() as usize
}

/// Each generation's champion read back (GetChampion's query and the
/// `generations` view) against what the run computed, and the number of
/// rows in `champions` against the distinct champions.
fn check_champions(path: &std::path::Path, computed: &[(GenerationStats, String)]) {
    let store = Store::open_existing(path).unwrap();
    let run = store.runs(None).unwrap()[0].id;
    for (stats, json) in computed {
        let (g, genome, _) = store.champion(run, stats.generation).unwrap().unwrap();
        assert_eq!(g, stats.generation);
        assert_eq!(&genome, json, "generation {g}'s champion");
    }
    let (g, genome, _) = store.champion(run, 0).unwrap().unwrap();
    let (stats, json) = computed.last().unwrap();
    assert_eq!(
        (g, &genome),
        (stats.generation, json),
        "the latest champion"
    );
    drop(store);
    let conn = rusqlite::Connection::open(path).unwrap();
    let viewed: Vec<String> = conn
        .prepare("SELECT champion_genome FROM generations ORDER BY generation")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let wanted: Vec<&String> = computed.iter().map(|(_, j)| j).collect();
    assert_eq!(viewed.iter().collect::<Vec<_>>(), wanted, "the view's JSON");
    assert_eq!(
        champion_rows(&conn),
        distinct_champions(computed),
        "one row per champion"
    );
    assert_eq!(columns(&conn, "generations"), VERSION_6_COLUMNS);
}

/// Over 12 generations in which the champion both stays and changes, each
/// champion genome is stored once, and every generation reads back its own.
#[test]
fn each_champion_is_stored_once_and_every_generation_reads_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let (path, computed) = evolve_generations(dir.path(), 12);
    let distinct = distinct_champions(&computed);
    assert!(
        distinct > 1 && distinct < computed.len(),
        "{distinct} champions over {} generations: the champion should both stay and change",
        computed.len()
    );
    check_champions(&path, &computed);
}

/// A version-6 database (every row with its champion's JSON) opens as
/// version 7 with each champion stored once and every row's JSON kept.
#[test]
fn a_version_6_database_moves_its_champions_into_one_row_each() {
    let dir = tempfile::tempdir().unwrap();
    let (path, computed) = evolve_generations(dir.path(), 12);
    {
        let conn = rusqlite::Connection::open(&path).unwrap();
        back_to_version_6(&conn);
        assert_eq!(
            columns(&conn, "generations")
                .iter()
                .filter(|c| *c == "champion_genome")
                .count(),
            1
        );
        let rows: i64 = conn
            .query_row(
                "SELECT count(*) FROM generations WHERE length(champion_genome) > 0",
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(
            rows as usize,
            computed.len(),
            "every version-6 row has its JSON"
        );
    }
    drop(Store::open(&path).unwrap());
    let conn = rusqlite::Connection::open(&path).unwrap();
    assert_eq!(schema_version(&conn), "7");
    assert!(
        !columns(&conn, "generation_rows").contains(&"champion_genome".to_string()),
        "the rows no longer hold the JSON"
    );
    drop(conn);
    check_champions(&path, &computed);
}

/// A master of the version-6 build still serving a file that a newer tool
/// migrated goes on storing its generations: its `INSERT` into
/// `generations` (its exact statement) lands in the version-7 tables.
#[test]
fn a_version_6_masters_insert_is_stored_after_the_migration() {
    let dir = tempfile::tempdir().unwrap();
    let (path, computed) = evolve_generations(dir.path(), 3);
    back_to_version_6(&rusqlite::Connection::open(&path).unwrap());
    drop(Store::open(&path).unwrap());
    let conn = rusqlite::Connection::open(&path).unwrap();
    assert_eq!(schema_version(&conn), "7");
    let run: i64 = conn
        .query_row("SELECT id FROM runs", [], |r| r.get(0))
        .unwrap();
    let (champion_id, json): (i64, String) = conn
        .query_row(
            "SELECT champion_id, champion_genome FROM generations WHERE generation = 3",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!(json, computed[2].1);
    // Generation 4 keeps generation 3's champion; generation 5 has a new
    // one (any text: the store does not parse it here).
    for (generation, id, genome) in [
        (4, champion_id, json.as_str()),
        (5, 999_999, "{\"new\": 1}"),
    ] {
        conn.execute(
            "INSERT OR REPLACE INTO generations (run_id, generation, champion_fitness, best_fitness, mean_fitness,
                species, champion_modules, champion_brains_used, evaluations, champion_id, champion_genome, champion_brain_steps,
                champion_neurons, champion_links, species_sizes)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
            rusqlite::params![run, generation, 1.5, 2.5, 0.5, 3, 2, 2, 40, id, genome, "[[1,2]]", 7, 9, "[[1,40]]"],
        )
        .unwrap();
    }
    assert_eq!(
        champion_rows(&conn),
        distinct_champions(&computed) + 1,
        "one new champion row"
    );
    drop(conn);
    let store = Store::open_existing(&path).unwrap();
    let run = run as u64;
    assert_eq!(store.champion(run, 4).unwrap().unwrap().1, json);
    let (g, genome, steps) = store.champion(run, 0).unwrap().unwrap();
    assert_eq!(
        (g, genome.as_str(), steps),
        (5, "{\"new\": 1}", vec![vec![1, 2]])
    );
    let stored = store.generations(run, 4).unwrap();
    assert_eq!(stored.len(), 2);
    assert_eq!(
        (
            stored[1].generation,
            stored[1].champion_neurons,
            stored[1].champion_links,
            stored[1].species_sizes.len()
        ),
        (5, 7, 9, 1)
    );
}

#[test]
fn a_quarantined_workers_steps_are_listed_and_stay_listed_after_its_release() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = evolve_into(dir.path());
    let store = Store::open_existing(&path).unwrap();
    let run = store.runs(None).unwrap()[0].id;
    assert!(!store.any_quarantine().unwrap());
    assert!(store.suspects(run).unwrap().is_empty(), "no quarantine");
    store.put_quarantine("a", "wrong bits").unwrap();
    assert!(store.any_quarantine().unwrap());
    // Steps 0..=4 were written (generations 1..=4 and the initial
    // population); "a" gave 10 results to each even one.
    let listed = |released_ms: Option<i64>| Suspect {
        worker: "a".into(),
        reason: "wrong bits".into(),
        released_ms,
        generations: vec![0, 2, 4],
        evaluations: 30,
    };
    assert_eq!(store.suspects(run).unwrap(), [listed(None)]);
    assert_eq!(
        store.quarantines().unwrap(),
        [("a".to_string(), "wrong bits".to_string())]
    );
    // Quarantining it again keeps the first reason.
    store.put_quarantine("a", "again").unwrap();
    assert_eq!(store.suspects(run).unwrap(), [listed(None)]);

    store.release_quarantine("a").unwrap();
    assert!(store.quarantines().unwrap().is_empty(), "released");
    let after = store.suspects(run).unwrap();
    assert_eq!(after.len(), 1);
    let released = after[0].released_ms.expect("a release time");
    assert_eq!(after, [listed(Some(released))], "still listed");

    // A step stored after the release is not suspect...
    std::thread::sleep(std::time::Duration::from_millis(5));
    store
        .write_steps(&[&StepWrite {
            run_id: run,
            step: 6,
            results: Vec::new(),
            generation: None,
            snapshot: None,
            state: RunState::Running,
            evaluations_total: 0,
            contributors: contributors(6),
        }])
        .unwrap();
    assert_eq!(store.suspects(run).unwrap(), [listed(Some(released))]);
    // ...until the worker is quarantined again: then all of its steps are.
    store.put_quarantine("a", "wrong again").unwrap();
    let again = store.suspects(run).unwrap();
    assert_eq!(again.len(), 1);
    assert_eq!(
        (again[0].reason.as_str(), again[0].released_ms),
        ("wrong again", None)
    );
    assert_eq!(again[0].generations, [0, 2, 4, 6]);
    assert_eq!(again[0].evaluations, 40);
}

/// The store parses each run's plan once and serves it from memory after,
/// but a row whose plan text changed (another process, a hand edit) is read
/// again: never a stale plan, and a damaged one is still refused. A listed
/// run's latest summary is its last generation row without species sizes.
#[test]
fn a_listed_runs_plan_is_parsed_again_when_its_text_changes() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = evolve_into(dir.path());
    let store = Store::open_existing(&path).unwrap();
    let first = store.runs(None).unwrap();
    assert_eq!(store.runs(None).unwrap(), first, "a second listing");
    // The listing's latest summary is the last stored row, less its species sizes.
    let mut last = store.generations(first[0].id, 0).unwrap().pop().unwrap();
    assert!(!last.species_sizes.is_empty());
    last.species_sizes.clear();
    assert_eq!(first[0].last.as_ref(), Some(&last));
    assert_eq!(store.run(first[0].id).unwrap(), first[0]);
    let mut plan = first[0].plan.clone();
    plan.generations += 7;
    let conn = rusqlite::Connection::open(&path).unwrap();
    conn.execute(
        "UPDATE runs SET plan = ?1 WHERE id = ?2",
        rusqlite::params![serde_json::to_string(&plan).unwrap(), first[0].id as i64],
    )
    .unwrap();
    let again = store.runs(None).unwrap();
    assert_eq!(again[0].plan, plan, "the changed plan, not the cached one");
    assert_eq!(store.run(first[0].id).unwrap().plan, plan);
    conn.execute(
        "UPDATE runs SET plan = '{\"domain\":' WHERE id = ?1",
        [first[0].id as i64],
    )
    .unwrap();
    let err = store.runs(None).unwrap_err().to_string();
    assert!(err.contains("plan"), "{err}");
}

/// A generation row shares its run's last champion JSON exactly when the
/// champion is still that genome, and the text is always the champion's
/// own: over generations where the champion both stays and changes.
#[test]
fn a_champion_that_stays_shares_its_json_and_a_new_one_is_serialised() {
    let plans = ExperimentSpec::parse(SPEC).unwrap().plan().unwrap();
    let plan = &plans[0];
    let mut run = Run::new(plan.domain, plan.method, plan.config.clone(), plan.seed).unwrap();
    let mut last: Option<(u64, std::sync::Arc<str>)> = None;
    let (mut shared, mut fresh) = (0, 0);
    while run.generation() < 16 {
        let results = evaluate_pending(&run, ProfileKind::Corrected, 2);
        let Some(record) = run.next_generation(results).unwrap() else {
            continue;
        };
        let row = GenerationWrite::after(&record, last.as_ref());
        assert_eq!(&*row.champion_json, record.champion.to_json());
        assert_eq!(row.champion_id, record.champion_id);
        match &last {
            Some((id, json)) if *id == record.champion_id => {
                assert!(std::sync::Arc::ptr_eq(json, &row.champion_json));
                shared += 1;
            }
            _ => fresh += 1,
        }
        last = Some((row.champion_id, row.champion_json));
    }
    assert!(
        shared > 0 && fresh > 1,
        "{shared} shared, {fresh} serialised"
    );
}

#[test]
fn snapshots_are_stored_compressed_and_read_back_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (path, store, id, plan) = store_with_run(dir.path());
    let mut run = Run::new(plan.domain, plan.method, plan.config.clone(), plan.seed).unwrap();
    while run.generation() < 3 {
        let results = evaluate_pending(&run, ProfileKind::Corrected, 2);
        run.next_generation(results).unwrap();
    }
    // As the service stores one: from the run's wire genomes.
    let snapshot = SnapshotWrite::with_wire(&run, &WireGenomes::of(&run));
    store.write_snapshots(&[(id, snapshot)]).unwrap();
    let whole = run.checkpoint_bytes();
    let loaded = store.checkpoint(id).unwrap().unwrap();
    assert!(
        loaded == whole,
        "the snapshot reads back as the run's checkpoint"
    );
    let restored = Run::restore_bytes(&loaded).unwrap();
    assert!(restored.checkpoint_bytes() == whole);

    let conn = rusqlite::Connection::open(&path).unwrap();
    let (data, compression): (Vec<u8>, String) = conn
        .query_row(
            "SELECT data, compression FROM checkpoints WHERE run_id = ?1",
            [id as i64],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .unwrap();
    assert_eq!(compression, "zstd");
    assert!(
        data.len() * 3 < whole.len(),
        "stored {} bytes for a checkpoint of {}",
        data.len(),
        whole.len()
    );
    let set = |data: &[u8], compression: &str| {
        conn.execute(
            "UPDATE checkpoints SET data = ?1, compression = ?2 WHERE run_id = ?3",
            rusqlite::params![data, compression, id as i64],
        )
        .unwrap();
    };
    // A snapshot stored uncompressed (before schema version 6) still loads.
    set(&whole, "");
    assert!(store.checkpoint(id).unwrap().unwrap() == whole);
    // A damaged or unknown one is refused as damage, naming the run.
    for (bytes, compression, says) in [
        (&data[..data.len() / 2], "zstd", "does not decompress"),
        (&data[..], "lz4", "has an unknown compression \"lz4\""),
    ] {
        set(bytes, compression);
        let e = store.checkpoint(id).unwrap_err();
        assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
        let text = e.to_string();
        assert!(
            text.contains(&format!("run {id}'s snapshot {says}")),
            "{text}"
        );
    }
    // What a version-5 master left: no compression column, the snapshot
    // as it is. The migration keeps it loadable.
    set(&whole, "");
    back_to_version_6(&conn);
    conn.execute_batch(
        "ALTER TABLE checkpoints DROP COLUMN compression;
         UPDATE meta SET value = '5' WHERE key = 'schema_version';",
    )
    .unwrap();
    drop((conn, store));
    let store = Store::open(&path).unwrap();
    assert!(store.checkpoint(id).unwrap().unwrap() == whole);
}
