//! Audited evaluations with real processes: a worker that computes wrong
//! bits (the worker's `MBH_FAULT_FLIP_FITNESS` switch flips the last bit
//! of the fitness it sends; its Hello fingerprint stays right) is caught by
//! the audits, quarantined, and the run's history equals the undisturbed
//! standalone run's; one wrong in twenty is caught within the bound the
//! audit rate gives, and the generations it touched before are listed;
//! honest workers killed and restarted under a 10% audit rate are never
//! quarantined, and the history is unchanged.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::Duration;

use e2e::*;
use proto::v1;

fn experiment(dir: &TempDir, generations: u32, population: u32) -> PathBuf {
    let p = dir.join("audits.toml");
    std::fs::write(
        &p,
        format!(
            "name = \"audits\"\nseed = 31\ndomains = [\"dual_task\"]\nmethods = [\"2M\"]\nruns = 1\n\
             generations = {generations}\npopulation = {population}\n"
        ),
    )
    .unwrap();
    p
}

/// `master serve` at `audit_rate` with its metrics, `env` added to its
/// environment; it logs to `master.log`.
struct Served {
    master: Proc,
    port: u16,
    metrics: u16,
    db: PathBuf,
    url: String,
}

fn serve(dir: &TempDir, audit_rate: &str, env: &[(&str, &str)]) -> Served {
    let (port, metrics) = (free_port(), free_port());
    let db = dir.join("served.sqlite");
    let (listen, metrics_addr) = (format!("127.0.0.1:{port}"), format!("127.0.0.1:{metrics}"));
    let args = [
        "serve",
        "--listen",
        &listen,
        "--db",
        db.to_str().unwrap(),
        "--audit-rate",
        audit_rate,
        "--metrics",
        &metrics_addr,
    ];
    let master = Proc::start_env("master", &args, &dir.join("master.log"), env);
    wait_until(Duration::from_secs(30), "the master to listen", || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    Served {
        master,
        port,
        metrics,
        db,
        url: format!("http://127.0.0.1:{port}"),
    }
}

/// A served master with a liar (`MBH_FAULT_FLIP_FITNESS=flip_every`) and
/// two honest workers, `h1` and `h2`.
struct Cluster {
    served: Served,
    _workers: Vec<Proc>,
}

impl std::ops::Deref for Cluster {
    type Target = Served;
    fn deref(&self) -> &Served {
        &self.served
    }
}

impl Cluster {
    /// With `liar_first`, the liar connects first: the scheduler fills the
    /// first worker's pipeline first, so it evaluates most of the first
    /// generation. Otherwise it connects last.
    fn start(dir: &TempDir, audit_rate: &str, flip_every: &str, liar_first: bool) -> Cluster {
        let served = serve(dir, audit_rate, &[]);
        let (port, url) = (served.port, served.url.as_str());
        let liar = || {
            Proc::start_env(
                "worker",
                &["connect", url, "--slots", "1", "--name", "liar"],
                &dir.join("liar.log"),
                &[("MBH_FAULT_FLIP_FITNESS", flip_every)],
            )
        };
        let mut procs = Vec::new();
        if liar_first {
            procs.push(liar());
            wait_until(Duration::from_secs(30), "the liar", || workers(url) >= 1);
        }
        procs.extend(["h1", "h2"].iter().map(|n| start_worker(dir, port, n, &[])));
        wait_until(Duration::from_secs(30), "two honest workers", || {
            workers(url) >= procs.len()
        });
        if !liar_first {
            procs.push(liar());
        }
        wait_until(Duration::from_secs(30), "three workers", || {
            workers(url) >= 3
        });
        Cluster {
            served,
            _workers: procs,
        }
    }
}

impl Served {
    fn submit(&self, toml: &std::path::Path) {
        let o = run(
            "master",
            &["submit", toml.to_str().unwrap(), "--addr", &self.url],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }

    fn wait_done(&self) {
        wait_until(Duration::from_secs(300), "the run to finish", || {
            runs_done(&self.db) == (1, 1)
        });
    }

    /// The metrics once published after the run's last generation (they
    /// are published on the master's tick, twice a second: a run this short
    /// can end inside one tick, and CI once read a snapshot from between the
    /// quarantine and the first agreement).
    fn final_metrics(&self, generations: u32) -> String {
        let done = |t: &str| {
            metric_value(t, "mbh_generations_total").is_some_and(|v| v >= f64::from(generations))
        };
        wait_until(
            Duration::from_secs(10),
            "the finished run in the metrics",
            || done(&metrics_text(self.metrics)),
        );
        metrics_text(self.metrics)
    }

    /// GetRun of run 1, as a client sees it.
    fn run_status(&self) -> v1::RunStatus {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async {
            let mut c = v1::control_client::ControlClient::connect(self.url.clone())
                .await
                .unwrap();
            c.get_run(v1::GetRunRequest { run_id: 1 })
                .await
                .unwrap()
                .into_inner()
        })
    }

    fn status_text(&self) -> String {
        let o = run("master", &["status", "--addr", &self.url]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    }
}

/// Connected workers `master workers` lists.
fn workers(url: &str) -> usize {
    let o = run("master", &["workers", "--addr", url]);
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_digit()))
        .count()
}

/// The master log's quarantine line and the generation it names.
fn quarantine_line(dir: &TempDir) -> (String, u32) {
    let log = std::fs::read_to_string(dir.join("master.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("worker quarantined"))
        .unwrap_or_else(|| {
            panic!(
                "no quarantine in the log:\n{}",
                tail(&dir.join("master.log"), 30)
            )
        })
        .to_string();
    let generation = line
        .split("generation ")
        .nth(1)
        .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no generation in {line}"));
    (line, generation)
}

/// The value of `key=` in a log line of the worker's text format.
fn field(line: &str, key: &str) -> Option<u64> {
    let at = line.find(&format!(" {key}="))? + key.len() + 2;
    line[at..]
        .split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

/// What the liar's log says it sent: (generation, evaluations, flipped) per
/// result, from its fault switch's own record.
fn sent(dir: &TempDir) -> Vec<(u32, u64, u64)> {
    std::fs::read_to_string(dir.join("liar.log"))
        .unwrap()
        .lines()
        .filter(|l| l.contains("fault injection: result sent"))
        .map(|l| {
            let get = |k| field(l, k).unwrap_or_else(|| panic!("no {k} in {l}"));
            (get("generation") as u32, get("evaluations"), get("flipped"))
        })
        .collect()
}

#[test]
fn a_worker_that_flips_every_fitness_bit_is_caught_in_the_first_generation() {
    let dir = TempDir::new("audits-every");
    let toml = experiment(&dir, 12, 60);
    let reference = standalone_history(&dir, &toml, 2);
    let c = Cluster::start(&dir, "0.2", "1", true);
    c.submit(&toml);
    c.wait_done();
    assert_eq!(history(&c.db), reference, "only honest bits were applied");
    let text = c.final_metrics(12);
    assert_eq!(
        metric_value(&text, "mbh_quarantines_total"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(metric_value(&text, "mbh_quarantined_workers"), Some(1.0));
    assert!(metric_value(&text, "mbh_audits_disagreed_total").unwrap_or(0.0) >= 1.0);
    assert!(metric_value(&text, "mbh_audits_agreed_total").unwrap_or(0.0) >= 1.0);
    let (line, generation) = quarantine_line(&dir);
    assert!(line.contains("liar"), "{line}");
    assert_eq!(
        generation, 0,
        "caught in the first generation (the initial population): {line}"
    );
    // Caught before any generation was applied: nothing of it is listed.
    assert!(c.run_status().suspect.is_empty());
    assert!(!c.status_text().contains("suspect:"));

    // The quarantine survives a master restart.
    let db = c.db.clone();
    wait_until(Duration::from_secs(10), "the quarantine stored", || {
        count(&db, "SELECT count(*) FROM quarantine WHERE name = 'liar'") == 1
    });
    let Cluster {
        served: Served {
            master, port, url, ..
        },
        ..
    } = c;
    drop(master);
    let m = start_master(&dir, port, &db, &[], "master-2.log");
    // The operator sees it, and lets it back.
    let listed =
        String::from_utf8_lossy(&run("master", &["workers", "--addr", &url]).stdout).into_owned();
    assert!(listed.contains("quarantined: liar ("), "{listed}");
    let o = run("master", &["release", "liar", "--addr", &url]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run("master", &["release", "liar", "--addr", &url]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not quarantined"));
    let listed =
        String::from_utf8_lossy(&run("master", &["workers", "--addr", &url]).stdout).into_owned();
    assert!(!listed.contains("quarantined:"), "{listed}");
    // The release is stored: a restart does not quarantine it again.
    assert_eq!(
        count(
            &db,
            "SELECT count(*) FROM quarantine WHERE name = 'liar' AND released_ms IS NOT NULL"
        ),
        1
    );
    drop(m);
    let _m = start_master(&dir, port, &db, &[], "master-3.log");
    let listed =
        String::from_utf8_lossy(&run("master", &["workers", "--addr", &url]).stdout).into_owned();
    assert!(!listed.contains("quarantined:"), "{listed}");
}

#[test]
fn a_worker_wrong_once_in_twenty_is_caught_within_the_bound_and_its_generations_are_listed() {
    // The audit sample is a hash of (run, generation, genome index), apart
    // from which worker evaluates what: each wrong result escapes its
    // generation's audits with probability 1 - RATE, so n escape in a row
    // with probability (1 - RATE)^n. BOUND is the largest n with
    // (1 - RATE)^(n + 1) >= 1e-3: more wrong results than BOUND go
    // unaudited with probability under 0.1%.
    const RATE: f64 = 0.1;
    let bound = ((1e-3f64).ln() / (1.0 - RATE).ln()).floor() as u64;
    assert_eq!(bound, 65);
    // At the liar's share (a third of 100 genomes, one wrong in twenty:
    // about 1.7 wrong results per generation) that is about 40
    // generations; the run is long enough that it cannot end first.
    let generations = 100;
    let dir = TempDir::new("audits-some");
    let toml = experiment(&dir, generations, 100);
    let reference = standalone_history(&dir, &toml, 2);
    let c = Cluster::start(&dir, &RATE.to_string(), "20", false);
    c.submit(&toml);
    c.wait_done();
    let text = c.final_metrics(generations);
    assert_eq!(
        metric_value(&text, "mbh_quarantines_total"),
        Some(1.0),
        "{text}"
    );
    let (line, caught) = quarantine_line(&dir);
    assert!(line.contains("liar"), "{line}");
    let sent = sent(&dir);
    let before: Vec<&(u32, u64, u64)> = sent.iter().filter(|s| s.0 < caught).collect();
    let escaped: u64 = before.iter().map(|s| s.2).sum();
    eprintln!(
        "caught in generation {caught}, after {escaped} wrong results escaped (bound {bound}); \
         {} results sent before",
        before.len()
    );
    assert!(
        escaped <= bound,
        "{escaped} wrong results escaped the audits before generation {caught}"
    );
    // What GetRun lists: exactly the liar's generations before the one it
    // was caught in. Every generation it sent a wrong result to is there
    // (a wrong result that was not audited was applied: an audit answer
    // that is wrong is a disagreement, and catches it in that generation),
    // and nothing it did not send results to.
    let status = c.run_status();
    let listed: BTreeSet<u32> = match status.suspect.as_slice() {
        [] => BTreeSet::new(),
        [s] => {
            assert_eq!(s.worker, "liar");
            assert_eq!(s.released_unix_ms, 0);
            assert!(s.generations.windows(2).all(|w| w[0] < w[1]));
            let given: u64 = before.iter().map(|s| s.1).sum();
            assert!(
                s.evaluations > 0 && s.evaluations <= given,
                "{} listed of {given} sent",
                s.evaluations
            );
            s.generations.iter().copied().collect()
        }
        more => panic!("one liar, listed as {more:?}"),
    };
    let wrong: BTreeSet<u32> = before.iter().filter(|s| s.2 > 0).map(|s| s.0).collect();
    let touched: BTreeSet<u32> = before.iter().map(|s| s.0).collect();
    assert!(
        wrong.is_subset(&listed),
        "wrong in {wrong:?}, listed {listed:?}"
    );
    assert!(
        listed.is_subset(&touched),
        "listed {listed:?}, sent to {touched:?}"
    );
    assert!(listed.iter().all(|&g| g < caught));
    // `master status` says the same.
    let shown = c.status_text();
    eprintln!("{shown}");
    if listed.is_empty() {
        assert!(!shown.contains("suspect:"), "{shown}");
    } else {
        assert!(
            shown.contains("by quarantined worker liar in generations"),
            "{shown}"
        );
    }
    // Before the first applied wrong result the history is the undisturbed
    // run's (generation g's record depends on steps 0..=g).
    let first_wrong = wrong.iter().next().copied().unwrap_or(u32::MAX);
    let served = history(&c.db);
    assert_eq!(served.len(), reference.len());
    for (a, b) in served.iter().zip(&reference) {
        if a.3 < first_wrong {
            assert_eq!(a, b, "generation {} is before any wrong result", a.3);
        }
    }
    if wrong.is_empty() {
        assert_eq!(served, reference, "no wrong result applied");
    }
}

#[test]
fn honest_workers_killed_and_restarted_under_audits_are_never_quarantined() {
    let dir = TempDir::new("audits-honest");
    let toml = experiment(&dir, 300, 100);
    let reference = standalone_history(&dir, &toml, 2);
    let m = serve(&dir, "0.1", &[]);
    let (port, db) = (m.port, m.db.clone());
    let mut workers: Vec<Proc> = (0..3)
        .map(|i| start_worker(&dir, port, &format!("w{i}-0"), &[]))
        .collect();
    m.submit(&toml);
    // Kills at fixed intervals (a splitmix schedule would do as well: what
    // matters is that audits are in flight when a worker dies).
    let mut z: u64 = 19;
    for kill in 1..=8 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let pause = 200 + (z >> 33) % 600;
        std::thread::sleep(Duration::from_millis(pause));
        assert_ne!(
            runs_done(&db),
            (1, 1),
            "the run ended after {kill} kills: lengthen it"
        );
        let i = (z % 3) as usize;
        workers[i].kill();
        workers[i] = start_worker(&dir, port, &format!("w{i}-{kill}"), &[]);
    }
    m.wait_done();
    assert_eq!(
        history(&db),
        reference,
        "the history under audits and kills"
    );
    let text = m.final_metrics(300);
    assert_eq!(
        metric_value(&text, "mbh_quarantines_total"),
        Some(0.0),
        "{text}"
    );
    assert_eq!(
        metric_value(&text, "mbh_audits_disagreed_total"),
        Some(0.0),
        "{text}"
    );
    assert!(
        metric_value(&text, "mbh_audits_agreed_total").unwrap_or(0.0) > 100.0,
        "{text}"
    );
    assert_eq!(e2e::count(&db, "SELECT count(*) FROM quarantine"), 0);
}

#[test]
fn audit_answers_with_a_stale_or_forged_lease_are_ignored_as_stale() {
    // Two workers at rate 1: every genome one of them evaluates is audited
    // by the other, so the hand-written one ("forger") is sent audits. It
    // answers every lease three times with wrong bits (a lease it does not
    // hold, one never issued, its own with a wrong attempt), then rightly.
    let dir = TempDir::new("audits-forged");
    let toml = experiment(&dir, 4, 40);
    let reference = standalone_history(&dir, &toml, 2);
    let m = serve(&dir, "1", &[("RUST_LOG", "info,master::scheduler=debug")]);
    let (port, db) = (m.port, m.db.clone());
    let _h1 = start_worker(&dir, port, "h1", &[]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut w = rt
        .block_on(raw_session(
            port,
            hello(
                "forger",
                &common::fingerprint::fingerprint(),
                proto::PROTOCOL_VERSION,
            ),
            None,
        ))
        .unwrap();
    wait_until(Duration::from_secs(30), "two workers", || {
        workers(&m.url) >= 2
    });
    m.submit(&toml);
    let mut answered = 0u64;
    let mut own = BTreeSet::new();
    rt.block_on(async {
        while runs_done(&db) != (1, 1) {
            let m = match tokio::time::timeout(Duration::from_millis(200), w.rx.message()).await {
                Err(_) => continue,
                Ok(m) => m.expect("the session stays open"),
            };
            let Some(v1::MasterMessage {
                body: Some(v1::master_message::Body::Assign(a)),
            }) = m
            else {
                continue;
            };
            own.insert(a.lease_id);
            let right = evaluate_assign(&a);
            let mut wrong = right.clone();
            for g in &mut wrong.evaluations {
                let e = g.evaluation.as_mut().unwrap();
                e.fitness = f64::from_bits(e.fitness.to_bits() ^ 1);
            }
            // Someone else's lease (ids are issued in order; skip its own).
            let other = (1..)
                .map(|d| a.lease_id + d)
                .find(|id| !own.contains(id))
                .unwrap();
            let forged = [
                v1::Result {
                    lease_id: other,
                    ..wrong.clone()
                },
                v1::Result {
                    lease_id: a.lease_id + 1_000_000,
                    ..wrong.clone()
                },
                v1::Result {
                    attempt: a.attempt + 1,
                    ..wrong.clone()
                },
            ];
            for r in forged.into_iter().chain([right]) {
                w.tx.send(wm(v1::worker_message::Body::Result(r)))
                    .await
                    .unwrap();
            }
            own.remove(&a.lease_id);
            answered += 1;
        }
    });
    assert_eq!(history(&db), reference, "no forged bits applied");
    let text = m.final_metrics(4);
    let log = std::fs::read_to_string(dir.join("master.log")).unwrap();
    let to_forger = log
        .lines()
        .filter(|l| l.contains("audit leased") && l.contains("worker=forger"))
        .count();
    assert!(to_forger > 0, "the forger was sent audits");
    eprintln!("{answered} leases answered by the forger, {to_forger} of them audits");
    assert!(
        metric_value(&text, "mbh_stale_results_total") >= Some(3.0 * answered as f64),
        "{text}"
    );
    for (name, value) in [
        ("mbh_audits_disagreed_total", 0.0),
        ("mbh_quarantines_total", 0.0),
        ("mbh_invalid_results_total", 0.0),
    ] {
        assert_eq!(metric_value(&text, name), Some(value), "{name}: {text}");
    }
    assert_eq!(
        metric_value(&text, "mbh_audits_agreed_total"),
        metric_value(&text, "mbh_audits_sent_total")
    );
}

/// A worker's right answer to an Assign, computed in this process.
fn evaluate_assign(a: &v1::Assign) -> v1::Result {
    let domain = proto::domain_from_wire(a.domain, "domain").unwrap();
    let method = proto::method_from_wire(a.method, "method").unwrap();
    let profile = proto::profile_from_wire(a.profile, "profile").unwrap();
    let evaluations = a
        .genomes
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let g = proto::genome_from_wire(g, method, &common::genome::GenomeLimits::default())
                .unwrap();
            let e = common::evaluate::evaluate(&g, domain, method, profile, false).unwrap();
            v1::GenomeResult {
                index: i as u32,
                evaluation: Some(proto::evaluation_to_wire(&e)),
            }
        })
        .collect();
    v1::Result {
        lease_id: a.lease_id,
        attempt: a.attempt,
        evaluations,
        busy_micros: 1000,
    }
}
