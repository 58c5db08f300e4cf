//! Operating the service: the Control API (watch, champion, cancel, resume,
//! workers, experiments), SIGTERM for workers and the master, TLS, metrics
//! and online backup, each with real processes.

use std::path::Path;
use std::time::Duration;

use e2e::*;

fn toml(dir: &TempDir, generations: u32) -> std::path::PathBuf {
    let p = dir.join("exp.toml");
    std::fs::write(
        &p,
        format!(
            "name = \"ops\"\nseed = 5\ndomains = [\"dual_task\"]\nmethods = [\"MT\", \"1M\"]\nruns = 1\ngenerations = {generations}\npopulation = 60\n"
        ),
    )
    .unwrap();
    p
}

fn master_cli(port: u16, args: &[&str]) -> (bool, String, String) {
    let addr = format!("http://127.0.0.1:{port}");
    let mut a = args.to_vec();
    a.extend_from_slice(&["--addr", &addr]);
    let o = run("master", &a);
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn state_of(db: &Path, run: u32) -> String {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .unwrap();
    c.query_row("SELECT state FROM runs WHERE id = ?1", [run], |r| r.get(0))
        .unwrap()
}

#[test]
fn control_api_watch_champion_cancel_resume_and_workers() {
    let dir = TempDir::new("control");
    let port = free_port();
    let db = dir.join("m.sqlite");
    let _m = start_master(&dir, port, &db, &[], "master.log");
    let _w = start_worker(&dir, port, "only", &[]);
    let t = toml(&dir, 60);
    let (ok, out, err) = master_cli(port, &["submit", t.to_str().unwrap(), "--dry-run"]);
    assert!(ok, "{err}");
    assert!(out.contains("2 runs would be created"), "{out}");
    assert_eq!(runs_done(&db), (0, 0), "a dry run creates nothing");
    let (ok, out, _) = master_cli(port, &["submit", t.to_str().unwrap()]);
    assert!(
        ok && out.contains("experiment 1 created with 2 runs"),
        "{out}"
    );
    wait_until(Duration::from_secs(60), "generation 3", || {
        max_generation(&db) >= 3
    });
    // Workers.
    let (ok, out, _) = master_cli(port, &["workers"]);
    assert!(ok && out.contains("only"), "{out}");
    // Cancel run 2, then resume it: it continues from its checkpoint.
    let (ok, out, err) = master_cli(port, &["cancel", "2"]);
    assert!(ok && out.contains("cancelled"), "{out}{err}");
    assert_eq!(state_of(&db, 2), "cancelled");
    let (ok, _, err) = master_cli(port, &["cancel", "2"]);
    assert!(!ok && err.contains("FailedPrecondition"), "{err}");
    let (ok, out, err) = master_cli(port, &["resume", "2"]);
    assert!(ok && out.contains("running"), "{out}{err}");
    let (ok, _, err) = master_cli(port, &["resume", "1"]);
    assert!(
        !ok && err.contains("only paused or cancelled runs can be resumed"),
        "{err}"
    );
    // Watch follows run 1 to its end.
    let (ok, out, err) = master_cli(port, &["watch", "1"]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 60, "one line per generation");
    assert!(
        lines[59].contains("generation    60") && lines[59].ends_with("done"),
        "{}",
        lines[59]
    );
    wait_until(Duration::from_secs(120), "both runs done", || {
        runs_done(&db) == (2, 2)
    });
    // The champion of generation 10 re-evaluates to the stored fitness.
    let g = std::process::Command::new("grpcurl")
        .args([
            "-plaintext",
            "-d",
            r#"{"run_id": 1, "generation": 10}"#,
            &format!("127.0.0.1:{port}"),
            "mbhyperneat.v1.Control/GetChampion",
        ])
        .output();
    if let Ok(o) = g {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let c =
            rusqlite::Connection::open_with_flags(&db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
                .unwrap();
        let stored: f64 = c
            .query_row(
                "SELECT champion_fitness FROM generations WHERE run_id = 1 AND generation = 10",
                [],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(v["evaluation"]["fitness"].as_f64().unwrap(), stored);
        let genome = v["genomeJson"].as_str().unwrap();
        assert!(genome.contains("\"neurons\""));
    }
    // Status lists both as done; an experiment cancel is refused nothing but changes no done run.
    let (ok, out, _) = master_cli(port, &["status"]);
    assert!(ok && out.matches(" done ").count() == 2, "{out}");
}

#[test]
fn sigterm_lets_workers_finish_and_the_master_drain_and_resume() {
    let dir = TempDir::new("sigterm");
    let t = toml(&dir, 40);
    let reference = standalone_history(&dir, &t, 1);
    let port = free_port();
    let db = dir.join("m.sqlite");
    let mut m = start_master(&dir, port, &db, &[], "master-1.log");
    let mut w1 = start_worker(&dir, port, "w1", &[]);
    let _w2 = start_worker(&dir, port, "w2", &[]);
    let (ok, _, err) = master_cli(port, &["submit", t.to_str().unwrap()]);
    assert!(ok, "{err}");
    wait_until(Duration::from_secs(60), "generation 4", || {
        max_generation(&db) >= 4
    });
    w1.signal(15);
    let s = w1
        .wait_exit(Duration::from_secs(30))
        .expect("the worker exits after SIGTERM");
    assert!(s.success(), "worker exit status {s:?}");
    wait_until(Duration::from_secs(60), "generation 10", || {
        max_generation(&db) >= 10
    });
    m.signal(15);
    let s = m
        .wait_exit(Duration::from_secs(40))
        .expect("the master exits after SIGTERM");
    assert!(s.success(), "master exit status {s:?}");
    assert!(runs_done(&db).1 < 2);
    let _m2 = start_master(&dir, port, &db, &[], "master-2.log");
    wait_until(Duration::from_secs(180), "both runs done", || {
        runs_done(&db) == (2, 2)
    });
    assert_eq!(history(&db), reference);
}

#[test]
fn tls_serves_tls_clients_and_refuses_plaintext() {
    let dir = TempDir::new("tls");
    let cert = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let (crt, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&crt, cert.cert.pem()).unwrap();
    std::fs::write(&key, cert.signing_key.serialize_pem()).unwrap();
    let port = free_port();
    let db = dir.join("m.sqlite");
    let _m = start_master(
        &dir,
        port,
        &db,
        &[
            "--tls-cert",
            crt.to_str().unwrap(),
            "--tls-key",
            key.to_str().unwrap(),
        ],
        "m.log",
    );
    let url = format!("https://localhost:{port}");
    let ca = crt.to_str().unwrap();
    let _w = Proc::start(
        "worker",
        &["connect", &url, "--slots", "1", "--tls-ca", ca],
        &dir.join("w.log"),
    );
    let t = toml(&dir, 3);
    let o = run(
        "master",
        &[
            "submit",
            t.to_str().unwrap(),
            "--addr",
            &url,
            "--tls-ca",
            ca,
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    wait_until(Duration::from_secs(60), "both runs done over TLS", || {
        runs_done(&db) == (2, 2)
    });
    // Plaintext is refused.
    let o = run(
        "master",
        &["status", "--addr", &format!("http://127.0.0.1:{port}")],
    );
    assert!(!o.status.success(), "a plaintext client was served");
    let o = run("master", &["status", "--addr", &url, "--tls-ca", ca]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn metrics_and_online_backup() {
    let dir = TempDir::new("metrics");
    let (port, mport) = (free_port(), free_port());
    let db = dir.join("m.sqlite");
    let maddr = format!("127.0.0.1:{mport}");
    let _m = start_master(&dir, port, &db, &["--metrics", &maddr], "m.log");
    let _w = start_worker(&dir, port, "w", &[]);
    let (ok, _, err) = master_cli(port, &["submit", toml(&dir, 300).to_str().unwrap()]);
    assert!(ok, "{err}");
    wait_until(Duration::from_secs(60), "generation 3", || {
        max_generation(&db) >= 3
    });
    // The gauges are refreshed periodically: wait for the worker to show.
    wait_until(Duration::from_secs(30), "mbh_workers 1", || {
        metrics_text(mport).contains("mbh_workers 1")
    });
    let text = metrics_text(mport);
    for m in [
        "mbh_evaluations_total",
        "mbh_robot_steps_total",
        "mbh_workers 1",
        "mbh_live_leases",
        "mbh_run_generation",
        "mbh_runs",
    ] {
        assert!(text.contains(m), "{m} missing from metrics:\n{text}");
    }
    // Online backup while serving; the copy is a complete, openable database.
    let copy = dir.join("copy.sqlite");
    let o = run(
        "master",
        &[
            "backup",
            "--db",
            db.to_str().unwrap(),
            "--out",
            copy.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (runs, _) = runs_done(&copy);
    assert_eq!(runs, 2);
    assert!(max_generation(&copy) >= 3);
    let o = run(
        "master",
        &[
            "backup",
            "--db",
            db.to_str().unwrap(),
            "--out",
            copy.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success(), "the backup does not overwrite");
    let o = run(
        "master",
        &[
            "backup",
            "--db",
            dir.join("absent.sqlite").to_str().unwrap(),
            "--out",
            dir.join("x").to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
}

#[test]
fn a_corrupt_database_is_refused_with_a_clear_error() {
    let dir = TempDir::new("corrupt");
    let db = dir.join("bad.sqlite");
    let junk = b"this is not a database, just text that is long enough to look like a header......";
    std::fs::write(&db, junk).unwrap();
    let port = free_port();
    let mut p = Proc::start(
        "master",
        &[
            "serve",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--db",
            db.to_str().unwrap(),
        ],
        &dir.join("m.log"),
    );
    let s = p.wait_exit(Duration::from_secs(20)).expect("exits");
    assert!(!s.success());
    let log = std::fs::read_to_string(dir.join("m.log")).unwrap();
    assert!(
        log.contains("bad.sqlite") && (log.contains("damaged") || log.contains("not a database")),
        "{log}"
    );
    assert_eq!(
        std::fs::read(&db).unwrap(),
        junk,
        "the file is left as it was"
    );
}

/// The encoding the master answered a Work session with, for a client that
/// accepts `accept` (None: advertises nothing).
fn lease_encoding(port: u16, accept: Option<tonic::codec::CompressionEncoding>) -> Option<String> {
    use tokio_stream::wrappers::ReceiverStream;
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = proto::v1::work_client::WorkClient::connect(format!("http://127.0.0.1:{port}"))
            .await
            .unwrap();
        if let Some(e) = accept {
            c = c.accept_compressed(e);
        }
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        tx.send(hello(
            "encoding-probe",
            &common::fingerprint::fingerprint(),
            proto::PROTOCOL_VERSION,
        ))
        .await
        .unwrap();
        let mut r = c.session(ReceiverStream::new(rx)).await.unwrap();
        // The Welcome decodes whatever the encoding.
        let first = r.get_mut().message().await.unwrap().unwrap();
        assert!(matches!(
            first.body,
            Some(proto::v1::master_message::Body::Welcome(_))
        ));
        r.metadata()
            .get("grpc-encoding")
            .map(|v| v.to_str().unwrap().to_string())
    })
}

#[test]
fn compressed_leases_are_negotiated_and_change_no_bits() {
    let dir = TempDir::new("zstd");
    let port = free_port();
    let db = dir.join("m.sqlite");
    let _m = start_master(&dir, port, &db, &["--work-compression", "zstd"], "m.log");
    // Compressed only for a client that accepts it; grpcurl and other
    // clients that advertise nothing get plain messages.
    assert_eq!(
        lease_encoding(port, Some(tonic::codec::CompressionEncoding::Zstd)).as_deref(),
        Some("zstd")
    );
    assert_eq!(lease_encoding(port, None), None);
    let _w1 = start_worker(&dir, port, "w1", &[]);
    let _w2 = start_worker(&dir, port, "w2", &[]);
    let t = toml(&dir, 4);
    let (ok, _, err) = master_cli(port, &["submit", t.to_str().unwrap()]);
    assert!(ok, "{err}");
    wait_until(
        Duration::from_secs(120),
        "both runs done with zstd leases",
        || runs_done(&db) == (2, 2),
    );
    assert_eq!(history(&db), standalone_history(&dir, &t, 2));
}

/// The THP flag of a running process from `/proc/<pid>/status` (None on a
/// kernel that does not report it, before Linux 5.0).
fn thp_enabled(pid: u32) -> Option<bool> {
    proc_status(pid, "THP_enabled").map(|v| v != "0")
}

/// Both binaries turn transparent huge pages off for themselves as they
/// start (`proto::process::disable_transparent_huge_pages`): mimalloc's
/// freed arenas, faulted back in as fresh 2 MiB pages, cost the master
/// 5-14% of its CPU samples in the kernel's page initialisation.
#[test]
fn master_and_worker_run_without_transparent_huge_pages() {
    if thp_enabled(std::process::id()).is_none() {
        eprintln!("skipped: this kernel does not report THP_enabled in /proc/self/status");
        return;
    }
    let dir = TempDir::new("thp");
    let port = free_port();
    let mut master = start_master(&dir, port, &dir.join("m.sqlite"), &[], "m.log");
    let mut worker = start_worker(&dir, port, "w1", &[]);
    for p in [&master, &worker] {
        let pid = p.child.id();
        wait_until(Duration::from_secs(20), "THP off in the process", || {
            thp_enabled(pid) == Some(false)
        });
    }
    worker.kill();
    master.kill();
}
