//! Audited evaluations with real processes: a worker that computes wrong
//! bits (the worker's `MBH_FAULT_FLIP_FITNESS` switch flips the last bit
//! of the fitness it sends; its Hello fingerprint stays right) is caught by
//! the audits, quarantined, and the run's history equals the undisturbed
//! standalone run's; honest workers killed and restarted under a 10% audit
//! rate are never quarantined, and the history is unchanged.

use std::path::PathBuf;
use std::time::Duration;

use e2e::*;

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

#[test]
fn a_worker_that_flips_every_fitness_bit_is_caught_in_the_first_generation() {
    let dir = TempDir::new("audits-every");
    let toml = experiment(&dir, 12, 60);
    let reference = standalone_history(&dir, &toml, 2);
    let (port, metrics) = (free_port(), free_port());
    let db = dir.join("served.sqlite");
    let metrics_addr = format!("127.0.0.1:{metrics}");
    let _m = start_master(
        &dir,
        port,
        &db,
        &["--audit-rate", "0.2", "--metrics", &metrics_addr],
        "master.log",
    );
    let url = format!("http://127.0.0.1:{port}");
    let _liar = Proc::start_env(
        "worker",
        &["connect", &url, "--slots", "1", "--name", "liar"],
        &dir.join("liar.log"),
        &[("MBH_FAULT_FLIP_FITNESS", "1")],
    );
    let at = url.as_str();
    let workers = |n: usize| {
        move || {
            let o = run("master", &["workers", "--addr", at]);
            String::from_utf8_lossy(&o.stdout).lines().count() > n
        }
    };
    // The liar first: the scheduler fills the first worker's pipeline first,
    // so it evaluates most of the first generation.
    wait_until(Duration::from_secs(30), "the liar", workers(1));
    let _honest: Vec<Proc> = ["h1", "h2"]
        .iter()
        .map(|n| start_worker(&dir, port, n, &[]))
        .collect();
    wait_until(Duration::from_secs(30), "three workers", workers(3));
    let o = run(
        "master",
        &["submit", toml.to_str().unwrap(), "--addr", &url],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    wait_until(Duration::from_secs(300), "the run to finish", || {
        runs_done(&db) == (1, 1)
    });
    assert_eq!(history(&db), reference, "only honest bits were applied");
    // The metrics are published on the master's tick, twice a second: a
    // run this short can end inside one tick (CI once read a snapshot from
    // between the quarantine and the first agreement), so wait for a
    // snapshot taken after the run's last generation.
    let finished = |t: &str| metric_value(t, "mbh_generations_total").is_some_and(|v| v >= 12.0);
    wait_until(
        Duration::from_secs(10),
        "the finished run in the metrics",
        || finished(&metrics_text(metrics)),
    );
    let text = metrics_text(metrics);
    assert_eq!(
        metric_value(&text, "mbh_quarantines_total"),
        Some(1.0),
        "{text}"
    );
    assert_eq!(metric_value(&text, "mbh_quarantined_workers"), Some(1.0));
    assert!(metric_value(&text, "mbh_audits_disagreed_total").unwrap_or(0.0) >= 1.0);
    assert!(metric_value(&text, "mbh_audits_agreed_total").unwrap_or(0.0) >= 1.0);
    let log = std::fs::read_to_string(dir.join("master.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("worker quarantined"))
        .unwrap_or_else(|| {
            panic!(
                "no quarantine in the log:\n{}",
                tail(&dir.join("master.log"), 30)
            )
        });
    assert!(line.contains("liar"), "{line}");
    assert!(
        line.contains("generation 1,"),
        "caught in the first generation: {line}"
    );

    // The quarantine survives a master restart.
    wait_until(Duration::from_secs(10), "the quarantine stored", || {
        e2e::count(&db, "SELECT count(*) FROM quarantine WHERE name = 'liar'") == 1
    });
    drop(_m);
    let _m = start_master(&dir, port, &db, &[], "master-2.log");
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
}

#[test]
fn honest_workers_killed_and_restarted_under_audits_are_never_quarantined() {
    let dir = TempDir::new("audits-honest");
    let toml = experiment(&dir, 300, 100);
    let reference = standalone_history(&dir, &toml, 2);
    let (port, metrics) = (free_port(), free_port());
    let db = dir.join("served.sqlite");
    let metrics_addr = format!("127.0.0.1:{metrics}");
    let _m = start_master(
        &dir,
        port,
        &db,
        &["--audit-rate", "0.1", "--metrics", &metrics_addr],
        "master.log",
    );
    let mut workers: Vec<Proc> = (0..3)
        .map(|i| start_worker(&dir, port, &format!("w{i}-0"), &[]))
        .collect();
    let url = format!("http://127.0.0.1:{port}");
    let o = run(
        "master",
        &["submit", toml.to_str().unwrap(), "--addr", &url],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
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
    wait_until(Duration::from_secs(300), "the run to finish", || {
        runs_done(&db) == (1, 1)
    });
    assert_eq!(
        history(&db),
        reference,
        "the history under audits and kills"
    );
    wait_until(
        Duration::from_secs(10),
        "the finished run in the metrics",
        || {
            metric_value(&metrics_text(metrics), "mbh_generations_total")
                .is_some_and(|v| v >= 300.0)
        },
    );
    let text = metrics_text(metrics);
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
