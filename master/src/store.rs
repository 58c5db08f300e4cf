//! SQLite persistence (the embedded default): experiments, runs, per-generation
//! summaries with their champions, each run's results log and its latest
//! snapshot.
//!
//! One file, WAL mode. A run's durable state is its latest snapshot (a full
//! checkpoint, written every few generations) plus the results of every
//! step since; evolution is deterministic given the results, so replaying
//! them rebuilds the run bit for bit. A step's results, its generation
//! summary and the run row are written in one transaction, and the steps of
//! several runs share one ([`Store::write_steps`], the group commit), so
//! after any crash the file holds each step whole or not at all. The schema
//! carries a version and migrates forward; a corrupt or foreign file is
//! refused with a clear error at open.

use std::path::Path;
use std::sync::{Arc, Mutex};

use rusqlite::{Connection, OptionalExtension, params};
use rustc_hash::FxHashMap;

use crate::experiment::RunPlan;
use crate::run::{GenerationRecord, GenerationStats, RunState, SpeciesSize};

/// The schema version this build writes: 2 added the results log, 6 the
/// snapshots' compression, 7 stores each champion genome once per run.
pub const SCHEMA_VERSION: i64 = 7;

/// The zstd level snapshots are compressed at. Measured on the paper grid's
/// snapshots (186-517 kB of checkpoint bytes each): level 1 shrinks them
/// 6.2-6.9x at 740-1,100 MB/s; levels 2 and 3 reach 6.6x and 6.3x on the
/// larger one, slower (690 and 470 MB/s); `--fast=3` is faster but left
/// SQLite more bytes and paid less (`docs/performance.md`, section 3,
/// thirteenth round).
pub const SNAPSHOT_ZSTD_LEVEL: i32 = 1;

/// The `checkpoints.compression` of a snapshot stored zstd-compressed (the
/// only kind this build writes; `''` is an uncompressed one, as every
/// snapshot before schema version 6 was).
const ZSTD: &str = "zstd";

/// What went wrong with the database.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite said no.
    #[error("database {path}: {source}")]
    Sqlite {
        path: String,
        source: rusqlite::Error,
    },
    /// The file is damaged.
    #[error("database {path} is damaged ({detail}); restore it from a backup (master backup)")]
    Corrupt { path: String, detail: String },
    /// Written by a newer build.
    #[error(
        "database {path} has schema version {found}, newer than this build's {expected}; use a newer master"
    )]
    TooNew {
        path: String,
        found: i64,
        expected: i64,
    },
    /// The file to read does not exist.
    #[error("database {path} does not exist")]
    Missing { path: String },
    /// A row that does not exist.
    #[error("{what} {id} does not exist")]
    NotFound { what: &'static str, id: u64 },
    /// Stored JSON that does not parse.
    #[error("stored {what} of run {run} does not parse: {detail}")]
    Data {
        what: &'static str,
        run: u64,
        detail: String,
    },
}

/// An experiment row.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentRow {
    /// Id.
    pub id: u64,
    /// Name.
    pub name: String,
    /// Seed.
    pub seed: u64,
    /// The submitted TOML.
    pub toml: String,
    /// Creation time, Unix ms.
    pub created_ms: i64,
    /// Whether it was cancelled.
    pub cancelled: bool,
    /// Runs in total.
    pub runs_total: u32,
    /// Runs done.
    pub runs_done: u32,
}

/// A run row.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    /// Id.
    pub id: u64,
    /// Experiment.
    pub experiment_id: u64,
    /// The plan it was created from.
    pub plan: RunPlan,
    /// State.
    pub state: RunState,
    /// Generations completed.
    pub generation: u32,
    /// Best champion fitness so far.
    pub best_fitness: f64,
    /// Evaluations done.
    pub evaluations: u64,
    /// Why it is paused.
    pub pause_reason: String,
    /// Code version that created it.
    pub code_version: String,
    /// Evaluation fingerprint it runs under.
    pub fingerprint: String,
    /// The latest generation's summary, if any, without its species sizes
    /// (empty here; [`Store::generations`] reads them): a listing shows
    /// none, and parsing them cost about 6,000 instructions per listed run.
    pub last: Option<GenerationStats>,
}

/// A stored champion: its generation, genome JSON and brain steps per robot.
pub type StoredChampion = (u32, String, Vec<Vec<u64>>);

/// The SQLite store. Safe to share between threads.
pub struct Store {
    conn: Mutex<Connection>,
    path: String,
    /// Each listed run's plan as parsed, with the text it was parsed from: a
    /// run's plan never changes once stored, and `master status` and the
    /// live page list every run several times a second (parsing the plans
    /// was about a third of a listing's cost). A row whose text differs
    /// from the cached one is parsed again, so the cache can never serve a
    /// stale plan.
    plans: Mutex<FxHashMap<u64, (String, RunPlan)>>,
    /// Fault injection for the crash tests (`MBH_FAULT_CHECKPOINT_DELAY_MS`):
    /// how long each step's transaction stays open before its commit, so
    /// that a test can SIGKILL the master in the middle of a write. Unset in
    /// normal use.
    fault_checkpoint_delay: Option<std::time::Duration>,
    /// The same, only for transactions that hold a snapshot
    /// (`MBH_FAULT_SNAPSHOT_DELAY_MS`).
    fault_snapshot_delay: Option<std::time::Duration>,
}

/// The environment variable of the step-write fault hook (tests only).
pub const FAULT_CHECKPOINT_DELAY_ENV: &str = "MBH_FAULT_CHECKPOINT_DELAY_MS";
/// The environment variable of the snapshot-write fault hook (tests only).
pub const FAULT_SNAPSHOT_DELAY_ENV: &str = "MBH_FAULT_SNAPSHOT_DELAY_MS";

/// One applied step of one run, ready to store: everything is already
/// serialised, so the single writer only runs SQL.
#[derive(Debug, Clone)]
pub struct StepWrite {
    /// The run.
    pub run_id: u64,
    /// The step whose results these are (0: the initial population).
    pub step: u32,
    /// The step's results ([`crate::run::encode_results`]).
    pub results: Vec<u8>,
    /// The generation this step completed (None for step 0).
    pub generation: Option<GenerationWrite>,
    /// A snapshot of the run after this step, when one is due.
    pub snapshot: Option<SnapshotWrite>,
    /// The run's state after the step.
    pub state: RunState,
    /// The run's evaluations, all steps.
    pub evaluations_total: u64,
    /// The worker names whose results the step applied, with how many each
    /// gave (empty when evaluated in process).
    pub contributors: Vec<(String, u32)>,
}

/// A completed generation's row.
#[derive(Debug, Clone)]
pub struct GenerationWrite {
    /// Its statistics.
    pub stats: GenerationStats,
    /// The champion's genome id.
    pub champion_id: u64,
    /// The champion's genome JSON (shared with the run's next rows while
    /// the champion stays the same genome).
    pub champion_json: Arc<str>,
    /// Whether the champion differs from the run's last stored one, so its
    /// JSON goes into `champions` (a staying champion's row is there
    /// already; schema version 7).
    pub champion_new: bool,
    /// The champion's brain steps per robot, JSON.
    pub brain_steps_json: String,
}

impl GenerationWrite {
    /// Serialises a generation record of a run whose last row's champion
    /// was `last` (its id and JSON; None for a run's first row here): a
    /// champion that is still that genome (ids are unique within a run,
    /// and a genome never changes) shares the JSON rather than being
    /// serialised again, as it was for about half of the generations of
    /// `scripts/master-cpu.sh` (`docs/performance.md` section 3, eleventh
    /// round).
    pub fn after(record: &GenerationRecord, last: Option<&(u64, Arc<str>)>) -> GenerationWrite {
        let (champion_json, champion_new) = match last {
            Some((id, json)) if *id == record.champion_id => (Arc::clone(json), false),
            _ => (record.champion.to_json().into(), true),
        };
        GenerationWrite {
            stats: record.stats.clone(),
            champion_id: record.champion_id,
            champion_json,
            champion_new,
            brain_steps_json: serde_json::to_string(&record.champion_result.brain_steps)
                .expect("brain steps serialise"),
        }
    }
}

/// A run's full state after a step ([`crate::run::Run::checkpoint_bytes`]),
/// compressed as it is stored.
#[derive(Debug, Clone)]
pub struct SnapshotWrite {
    /// Generations completed.
    pub generation: u32,
    /// Steps applied ([`crate::run::Run::step`]): the log resumes here.
    pub step: u32,
    /// The checkpoint bytes, zstd-compressed ([`SNAPSHOT_ZSTD_LEVEL`]).
    /// Compressed where the snapshot is made (after a step, on the run's
    /// own thread; at drain, in `Master::snapshot_idle`), never on the one
    /// SQLite writer, which then stores and logs a sixth of the bytes.
    pub compressed: Vec<u8>,
}

impl SnapshotWrite {
    /// A snapshot of `run` as it is now, its genomes' bytes taken from
    /// `wire` (the run's wire genomes for this generation) where it has
    /// them: each genome is encoded once, for the leases and the snapshot.
    pub fn with_wire(run: &crate::run::Run, wire: &crate::genomes::WireGenomes) -> SnapshotWrite {
        let data = run.checkpoint_bytes_with(|id| wire.bytes(id));
        SnapshotWrite {
            generation: run.generation(),
            step: run.step(),
            compressed: zstd::bulk::compress(&data, SNAPSHOT_ZSTD_LEVEL)
                .expect("zstd compresses any bytes in memory at a valid level"),
        }
    }
}

const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE experiments (
    id INTEGER PRIMARY KEY, name TEXT NOT NULL, seed INTEGER NOT NULL, toml TEXT NOT NULL,
    created_ms INTEGER NOT NULL, cancelled INTEGER NOT NULL DEFAULT 0);
CREATE TABLE runs (
    id INTEGER PRIMARY KEY, experiment_id INTEGER NOT NULL REFERENCES experiments(id),
    plan TEXT NOT NULL, domain TEXT NOT NULL, method TEXT NOT NULL, replicate INTEGER NOT NULL,
    state TEXT NOT NULL, generation INTEGER NOT NULL DEFAULT 0, best_fitness REAL NOT NULL DEFAULT 0,
    evaluations INTEGER NOT NULL DEFAULT 0, pause_reason TEXT NOT NULL DEFAULT '',
    code_version TEXT NOT NULL, fingerprint TEXT NOT NULL, created_ms INTEGER NOT NULL);
CREATE INDEX runs_by_experiment ON runs(experiment_id);
CREATE TABLE generations (
    run_id INTEGER NOT NULL REFERENCES runs(id), generation INTEGER NOT NULL,
    champion_fitness REAL NOT NULL, best_fitness REAL NOT NULL, mean_fitness REAL NOT NULL,
    species INTEGER NOT NULL, champion_modules INTEGER NOT NULL, champion_brains_used INTEGER NOT NULL,
    evaluations INTEGER NOT NULL, champion_id INTEGER NOT NULL, champion_genome TEXT NOT NULL,
    champion_brain_steps TEXT NOT NULL, PRIMARY KEY (run_id, generation));
CREATE TABLE checkpoints (run_id INTEGER PRIMARY KEY REFERENCES runs(id), generation INTEGER NOT NULL, data BLOB NOT NULL);
";

/// Schema version 2: each run's results since its snapshot.
const RESULTS_TABLE: &str = "
CREATE TABLE results (
    run_id INTEGER NOT NULL REFERENCES runs(id), step INTEGER NOT NULL, data BLOB NOT NULL,
    PRIMARY KEY (run_id, step)) WITHOUT ROWID;
";

/// Schema version 3: the champion CPPN's size and the species' sizes per
/// generation (`species_sizes` is JSON `[[id, size], ...]`, empty text for
/// rows stored before version 3).
/// The champion's size is in its stored genome JSON, so older rows gain it;
/// the species' sizes were not stored, so older rows keep none.
const GENERATION_DETAIL: &str = "
ALTER TABLE generations ADD COLUMN champion_neurons INTEGER NOT NULL DEFAULT 0;
ALTER TABLE generations ADD COLUMN champion_links INTEGER NOT NULL DEFAULT 0;
ALTER TABLE generations ADD COLUMN species_sizes TEXT NOT NULL DEFAULT '';
UPDATE generations SET
    champion_neurons = coalesce(json_array_length(champion_genome, '$.neurons'), 0),
    champion_links = coalesce(json_array_length(champion_genome, '$.links'), 0)
 WHERE json_valid(champion_genome);
";

/// Schema version 4: the worker names an audit quarantined (they get no
/// work until released, across restarts).
const QUARANTINE_TABLE: &str = "
CREATE TABLE quarantine (name TEXT PRIMARY KEY, reason TEXT NOT NULL, at_ms INTEGER NOT NULL);
";

/// Schema version 5: the worker names whose results each step applied
/// (`workers` is JSON `{"name": evaluations, ...}`), and a released
/// quarantine's release time (the row stays, so the generations its worker
/// touched before stay listed).
const CONTRIBUTIONS_TABLE: &str = "
CREATE TABLE contributions (
    run_id INTEGER NOT NULL REFERENCES runs(id), step INTEGER NOT NULL, workers TEXT NOT NULL,
    at_ms INTEGER NOT NULL, PRIMARY KEY (run_id, step)) WITHOUT ROWID;
ALTER TABLE quarantine ADD COLUMN released_ms INTEGER;
";

/// Schema version 6: how each snapshot's data is compressed (`'zstd'`,
/// [`SNAPSHOT_ZSTD_LEVEL`]; the snapshots stored before version 6 keep `''`,
/// uncompressed, and still load). A master older than version 6 refuses
/// the file rather than misread a compressed snapshot.
const SNAPSHOT_COMPRESSION: &str = "
ALTER TABLE checkpoints ADD COLUMN compression TEXT NOT NULL DEFAULT '';
";

/// Schema version 7: each run's champion genomes stored once, in
/// `champions` (a rowid table: a genome's JSON is kilobytes, too large for
/// a `WITHOUT ROWID` row), instead of in every generation row. A champion
/// stayed the same genome in a third to a half of the generations measured
/// (`docs/performance.md`, section 3, sixteenth round), and each of those
/// rows stored its JSON again. The rows, without the JSON, move to
/// `generation_rows`, a `WITHOUT ROWID` table now that they are small (one
/// B-tree keyed by run and generation, no separate primary-key index).
/// This makes the file smaller and the rows quicker to read, not the
/// writer cheaper: SQLite's WAL writes whole pages, and a step touches
/// about as many as before (the section named above). The view
/// `generations` joins the JSON back, with the columns in version 6's
/// order, so a query written for the old table reads the same values.
/// Older rows move over at open; their champions are deduplicated by
/// `(run_id, champion_id)` (ids are unique within a run and a genome never
/// changes). The view takes a version-6 writer's `INSERT` (the trigger
/// `generations_insert`), so a master of the older build still serving
/// the file when a newer tool (`master report --db`) migrates it goes on
/// storing its generations rather than failing its next write.
const CHAMPIONS_TABLE: &str = "
CREATE TABLE champions (
    run_id INTEGER NOT NULL REFERENCES runs(id), champion_id INTEGER NOT NULL, genome TEXT NOT NULL,
    PRIMARY KEY (run_id, champion_id));
INSERT OR IGNORE INTO champions (run_id, champion_id, genome)
    SELECT run_id, champion_id, champion_genome FROM generations ORDER BY run_id, generation;
CREATE TABLE generation_rows (
    run_id INTEGER NOT NULL REFERENCES runs(id), generation INTEGER NOT NULL,
    champion_fitness REAL NOT NULL, best_fitness REAL NOT NULL, mean_fitness REAL NOT NULL,
    species INTEGER NOT NULL, champion_modules INTEGER NOT NULL, champion_brains_used INTEGER NOT NULL,
    evaluations INTEGER NOT NULL, champion_id INTEGER NOT NULL, champion_brain_steps TEXT NOT NULL,
    champion_neurons INTEGER NOT NULL, champion_links INTEGER NOT NULL, species_sizes TEXT NOT NULL,
    PRIMARY KEY (run_id, generation)) WITHOUT ROWID;
INSERT INTO generation_rows SELECT run_id, generation, champion_fitness, best_fitness, mean_fitness,
    species, champion_modules, champion_brains_used, evaluations, champion_id, champion_brain_steps,
    champion_neurons, champion_links, species_sizes FROM generations;
DROP TABLE generations;
CREATE VIEW generations AS SELECT g.run_id, g.generation, g.champion_fitness, g.best_fitness,
    g.mean_fitness, g.species, g.champion_modules, g.champion_brains_used, g.evaluations,
    g.champion_id, c.genome AS champion_genome, g.champion_brain_steps, g.champion_neurons,
    g.champion_links, g.species_sizes
  FROM generation_rows g LEFT JOIN champions c ON c.run_id = g.run_id AND c.champion_id = g.champion_id;
CREATE TRIGGER generations_insert INSTEAD OF INSERT ON generations BEGIN
  INSERT OR IGNORE INTO champions (run_id, champion_id, genome)
    VALUES (NEW.run_id, NEW.champion_id, NEW.champion_genome);
  INSERT OR REPLACE INTO generation_rows (run_id, generation, champion_fitness, best_fitness,
      mean_fitness, species, champion_modules, champion_brains_used, evaluations, champion_id,
      champion_brain_steps, champion_neurons, champion_links, species_sizes)
    VALUES (NEW.run_id, NEW.generation, NEW.champion_fitness, NEW.best_fitness, NEW.mean_fitness,
      NEW.species, NEW.champion_modules, NEW.champion_brains_used, NEW.evaluations,
      NEW.champion_id, NEW.champion_brain_steps, coalesce(NEW.champion_neurons, 0),
      coalesce(NEW.champion_links, 0), coalesce(NEW.species_sizes, ''));
END;
";

/// Each schema version after the first with the SQL that makes it from the
/// one before, in order. A new database runs [`SCHEMA`] and then all of
/// them; an older one, those after its version, one transaction each. (A
/// version-1 checkpoint is the full state at its generation, so version 2's
/// empty log continues it; steps stored before version 5 have no
/// contributors, so a worker quarantined later lists none of them.)
const MIGRATIONS: [(i64, &str); 6] = [
    (2, RESULTS_TABLE),
    (3, GENERATION_DETAIL),
    (4, QUARANTINE_TABLE),
    (5, CONTRIBUTIONS_TABLE),
    (6, SNAPSHOT_COMPRESSION),
    (7, CHAMPIONS_TABLE),
];
const _: () = assert!(MIGRATIONS[MIGRATIONS.len() - 1].0 == SCHEMA_VERSION);

/// A quarantined worker's results in a run's applied generations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Suspect {
    /// The worker name.
    pub worker: String,
    /// Why it was quarantined.
    pub reason: String,
    /// When it was released (Unix ms), or None while it is quarantined.
    pub released_ms: Option<i64>,
    /// The stored generations (steps: 0 is the initial population) that
    /// applied its results, ascending.
    pub generations: Vec<u32>,
    /// How many of the applied evaluations it gave.
    pub evaluations: u64,
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

impl Store {
    /// Opens a database file that must already exist (for reading tools such
    /// as `master report`: a mistyped path is an error, not a new empty file).
    pub fn open_existing(path: &Path) -> Result<Store, StoreError> {
        if !path.is_file() {
            return Err(StoreError::Missing {
                path: path.display().to_string(),
            });
        }
        Store::open(path)
    }

    /// Opens (creating if absent) the database file, checks it and migrates it.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        let shown = path.display().to_string();
        let err = |source| StoreError::Sqlite {
            path: shown.clone(),
            source,
        };
        let conn = Connection::open(path).map_err(err)?;
        let corrupt = |e: rusqlite::Error| StoreError::Corrupt {
            path: shown.clone(),
            detail: e.to_string(),
        };
        conn.busy_timeout(std::time::Duration::from_secs(10))
            .map_err(err)?;
        let mode: String = conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
            .map_err(corrupt)?;
        let _ = mode;
        let check: String = conn
            .query_row("PRAGMA quick_check", [], |r| r.get(0))
            .map_err(corrupt)?;
        if check != "ok" {
            return Err(StoreError::Corrupt {
                path: shown,
                detail: check,
            });
        }
        conn.execute_batch("PRAGMA foreign_keys=ON; PRAGMA synchronous=NORMAL;")
            .map_err(err)?;
        let delay = |var| {
            std::env::var(var)
                .ok()
                .and_then(|v| v.parse().ok())
                .map(std::time::Duration::from_millis)
        };
        let store = Store {
            conn: Mutex::new(conn),
            path: shown,
            plans: Mutex::new(FxHashMap::default()),
            fault_checkpoint_delay: delay(FAULT_CHECKPOINT_DELAY_ENV),
            fault_snapshot_delay: delay(FAULT_SNAPSHOT_DELAY_ENV),
        };
        store.migrate()?;
        Ok(store)
    }

    fn err(&self) -> impl Fn(rusqlite::Error) -> StoreError + '_ {
        move |source| StoreError::Sqlite {
            path: self.path.clone(),
            source,
        }
    }

    fn migrate(&self) -> Result<(), StoreError> {
        let mut conn = self.conn.lock().expect("store lock");
        let tables: i64 = conn
            .query_row(
                "SELECT count(*) FROM sqlite_master WHERE type='table'",
                [],
                |r| r.get(0),
            )
            .map_err(self.err())?;
        if tables == 0 {
            conn.execute_batch(SCHEMA).map_err(self.err())?;
            for (_, sql) in MIGRATIONS {
                conn.execute_batch(sql).map_err(self.err())?;
            }
            conn.execute(
                "INSERT INTO meta (key, value) VALUES ('schema_version', ?1)",
                [SCHEMA_VERSION.to_string()],
            )
            .map_err(self.err())?;
            return Ok(());
        }
        let version: Option<String> = conn
            .query_row(
                "SELECT value FROM meta WHERE key='schema_version'",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| StoreError::Corrupt {
                path: self.path.clone(),
                detail: format!("not an mbhyperneat database ({e})"),
            })?;
        let found: i64 =
            version
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| StoreError::Corrupt {
                    path: self.path.clone(),
                    detail: "no schema version".into(),
                })?;
        if found > SCHEMA_VERSION {
            return Err(StoreError::TooNew {
                path: self.path.clone(),
                found,
                expected: SCHEMA_VERSION,
            });
        }
        for (version, sql) in MIGRATIONS.into_iter().filter(|&(v, _)| found < v) {
            // Said before it starts: version 7 rewrites every generation row
            // (about 4.5 s for 120,000 rows, measured), long enough for a
            // silent start to look hung.
            tracing::info!(path = %self.path, from = version - 1, to = version, "migrating the database's schema");
            let tx = conn.transaction().map_err(self.err())?;
            tx.execute_batch(sql).map_err(self.err())?;
            tx.execute(
                "UPDATE meta SET value = ?1 WHERE key = 'schema_version'",
                [version.to_string()],
            )
            .map_err(self.err())?;
            tx.commit().map_err(self.err())?;
        }
        Ok(())
    }

    /// Records a quarantined worker name (kept if it is quarantined already;
    /// a released one is quarantined again with the new reason).
    pub fn put_quarantine(&self, name: &str, reason: &str) -> Result<(), StoreError> {
        let conn = self.conn.lock().expect("store lock");
        conn.execute(
            "INSERT INTO quarantine (name, reason, at_ms) VALUES (?1, ?2, ?3)
             ON CONFLICT (name) DO UPDATE SET reason = excluded.reason, at_ms = excluded.at_ms,
                released_ms = NULL WHERE quarantine.released_ms IS NOT NULL",
            params![name, reason, now_ms()],
        )
        .map_err(self.err())?;
        Ok(())
    }

    /// Records a quarantined worker name's release. The row stays: the
    /// generations it touched before stay listed ([`Store::suspects`]).
    pub fn release_quarantine(&self, name: &str) -> Result<(), StoreError> {
        let conn = self.conn.lock().expect("store lock");
        conn.execute(
            "UPDATE quarantine SET released_ms = ?2 WHERE name = ?1 AND released_ms IS NULL",
            params![name, now_ms()],
        )
        .map_err(self.err())?;
        Ok(())
    }

    /// Whether any worker was ever quarantined (released or not).
    pub fn any_quarantine(&self) -> Result<bool, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        conn.prepare_cached("SELECT EXISTS (SELECT 1 FROM quarantine)")
            .and_then(|mut q| q.query_row([], |r| r.get(0)))
            .map_err(self.err())
    }

    /// The results of quarantined workers in a run's applied generations:
    /// for a worker quarantined now, every step that applied its results;
    /// for a released one, those stored before its release.
    pub fn suspects(&self, run: u64) -> Result<Vec<Suspect>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare_cached(
                "SELECT q.name, q.reason, q.released_ms, c.step, j.value
                 FROM contributions c, json_each(c.workers) j JOIN quarantine q ON q.name = j.key
                 WHERE c.run_id = ?1 AND (q.released_ms IS NULL OR c.at_ms <= q.released_ms)
                 ORDER BY q.name, c.step",
            )
            .map_err(self.err())?;
        let rows = stmt
            .query_map([run as i64], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, Option<i64>>(2)?,
                    r.get::<_, u32>(3)?,
                    r.get::<_, i64>(4)?,
                ))
            })
            .map_err(self.err())?;
        let mut out: Vec<Suspect> = Vec::new();
        for row in rows {
            let (worker, reason, released_ms, step, n) = row.map_err(self.err())?;
            match out.last_mut() {
                Some(s) if s.worker == worker => {
                    s.generations.push(step);
                    s.evaluations += n.max(0) as u64;
                }
                _ => out.push(Suspect {
                    worker,
                    reason,
                    released_ms,
                    generations: vec![step],
                    evaluations: n.max(0) as u64,
                }),
            }
        }
        Ok(out)
    }

    /// The quarantined worker names with their reasons, oldest first.
    pub fn quarantines(&self) -> Result<Vec<(String, String)>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare(
                "SELECT name, reason FROM quarantine WHERE released_ms IS NULL ORDER BY at_ms, name",
            )
            .map_err(self.err())?;
        stmt.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(self.err())?
            .collect::<Result<Vec<_>, _>>()
            .map_err(self.err())
    }

    /// Creates an experiment and its runs (state running) in one transaction.
    pub fn create_experiment(
        &self,
        name: &str,
        seed: u64,
        toml: &str,
        plans: &[RunPlan],
        code_version: &str,
        fingerprint: &str,
    ) -> Result<(u64, Vec<u64>), StoreError> {
        let mut conn = self.conn.lock().expect("store lock");
        let tx = conn.transaction().map_err(self.err())?;
        let now = now_ms();
        tx.execute(
            "INSERT INTO experiments (name, seed, toml, created_ms) VALUES (?1, ?2, ?3, ?4)",
            params![name, seed as i64, toml, now],
        )
        .map_err(self.err())?;
        let exp = tx.last_insert_rowid() as u64;
        let mut ids = Vec::with_capacity(plans.len());
        {
            let mut stmt = tx
                .prepare(
                    "INSERT INTO runs (experiment_id, plan, domain, method, replicate, state, code_version, fingerprint, created_ms)
                     VALUES (?1, ?2, ?3, ?4, ?5, 'running', ?6, ?7, ?8)",
                )
                .map_err(self.err())?;
            for p in plans {
                let plan = serde_json::to_string(p).expect("plans serialise");
                stmt.execute(params![
                    exp as i64,
                    plan,
                    p.domain.as_str(),
                    p.method.as_str(),
                    p.replicate,
                    code_version,
                    fingerprint,
                    now
                ])
                .map_err(self.err())?;
                ids.push(tx.last_insert_rowid() as u64);
            }
        }
        tx.commit().map_err(self.err())?;
        Ok((exp, ids))
    }

    /// Stores applied steps of one or more runs in one transaction (the
    /// group commit): for each, its results (or, when a snapshot is due,
    /// the snapshot, which makes the run's older results unnecessary), its
    /// generation row and the run row. All or nothing.
    pub fn write_steps(&self, steps: &[&StepWrite]) -> Result<(), StoreError> {
        let mut conn = self.conn.lock().expect("store lock");
        let tx = conn.transaction().map_err(self.err())?;
        let mut snapshots = false;
        for w in steps {
            let run = w.run_id as i64;
            if let Some(g) = &w.generation {
                let r = &g.stats;
                if g.champion_new {
                    tx.prepare_cached(
                        "INSERT OR IGNORE INTO champions (run_id, champion_id, genome) VALUES (?1, ?2, ?3)",
                    )
                    .and_then(|mut st| {
                        st.execute(params![run, g.champion_id as i64, &*g.champion_json])
                    })
                    .map_err(self.err())?;
                }
                tx.prepare_cached(
                    "INSERT OR REPLACE INTO generation_rows (run_id, generation, champion_fitness, best_fitness, mean_fitness,
                        species, champion_modules, champion_brains_used, evaluations, champion_id, champion_brain_steps,
                        champion_neurons, champion_links, species_sizes)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
                )
                .and_then(|mut st| {
                    st.execute(params![
                        run,
                        r.generation,
                        r.champion_fitness,
                        r.best_fitness,
                        r.mean_fitness,
                        r.species,
                        r.champion_modules,
                        r.champion_brains_used,
                        r.evaluations as i64,
                        g.champion_id as i64,
                        g.brain_steps_json,
                        r.champion_neurons,
                        r.champion_links,
                        species_sizes_text(&r.species_sizes),
                    ])
                })
                .map_err(self.err())?;
            }
            if !w.contributors.is_empty() {
                let by: serde_json::Map<String, serde_json::Value> = w
                    .contributors
                    .iter()
                    .map(|(n, k)| (n.clone(), (*k).into()))
                    .collect();
                tx.prepare_cached(
                    "INSERT OR REPLACE INTO contributions (run_id, step, workers, at_ms) VALUES (?1, ?2, ?3, ?4)",
                )
                .and_then(|mut st| {
                    st.execute(params![
                        run,
                        w.step,
                        serde_json::Value::Object(by).to_string(),
                        now_ms()
                    ])
                })
                .map_err(self.err())?;
            }
            match &w.snapshot {
                Some(snap) => {
                    snapshots = true;
                    put_snapshot(&tx, w.run_id, snap).map_err(self.err())?;
                }
                None => {
                    tx.prepare_cached(
                        "INSERT OR REPLACE INTO results (run_id, step, data) VALUES (?1, ?2, ?3)",
                    )
                    .and_then(|mut st| st.execute(params![run, w.step, w.results]))
                    .map_err(self.err())?;
                }
            }
            let generation = w.generation.as_ref().map(|g| &g.stats);
            tx.prepare_cached(
                "UPDATE runs SET generation = coalesce(?2, generation), best_fitness = coalesce(?3, best_fitness),
                    evaluations = ?4, state = ?5 WHERE id = ?1",
            )
            .and_then(|mut st| {
                st.execute(params![
                    run,
                    generation.map(|g| g.generation),
                    generation.map(|g| g.best_fitness),
                    w.evaluations_total as i64,
                    w.state.as_str()
                ])
            })
            .map_err(self.err())?;
        }
        let delay = if snapshots {
            self.fault_snapshot_delay.or(self.fault_checkpoint_delay)
        } else {
            self.fault_checkpoint_delay
        };
        if let Some(d) = delay {
            tracing::warn!(
                steps = steps.len(),
                snapshot = snapshots,
                "fault injection: {} transaction open for {} ms",
                if snapshots { "snapshot" } else { "checkpoint" },
                d.as_millis()
            );
            std::thread::sleep(d);
        }
        tx.commit().map_err(self.err())
    }

    /// Stores runs' snapshots (each deletes its run's older results) in one
    /// transaction.
    pub fn write_snapshots(&self, snapshots: &[(u64, SnapshotWrite)]) -> Result<(), StoreError> {
        let mut conn = self.conn.lock().expect("store lock");
        let tx = conn.transaction().map_err(self.err())?;
        for (run, snap) in snapshots {
            put_snapshot(&tx, *run, snap).map_err(self.err())?;
        }
        tx.commit().map_err(self.err())
    }

    /// A run's logged results from step `from` on, in step order.
    pub fn results_from(&self, run_id: u64, from: u32) -> Result<Vec<(u32, Vec<u8>)>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare_cached(
                "SELECT step, data FROM results WHERE run_id = ?1 AND step >= ?2 ORDER BY step",
            )
            .map_err(self.err())?;
        stmt.query_map(params![run_id as i64, from], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(self.err())?
            .collect::<Result<Vec<_>, _>>()
            .map_err(self.err())
    }

    /// Sets a run's state (and pause reason).
    pub fn set_state(&self, run_id: u64, state: RunState, reason: &str) -> Result<(), StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let n = conn
            .execute(
                "UPDATE runs SET state = ?2, pause_reason = ?3 WHERE id = ?1",
                params![run_id as i64, state.as_str(), reason],
            )
            .map_err(self.err())?;
        if n == 0 {
            return Err(StoreError::NotFound {
                what: "run",
                id: run_id,
            });
        }
        Ok(())
    }

    /// Marks an experiment cancelled.
    pub fn cancel_experiment(&self, id: u64) -> Result<(), StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let n = conn
            .execute(
                "UPDATE experiments SET cancelled = 1 WHERE id = ?1",
                [id as i64],
            )
            .map_err(self.err())?;
        if n == 0 {
            return Err(StoreError::NotFound {
                what: "experiment",
                id,
            });
        }
        Ok(())
    }

    /// The latest checkpoint of a run, decompressed
    /// ([`crate::run::Run::restore_bytes`] reads it).
    pub fn checkpoint(&self, run_id: u64) -> Result<Option<Vec<u8>>, StoreError> {
        let row: Option<(Vec<u8>, String)> = {
            let conn = self.conn.lock().expect("store lock");
            conn.query_row(
                "SELECT data, compression FROM checkpoints WHERE run_id = ?1",
                [run_id as i64],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(self.err())?
        };
        let corrupt = |detail: String| StoreError::Corrupt {
            path: self.path.clone(),
            detail: format!("run {run_id}'s snapshot {detail}"),
        };
        match row {
            None => Ok(None),
            Some((data, c)) if c.is_empty() => Ok(Some(data)),
            // Decompressed outside the store's lock: restarts load runs'
            // snapshots from several threads.
            Some((data, c)) if c == ZSTD => zstd::stream::decode_all(&data[..])
                .map(Some)
                .map_err(|e| corrupt(format!("does not decompress ({e})"))),
            Some((_, c)) => Err(corrupt(format!("has an unknown compression {c:?}"))),
        }
    }

    const RUN_COLUMNS: &'static str =
        "SELECT id, experiment_id, plan, state, generation, best_fitness, evaluations,
        pause_reason, code_version, fingerprint FROM runs";

    /// Reads the run rows of a query, parsing each plan, with the latest generation.
    fn query_runs(
        &self,
        conn: &Connection,
        filter: &str,
        arg: Option<i64>,
    ) -> Result<Vec<RunRow>, StoreError> {
        type Raw = (
            i64,
            i64,
            String,
            String,
            u32,
            f64,
            i64,
            String,
            String,
            String,
        );
        // Cached: `master status` and the live page list runs several times
        // a second, and parsing this statement was 2% of the master's CPU
        // under `scripts/master-cpu.sh` (the filter is one of a few fixed
        // strings, so the cache holds one statement each).
        let mut stmt = conn
            .prepare_cached(&format!("{} {filter} ORDER BY id", Self::RUN_COLUMNS))
            .map_err(self.err())?;
        let raw: Vec<Raw> = stmt
            .query_map([arg], |r| {
                Ok((
                    r.get(0)?,
                    r.get(1)?,
                    r.get(2)?,
                    r.get(3)?,
                    r.get(4)?,
                    r.get(5)?,
                    r.get(6)?,
                    r.get(7)?,
                    r.get(8)?,
                    r.get(9)?,
                ))
            })
            .map_err(self.err())?
            .collect::<Result<_, _>>()
            .map_err(self.err())?;
        raw.into_iter()
            .map(
                |(id, exp, plan, state, generation, best, evals, reason, code, fp)| {
                    let id = id as u64;
                    let plan = self.plan(id, plan)?;
                    Ok(RunRow {
                        id,
                        experiment_id: exp as u64,
                        plan,
                        state: state.parse().map_err(|e: crate::run::UnknownRunState| {
                            StoreError::Data {
                                what: "state",
                                run: id,
                                detail: e.to_string(),
                            }
                        })?,
                        generation,
                        best_fitness: best,
                        evaluations: evals as u64,
                        pause_reason: reason,
                        code_version: code,
                        fingerprint: fp,
                        last: Self::last_generation(conn, id).map_err(self.err())?,
                    })
                },
            )
            .collect()
    }

    /// Runs, optionally of one experiment, in id order, with their latest generation.
    pub fn runs(&self, experiment: Option<u64>) -> Result<Vec<RunRow>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        self.query_runs(
            &conn,
            "WHERE (?1 IS NULL OR experiment_id = ?1)",
            experiment.map(|e| e as i64),
        )
    }

    /// Run `id`'s plan from its stored `text`, parsed once per text.
    fn plan(&self, id: u64, text: String) -> Result<RunPlan, StoreError> {
        let mut plans = self.plans.lock().expect("plan cache lock");
        if let Some((cached, plan)) = plans.get(&id)
            && *cached == text
        {
            return Ok(plan.clone());
        }
        let plan: RunPlan = serde_json::from_str(&text).map_err(|e| StoreError::Data {
            what: "plan",
            run: id,
            detail: e.to_string(),
        })?;
        plans.insert(id, (text, plan.clone()));
        Ok(plan)
    }

    /// One run.
    pub fn run(&self, id: u64) -> Result<RunRow, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        self.query_runs(&conn, "WHERE id = ?1", Some(id as i64))?
            .pop()
            .ok_or(StoreError::NotFound { what: "run", id })
    }

    fn last_generation(conn: &Connection, run: u64) -> rusqlite::Result<Option<GenerationStats>> {
        // Cached: a status query asks this once per run (960 for the paper's
        // grid). The species sizes read as '' (see `RunRow::last`).
        const LAST: &str = "SELECT generation, champion_fitness, best_fitness, mean_fitness,
            species, champion_modules, champion_brains_used, evaluations, champion_neurons,
            champion_links, '' FROM generation_rows
            WHERE run_id = ?1 ORDER BY generation DESC LIMIT 1";
        conn.prepare_cached(LAST)?
            .query_row([run as i64], generation_row)
            .optional()
    }

    /// A run's generation summaries from `from` (inclusive), in order.
    pub fn generations(&self, run: u64, from: u32) -> Result<Vec<GenerationStats>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare(&format!(
                "{GENERATION_COLUMNS} WHERE run_id = ?1 AND generation >= ?2 ORDER BY generation"
            ))
            .map_err(self.err())?;
        stmt.query_map(params![run as i64, from], generation_row)
            .map_err(self.err())?
            .collect::<Result<Vec<_>, _>>()
            .map_err(self.err())
    }

    /// A run's champion fitness of every stored generation after `after`,
    /// `(generation, fitness)` in order: what the live page's curves need,
    /// read through the primary key without the rest of the rows (a row's
    /// champion genome makes reading whole rows slow).
    pub fn champion_fitness_after(
        &self,
        run: u64,
        after: u32,
    ) -> Result<Vec<(u32, f64)>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare_cached(
                "SELECT generation, champion_fitness FROM generation_rows
                 WHERE run_id = ?1 AND generation > ?2 ORDER BY generation",
            )
            .map_err(self.err())?;
        stmt.query_map(params![run as i64, after], |r| Ok((r.get(0)?, r.get(1)?)))
            .map_err(self.err())?
            .collect::<Result<Vec<_>, _>>()
            .map_err(self.err())
    }

    /// The champion genome JSON and brain steps of a generation (0 = the latest).
    pub fn champion(
        &self,
        run: u64,
        generation: u32,
    ) -> Result<Option<StoredChampion>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let sql = if generation == 0 {
            "SELECT generation, champion_genome, champion_brain_steps FROM generations WHERE run_id = ?1 AND ?2 = 0
             ORDER BY generation DESC LIMIT 1"
        } else {
            "SELECT generation, champion_genome, champion_brain_steps FROM generations WHERE run_id = ?1 AND generation = ?2"
        };
        let row: Option<(u32, String, String)> = conn
            .query_row(sql, params![run as i64, generation], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?))
            })
            .optional()
            .map_err(self.err())?;
        match row {
            None => Ok(None),
            Some((g, genome, steps)) => {
                let steps = serde_json::from_str(&steps).map_err(|e| StoreError::Data {
                    what: "brain steps",
                    run,
                    detail: e.to_string(),
                })?;
                Ok(Some((g, genome, steps)))
            }
        }
    }

    /// Experiments in id order, with run counts.
    pub fn experiments(&self) -> Result<Vec<ExperimentRow>, StoreError> {
        let conn = self.conn.lock().expect("store lock");
        let mut stmt = conn
            .prepare(
                "SELECT e.id, e.name, e.seed, e.toml, e.created_ms, e.cancelled,
                    (SELECT count(*) FROM runs r WHERE r.experiment_id = e.id),
                    (SELECT count(*) FROM runs r WHERE r.experiment_id = e.id AND r.state = 'done')
                 FROM experiments e ORDER BY e.id",
            )
            .map_err(self.err())?;
        stmt.query_map([], |r| {
            Ok(ExperimentRow {
                id: r.get::<_, i64>(0)? as u64,
                name: r.get(1)?,
                seed: r.get::<_, i64>(2)? as u64,
                toml: r.get(3)?,
                created_ms: r.get(4)?,
                cancelled: r.get::<_, i64>(5)? != 0,
                runs_total: r.get(6)?,
                runs_done: r.get(7)?,
            })
        })
        .map_err(self.err())?
        .collect::<Result<Vec<_>, _>>()
        .map_err(self.err())
    }

    /// Copies the database to `out` with SQLite's online backup (safe while serving).
    pub fn backup(db: &Path, out: &Path) -> Result<(), StoreError> {
        let shown = db.display().to_string();
        let err = |source| StoreError::Sqlite {
            path: shown.clone(),
            source,
        };
        if !db.exists() {
            return Err(StoreError::Sqlite {
                path: shown.clone(),
                source: rusqlite::Error::InvalidPath(db.to_path_buf()),
            });
        }
        let src = Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .map_err(err)?;
        let mut dst = Connection::open(out).map_err(|source| StoreError::Sqlite {
            path: out.display().to_string(),
            source,
        })?;
        let backup = rusqlite::backup::Backup::new(&src, &mut dst).map_err(err)?;
        backup
            .run_to_completion(256, std::time::Duration::from_millis(5), None)
            .map_err(err)
    }
}

/// Stores a run's snapshot and deletes the results it makes unnecessary
/// (the steps before it), inside the caller's transaction.
fn put_snapshot(
    tx: &rusqlite::Transaction<'_>,
    run: u64,
    snap: &SnapshotWrite,
) -> rusqlite::Result<()> {
    tx.prepare_cached(
        "INSERT OR REPLACE INTO checkpoints (run_id, generation, data, compression) VALUES (?1, ?2, ?3, ?4)",
    )?
    .execute(params![run as i64, snap.generation, snap.compressed, ZSTD])?;
    tx.prepare_cached("DELETE FROM results WHERE run_id = ?1 AND step < ?2")?
        .execute(params![run as i64, snap.step])?;
    Ok(())
}

const GENERATION_COLUMNS: &str = "SELECT generation, champion_fitness, best_fitness, mean_fitness,
    species, champion_modules, champion_brains_used, evaluations, champion_neurons, champion_links,
    species_sizes FROM generation_rows";

/// The stored form of a generation's species sizes: JSON `[[id, size], ...]`.
fn species_sizes_text(sizes: &[SpeciesSize]) -> String {
    let pairs: Vec<(u64, u32)> = sizes.iter().map(|s| (s.id, s.size)).collect();
    serde_json::to_string(&pairs).unwrap_or_default()
}

fn generation_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<GenerationStats> {
    let sizes: String = r.get(10)?;
    let species_sizes = if sizes.is_empty() {
        Vec::new()
    } else {
        serde_json::from_str::<Vec<(u64, u32)>>(&sizes)
            .map_err(|e| {
                rusqlite::Error::FromSqlConversionFailure(
                    10,
                    rusqlite::types::Type::Text,
                    Box::new(e),
                )
            })?
            .into_iter()
            .map(|(id, size)| SpeciesSize { id, size })
            .collect()
    };
    Ok(GenerationStats {
        generation: r.get(0)?,
        champion_fitness: r.get(1)?,
        best_fitness: r.get(2)?,
        mean_fitness: r.get(3)?,
        species: r.get(4)?,
        champion_modules: r.get(5)?,
        champion_brains_used: r.get(6)?,
        evaluations: r.get::<_, i64>(7)? as u64,
        champion_neurons: r.get(8)?,
        champion_links: r.get(9)?,
        species_sizes,
    })
}
