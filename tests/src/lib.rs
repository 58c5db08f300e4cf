//! Helpers for the end-to-end tests: the real `master` and `worker`
//! binaries as child processes, temporary directories, free ports, and the
//! run histories read back from a master's SQLite file.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// A built binary of the workspace (`master` or `worker`): from
/// `MBH_BIN_DIR` when set (scripts/test.sh points it at the release build,
/// so the experiments the tests run take seconds, not minutes), otherwise
/// next to the test executable.
pub fn bin(name: &str) -> PathBuf {
    let dir = match std::env::var_os("MBH_BIN_DIR") {
        Some(d) => PathBuf::from(d),
        None => {
            let exe = std::env::current_exe().expect("test executable");
            exe.parent()
                .and_then(Path::parent)
                .expect("target dir")
                .to_path_buf()
        }
    };
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is not built; run `cargo build --bins` (cargo test builds it)",
        p.display()
    );
    p
}

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("repo root")
        .to_path_buf()
}

/// A directory removed when dropped.
pub struct TempDir(pub PathBuf);

static COUNTER: AtomicU32 = AtomicU32::new(0);

impl TempDir {
    /// A fresh directory.
    pub fn new(tag: &str) -> TempDir {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let p = std::env::temp_dir().join(format!("mbh-e2e-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        TempDir(p)
    }

    /// A path inside.
    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        // Kept for post-mortems when the test failed (or MBH_KEEP_TEST_DIRS is set).
        if std::thread::panicking() || std::env::var_os("MBH_KEEP_TEST_DIRS").is_some() {
            eprintln!("test files kept in {}", self.0.display());
            return;
        }
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A child process killed (SIGKILL) when dropped.
pub struct Proc {
    /// The child.
    pub child: Child,
    /// For messages.
    pub name: String,
}

impl Proc {
    /// Starts a binary with arguments, output to `log`.
    pub fn start(binary: &str, args: &[&str], log: &Path) -> Proc {
        Proc::start_env(binary, args, log, &[])
    }

    /// Starts a binary with arguments and extra environment variables.
    pub fn start_env(binary: &str, args: &[&str], log: &Path, env: &[(&str, &str)]) -> Proc {
        let out = std::fs::File::create(log).expect("log file");
        let err = out.try_clone().expect("log file");
        let child = Command::new(bin(binary))
            .args(args)
            .envs(env.iter().copied())
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .expect("spawn");
        Proc {
            child,
            name: format!("{binary} {}", args.join(" ")),
        }
    }

    /// SIGKILL.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends a signal by number (15 = SIGTERM).
    pub fn signal(&self, sig: i32) {
        let _ = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.child.id().to_string())
            .status();
    }

    /// Waits for the process to exit, up to `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A free loopback port.
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

/// Polls `f` until it holds or `timeout` passes.
pub fn wait_until(timeout: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        if f() {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("timed out after {timeout:?} waiting for {what}");
}

/// Runs a binary to completion.
pub fn run(binary: &str, args: &[&str]) -> Output {
    Command::new(bin(binary))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run")
}

/// Starts `master serve` on `port` with `db`, and waits until it answers.
pub fn start_master(dir: &TempDir, port: u16, db: &Path, extra: &[&str], log: &str) -> Proc {
    let listen = format!("127.0.0.1:{port}");
    let mut args = vec![
        "serve",
        "--listen",
        &listen,
        "--db",
        db.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let p = Proc::start("master", &args, &dir.join(log));
    wait_until(Duration::from_secs(30), "the master to listen", || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    p
}

/// Starts `worker connect` with one slot.
pub fn start_worker(dir: &TempDir, port: u16, name: &str, extra: &[&str]) -> Proc {
    let url = format!("http://127.0.0.1:{port}");
    let mut args = vec!["connect", &url, "--slots", "1", "--name", name];
    args.extend_from_slice(extra);
    Proc::start("worker", &args, &dir.join(&format!("{name}.log")))
}

/// One generation of one run as stored: (domain, method, replicate, generation,
/// champion fitness bits, champion genome JSON).
pub type HistoryRow = (String, String, u32, u32, u64, String);

/// Every stored generation, ordered by domain, method, replicate, generation.
pub fn history(db: &Path) -> Vec<HistoryRow> {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .expect("open db");
    let mut s = c
        .prepare(
            "SELECT r.domain, r.method, r.replicate, g.generation, g.champion_fitness, g.champion_genome
             FROM generations g JOIN runs r ON r.id = g.run_id ORDER BY r.domain, r.method, r.replicate, g.generation",
        )
        .expect("query");
    s.query_map([], |r| {
        Ok((
            r.get(0)?,
            r.get(1)?,
            r.get(2)?,
            r.get(3)?,
            r.get::<_, f64>(4)?.to_bits(),
            r.get(5)?,
        ))
    })
    .expect("rows")
    .collect::<Result<_, _>>()
    .expect("rows")
}

/// Runs in the database and how many are done.
pub fn runs_done(db: &Path) -> (u32, u32) {
    let Ok(c) =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
    else {
        return (0, 0);
    };
    c.query_row(
        "SELECT count(*), coalesce(sum(state = 'done'), 0) FROM runs",
        [],
        |r| Ok((r.get(0)?, r.get(1)?)),
    )
    .unwrap_or((0, 0))
}

/// The highest stored generation of any run.
pub fn max_generation(db: &Path) -> u32 {
    let Ok(c) =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
    else {
        return 0;
    };
    c.query_row(
        "SELECT coalesce(max(generation), 0) FROM generations",
        [],
        |r| r.get(0),
    )
    .unwrap_or(0)
}

/// The history of an experiment run standalone (`master run`) with `workers` local workers.
pub fn standalone_history(dir: &TempDir, toml: &Path, workers: usize) -> Vec<HistoryRow> {
    let db = dir.join(&format!("standalone-{workers}.sqlite"));
    let out = dir.join("out");
    let o = run(
        "master",
        &[
            "run",
            toml.to_str().expect("utf-8"),
            "--local-workers",
            &workers.to_string(),
            "--db",
            db.to_str().expect("utf-8"),
            "--out",
            out.to_str().expect("utf-8"),
        ],
    );
    assert!(
        o.status.success(),
        "master run failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    history(&db)
}

/// The last `lines` lines of a log file, for failure messages.
pub fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| format!("<{e}>"));
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The value of a field of a running process's `/proc/PID/status`
/// (`VmRSS`, `THP_enabled`), trimmed; None when the process or the field is
/// not there.
pub fn proc_status(pid: u32, field: &str) -> Option<String> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status.lines().find_map(|l| {
        let value = l.strip_prefix(field)?.strip_prefix(':')?;
        Some(value.trim().to_string())
    })
}

/// The body of a master's Prometheus `/metrics` page on 127.0.0.1:`port`
/// (with the HTTP status line and headers, which no metric line matches).
pub fn metrics_text(port: u16) -> String {
    use std::io::{Read, Write};
    let mut c = std::net::TcpStream::connect(("127.0.0.1", port)).expect("metrics endpoint");
    c.write_all(b"GET /metrics HTTP/1.0\r\nHost: localhost\r\n\r\n")
        .expect("metrics request");
    let mut body = String::new();
    c.read_to_string(&mut body).expect("metrics response");
    body
}

/// The value of the sample `name` (with its labels, if any, as in
/// `mbh_lease_rtt_seconds{quantile="0.99"}`) in a metrics page, if present.
pub fn metric_value(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .find(|l| l.starts_with(name) && l[name.len()..].starts_with(' '))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse().ok())
}

/// The `Hello` a worker opens its Work session with, written by hand so that
/// a test can send a wrong fingerprint or protocol version.
pub fn hello(name: &str, fingerprint: &str, protocol_version: u32) -> proto::v1::WorkerMessage {
    use proto::v1;
    v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Hello(v1::Hello {
            protocol_version,
            fingerprint: fingerprint.into(),
            slots: 1,
            name: name.into(),
            code_version: "test".into(),
        })),
    }
}

/// `req` with `authorization: Bearer <token>`, or unchanged for no token.
pub fn with_token<T>(mut req: tonic::Request<T>, token: Option<&str>) -> tonic::Request<T> {
    if let Some(t) = token {
        let value = format!("Bearer {t}")
            .parse()
            .expect("a token is ASCII metadata");
        req.metadata_mut().insert("authorization", value);
    }
    req
}

/// The single integer that `sql` selects from a master's SQLite file.
pub fn count(db: &Path, sql: &str) -> i64 {
    let c = rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .expect("the master's database");
    c.query_row(sql, [], |r| r.get::<_, i64>(0))
        .unwrap_or_else(|e| panic!("{sql}: {e}"))
}

/// A raw protocol client: a Work session whose messages the test writes by hand.
pub struct RawWorker {
    /// Messages to the master.
    pub tx: tokio::sync::mpsc::Sender<proto::v1::WorkerMessage>,
    /// Messages from the master.
    pub rx: tonic::Streaming<proto::v1::MasterMessage>,
}

/// A worker message with this body.
pub fn wm(body: proto::v1::worker_message::Body) -> proto::v1::WorkerMessage {
    proto::v1::WorkerMessage { body: Some(body) }
}

/// Opens a Work session on 127.0.0.1:`port` with `first` (a Hello, or
/// not, to test refusals) and waits for the Welcome.
pub async fn raw_session(
    port: u16,
    first: proto::v1::WorkerMessage,
    token: Option<&str>,
) -> Result<RawWorker, tonic::Status> {
    let mut c = proto::v1::work_client::WorkClient::connect(format!("http://127.0.0.1:{port}"))
        .await
        .unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(16);
    tx.send(first).await.unwrap();
    let req = with_token(
        tonic::Request::new(tokio_stream::wrappers::ReceiverStream::new(rx)),
        token,
    );
    let mut stream = c.session(req).await?.into_inner();
    match stream.message().await? {
        Some(proto::v1::MasterMessage {
            body: Some(proto::v1::master_message::Body::Welcome(_)),
        }) => Ok(RawWorker { tx, rx: stream }),
        other => panic!("expected Welcome, got {other:?}"),
    }
}

/// The next Assign of a raw session (other messages are skipped).
pub async fn next_assign(w: &mut RawWorker) -> proto::v1::Assign {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(30), w.rx.message())
            .await
            .expect("an Assign in time");
        if let Some(proto::v1::MasterMessage {
            body: Some(proto::v1::master_message::Body::Assign(a)),
        }) = m.unwrap()
        {
            return a;
        }
    }
}
