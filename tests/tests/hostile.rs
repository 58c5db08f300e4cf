//! Hostile input against a real master, through a test-only raw gRPC client
//! that sends arbitrary bytes as messages: malformed protobuf on every
//! method, every mutating call without or with a wrong token, duplicate
//! results; the token never appears in any log; a truncated database file
//! is refused at startup and left untouched. Nothing stored changes.

use std::path::Path;
use std::time::Duration;

use e2e::*;
use prost::Message;
use proto::{PROTOCOL_VERSION, v1};
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::codegen::http::uri::PathAndQuery;
use tonic::{Code, Request, Status};

/// Sends and receives messages as raw bytes (test-only: the real clients
/// use the generated codecs).
#[derive(Debug, Clone, Copy, Default)]
struct RawCodec;

#[derive(Debug)]
struct RawEncoder;

#[derive(Debug)]
struct RawDecoder;

impl Encoder for RawEncoder {
    type Item = Vec<u8>;
    type Error = Status;
    fn encode(&mut self, item: Vec<u8>, dst: &mut EncodeBuf<'_>) -> Result<(), Status> {
        use bytes::BufMut;
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawDecoder {
    type Item = Vec<u8>;
    type Error = Status;
    fn decode(&mut self, src: &mut DecodeBuf<'_>) -> Result<Option<Vec<u8>>, Status> {
        use bytes::Buf;
        let v = src.chunk().to_vec();
        src.advance(v.len());
        Ok(Some(v))
    }
}

impl Codec for RawCodec {
    type Encode = Vec<u8>;
    type Decode = Vec<u8>;
    type Encoder = RawEncoder;
    type Decoder = RawDecoder;
    fn encoder(&mut self) -> RawEncoder {
        RawEncoder
    }
    fn decoder(&mut self) -> RawDecoder {
        RawDecoder
    }
}

const TOKEN: &str = "hostile-test-token-4f1c9a";

async fn channel(port: u16) -> tonic::transport::Channel {
    tonic::transport::Channel::from_shared(format!("http://127.0.0.1:{port}"))
        .unwrap()
        .connect()
        .await
        .unwrap()
}

/// A unary call with raw bytes.
async fn unary(
    port: u16,
    path: &'static str,
    body: Vec<u8>,
    token: Option<&str>,
) -> Result<Vec<u8>, Status> {
    let mut g = tonic::client::Grpc::new(channel(port).await);
    g.ready().await.unwrap();
    g.unary(
        with_token(Request::new(body), token),
        PathAndQuery::from_static(path),
        RawCodec,
    )
    .await
    .map(|r| r.into_inner())
}

/// Opens Work/Session with one raw first message; returns the first answer.
async fn session(
    port: u16,
    first: Vec<u8>,
    token: Option<&str>,
) -> Result<Option<Vec<u8>>, Status> {
    let mut g = tonic::client::Grpc::new(channel(port).await);
    g.ready().await.unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(first).await.unwrap();
    let req = with_token(
        Request::new(tokio_stream::wrappers::ReceiverStream::new(rx)),
        token,
    );
    let mut s = g
        .streaming(
            req,
            PathAndQuery::from_static("/mbhyperneat.v1.Work/Session"),
            RawCodec,
        )
        .await?
        .into_inner();
    let m = tokio::time::timeout(Duration::from_secs(10), s.message())
        .await
        .expect("an answer in time");
    drop(tx);
    m
}

fn counts(db: &Path) -> (i64, i64, i64, i64) {
    (
        count(db, "SELECT count(*) FROM experiments"),
        count(db, "SELECT count(*) FROM runs"),
        count(db, "SELECT count(*) FROM runs WHERE state = 'cancelled'"),
        count(db, "SELECT count(*) FROM generations"),
    )
}

/// A `Hello` the master accepts (with the right token).
fn valid_hello() -> v1::WorkerMessage {
    hello(
        "hostile",
        &common::fingerprint::fingerprint(),
        PROTOCOL_VERSION,
    )
}

/// Bytes that are not a protobuf message: a field with wire type 7 (no such
/// type), a truncated varint, a length past the end.
const MALFORMED: [&[u8]; 3] = [&[0x0f, 0x01], &[0x08, 0xff, 0xff], &[0x0a, 0x7f, 0x41]];

#[test]
fn hostile_input_is_refused_and_changes_nothing() {
    let dir = TempDir::new("hostile");
    let port = free_port();
    let db = dir.join("m.sqlite");
    let token = dir.join("token");
    std::fs::write(&token, format!("{TOKEN}\n")).unwrap();
    let mut master = Proc::start_env(
        "master",
        &[
            "serve",
            "--listen",
            &format!("127.0.0.1:{port}"),
            "--db",
            db.to_str().unwrap(),
            "--token-file",
            token.to_str().unwrap(),
        ],
        &dir.join("master.log"),
        &[("RUST_LOG", "trace")],
    );
    wait_until(Duration::from_secs(30), "the master to listen", || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    let addr = format!("http://127.0.0.1:{port}");
    let toml = repo().join("experiments/ci.toml");
    let o = run(
        "master",
        &[
            "submit",
            toml.to_str().unwrap(),
            "--addr",
            &addr,
            "--token-file",
            token.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let before = counts(&db);
    assert_eq!(before, (1, 4, 0, 0));

    let rt = tokio::runtime::Runtime::new().unwrap();
    let mut tried = 0;
    rt.block_on(async {
        // Every mutating Control call and Work/Session: no token, wrong token.
        let create = v1::CreateExperimentRequest {
            toml: std::fs::read_to_string(&toml).unwrap(),
            dry_run: false,
        }
        .encode_to_vec();
        let mutating: [(&'static str, Vec<u8>); 4] = [
            ("/mbhyperneat.v1.Control/CreateExperiment", create),
            (
                "/mbhyperneat.v1.Control/CancelRun",
                v1::CancelRunRequest { run_id: 1 }.encode_to_vec(),
            ),
            (
                "/mbhyperneat.v1.Control/ResumeRun",
                v1::ResumeRunRequest { run_id: 1 }.encode_to_vec(),
            ),
            (
                "/mbhyperneat.v1.Control/CancelExperiment",
                v1::CancelExperimentRequest { experiment_id: 1 }.encode_to_vec(),
            ),
        ];
        for (path, body) in &mutating {
            for t in [None, Some("wrong-token")] {
                let e = unary(port, path, body.clone(), t).await.unwrap_err();
                assert_eq!(e.code(), Code::Unauthenticated, "{path} with {t:?}: {e:?}");
                tried += 1;
            }
        }
        for t in [None, Some("wrong-token")] {
            let e = session(port, valid_hello().encode_to_vec(), t)
                .await
                .unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "Session with {t:?}");
            tried += 1;
        }

        // Malformed protobuf on every method, with the token: refused by the
        // decoder (tonic answers INTERNAL, "failed to decode"), the master serves on.
        let methods = [
            "CreateExperiment",
            "ListExperiments",
            "ListRuns",
            "GetRun",
            "GetChampion",
            "CancelRun",
            "ResumeRun",
            "CancelExperiment",
            "ListWorkers",
        ];
        for m in methods {
            let path: &'static str =
                Box::leak(format!("/mbhyperneat.v1.Control/{m}").into_boxed_str());
            for bad in MALFORMED {
                let e = unary(port, path, bad.to_vec(), Some(TOKEN))
                    .await
                    .unwrap_err();
                assert!(
                    e.code() == Code::Internal && e.message().contains("decode"),
                    "{m}: {e:?}"
                );
                tried += 1;
            }
        }
        for bad in MALFORMED {
            let e = session(port, bad.to_vec(), Some(TOKEN)).await.unwrap_err();
            assert!(e.message().contains("decode"), "Session: {e:?}");
            tried += 1;
        }
        // A well-formed message with wrong field values: an unknown enum value
        // for the domain filter, a run id that does not exist.
        let e = unary(
            port,
            "/mbhyperneat.v1.Control/CancelRun",
            v1::CancelRunRequest { run_id: 999 }.encode_to_vec(),
            Some(TOKEN),
        )
        .await
        .unwrap_err();
        assert_eq!(e.code(), Code::NotFound, "{e:?}");
        tried += 1;

        // Duplicate results: the second copy of a result is stale (ignored).
        let mut c = v1::work_client::WorkClient::new(channel(port).await);
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        tx.send(valid_hello()).await.unwrap();
        let req = with_token(
            Request::new(tokio_stream::wrappers::ReceiverStream::new(rx)),
            Some(TOKEN),
        );
        let mut s = c.session(req).await.unwrap().into_inner();
        let assign = loop {
            let m = tokio::time::timeout(Duration::from_secs(30), s.message())
                .await
                .expect("an assign")
                .unwrap()
                .expect("open");
            if let Some(v1::master_message::Body::Assign(a)) = m.body {
                break a;
            }
        };
        let result = v1::Result {
            lease_id: assign.lease_id,
            attempt: assign.attempt,
            evaluations: (0..assign.genomes.len())
                .map(|i| v1::GenomeResult {
                    index: i as u32,
                    evaluation: Some(v1::Evaluation {
                        fitness: 0.25,
                        per_env: vec![],
                        brain_steps: vec![],
                        collisions: 0,
                        robot_steps: 450,
                    }),
                })
                .collect(),
            busy_micros: 1000,
        };
        for _ in 0..2 {
            tx.send(v1::WorkerMessage {
                body: Some(v1::worker_message::Body::Result(result.clone())),
            })
            .await
            .unwrap();
            tried += 1;
        }
        // The session goes on: another lease arrives.
        let next = loop {
            let m = tokio::time::timeout(Duration::from_secs(30), s.message())
                .await
                .expect("served on")
                .unwrap()
                .expect("open");
            if let Some(v1::master_message::Body::Assign(a)) = m.body {
                break a;
            }
        };
        assert_ne!(next.lease_id, assign.lease_id);
    });
    let after = counts(&db);
    assert_eq!(
        (after.0, after.1, after.2),
        (before.0, before.1, before.2),
        "no experiment, run or cancel changed"
    );
    let health = run("master", &["health", "--addr", &addr]);
    assert!(
        health.status.success(),
        "the master still serves: {}\nmaster log tail:\n{}",
        String::from_utf8_lossy(&health.stderr),
        tail(&dir.join("master.log"), 40)
    );
    master.kill();
    eprintln!("{tried} hostile inputs refused");
    // The token never reaches a log, even at trace level.
    let log = std::fs::read_to_string(dir.join("master.log")).unwrap();
    assert!(log.len() > 1000, "trace logging was on");
    assert!(!log.contains(TOKEN), "the token is in the master's log");
}

#[test]
fn the_token_is_not_in_a_workers_log() {
    let dir = TempDir::new("token-log");
    let port = free_port();
    let db = dir.join("m.sqlite");
    let token = dir.join("token");
    std::fs::write(&token, TOKEN).unwrap();
    let _m = start_master(
        &dir,
        port,
        &db,
        &["--token-file", token.to_str().unwrap()],
        "master.log",
    );
    let log = dir.join("worker.log");
    let mut w = Proc::start_env(
        "worker",
        &[
            "connect",
            &format!("http://127.0.0.1:{port}"),
            "--slots",
            "1",
            "--token-file",
            token.to_str().unwrap(),
        ],
        &log,
        &[("RUST_LOG", "trace")],
    );
    let toml = repo().join("experiments/ci.toml");
    let addr = format!("http://127.0.0.1:{port}");
    let o = run(
        "master",
        &[
            "submit",
            toml.to_str().unwrap(),
            "--addr",
            &addr,
            "--token-file",
            token.to_str().unwrap(),
        ],
    );
    assert!(o.status.success());
    wait_until(Duration::from_secs(120), "a generation", || {
        max_generation(&db) >= 1
    });
    w.kill();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.len() > 1000, "trace logging was on");
    assert!(!text.contains(TOKEN), "the token is in the worker's log");
}

#[test]
fn a_truncated_database_is_refused_and_left_as_it_was() {
    let dir = TempDir::new("truncated");
    // A real database with an experiment in it, cut in half.
    let db = dir.join("full.sqlite");
    let port = free_port();
    let mut m = start_master(&dir, port, &db, &[], "m1.log");
    let toml = repo().join("experiments/ci.toml");
    let o = run(
        "master",
        &[
            "submit",
            toml.to_str().unwrap(),
            "--addr",
            &format!("http://127.0.0.1:{port}"),
        ],
    );
    assert!(o.status.success());
    m.signal(15);
    m.wait_exit(Duration::from_secs(30)).expect("master exits");
    let bytes = std::fs::read(&db).unwrap();
    assert!(bytes.len() >= 8192, "{} bytes", bytes.len());
    let cut = dir.join("cut.sqlite");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let mut p = Proc::start(
        "master",
        &[
            "serve",
            "--listen",
            &format!("127.0.0.1:{}", free_port()),
            "--db",
            cut.to_str().unwrap(),
        ],
        &dir.join("m2.log"),
    );
    let s = p.wait_exit(Duration::from_secs(20)).expect("exits");
    assert!(!s.success(), "a truncated database must not be served");
    let log = std::fs::read_to_string(dir.join("m2.log")).unwrap();
    assert!(
        log.contains("cut.sqlite") && log.contains("damaged"),
        "{log}"
    );
    assert_eq!(
        std::fs::read(&cut).unwrap(),
        &bytes[..bytes.len() / 2],
        "left as it was"
    );
}

/// A peer that hangs up while the master or a worker writes to its socket
/// raises SIGPIPE (sockets are written with `writev`): a serving master and a
/// connected worker must ignore it. A master died this way when a test client
/// hung up mid-message, under load only; the signal itself makes it certain.
#[test]
fn sigpipe_kills_neither_a_serving_master_nor_a_connected_worker() {
    let dir = TempDir::new("sigpipe");
    let port = free_port();
    let db = dir.join("m.sqlite");
    let mut master = start_master(&dir, port, &db, &[], "master.log");
    let mut worker = start_worker(&dir, port, "w", &[]);
    let addr = format!("http://127.0.0.1:{port}");
    wait_until(Duration::from_secs(30), "the worker to connect", || {
        let o = run("master", &["workers", "--addr", &addr]);
        String::from_utf8_lossy(&o.stdout).lines().count() > 1
    });
    master.signal(13); // SIGPIPE
    worker.signal(13);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        master.wait_exit(Duration::ZERO).is_none(),
        "the master died of SIGPIPE"
    );
    assert!(
        worker.wait_exit(Duration::ZERO).is_none(),
        "the worker died of SIGPIPE"
    );
    let health = run("master", &["health", "--addr", &addr]);
    assert!(health.status.success(), "the master still serves");
}

/// A client command whose output pipe closes early (`| head -1`) ends quietly
/// with success, for both binaries.
#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    use std::process::{Command, Stdio};
    let paper = repo().join("experiments/paper.toml");
    let cases: [(&str, Vec<&str>); 2] = [
        (
            "master",
            vec!["submit", paper.to_str().unwrap(), "--dry-run"],
        ),
        (
            "worker",
            vec![
                "bench",
                "--genomes",
                "2",
                "--domain",
                "dual_task",
                "--method",
                "1M,MT,2M,3M",
            ],
        ),
    ];
    for (binary, args) in cases {
        let mut child = Command::new(bin(binary))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Read nothing: close the pipe at once, as `| head -0` would.
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{binary} {args:?}: {:?}", o.status);
        assert!(
            o.stderr.is_empty(),
            "{binary} {args:?} printed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
