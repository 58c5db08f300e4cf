//! Writes the work_messages seed corpus: real encoded Work messages (a
//! Hello, an Assign holding golden genomes, a Result, a Heartbeat), so the
//! fuzzer starts from valid messages. Run once:
//! `cargo run --manifest-path fuzz/Cargo.toml --example seeds`.

use common::genome::{Genome, GenomeLimits};
use proto::v1;
use prost::Message;

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/work_messages");
    std::fs::create_dir_all(&dir).expect("corpus dir");
    let golden = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../common/tests/golden");
    let genome = |f: &str| {
        let text = std::fs::read_to_string(golden.join(f)).expect("golden genome");
        proto::genome_to_wire(&Genome::from_json(&text, &GenomeLimits::default()).expect("valid"))
    };
    let hello = v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Hello(v1::Hello {
            protocol_version: proto::PROTOCOL_VERSION,
            fingerprint: common::fingerprint::fingerprint(),
            slots: 2,
            name: "seed".into(),
            code_version: "0.1.0".into(),
        })),
    };
    let heartbeat = v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Heartbeat(v1::Heartbeat { lease_ids: vec![1, 2] })),
    };
    let result = v1::WorkerMessage {
        body: Some(v1::worker_message::Body::Result(v1::Result {
            lease_id: 7,
            attempt: 1,
            evaluations: vec![v1::GenomeResult {
                index: 0,
                evaluation: Some(v1::Evaluation {
                    fitness: 0.5,
                    per_env: vec![0.4, 0.6],
                    brain_steps: vec![v1::BrainSteps { steps: vec![225, 225] }],
                    collisions: 3,
                    robot_steps: 450,
                }),
            }],
            busy_micros: 1200,
        })),
    };
    let assign = |domain, method, files: &[&str]| v1::MasterMessage {
        body: Some(v1::master_message::Body::Assign(v1::Assign {
            lease_id: 9,
            attempt: 1,
            deadline_unix_ms: 1_800_000_000_000,
            run_id: 1,
            generation: 4,
            domain,
            method,
            profile: 1,
            genomes: files.iter().map(|f| genome(f)).collect(),
        })),
    };
    let msgs: Vec<(&str, Vec<u8>)> = vec![
        ("hello", hello.encode_to_vec()),
        ("heartbeat", heartbeat.encode_to_vec()),
        ("result", result.encode_to_vec()),
        (
            "assign-dual-mt",
            assign(3, 3, &["dual_task-MT2-init-o13.json"])
                .encode_to_vec(),
        ),
        (
            "assign-team-2m",
            assign(1, 4, &["team_patrol-2M-h1gauss-o5.json"])
                .encode_to_vec(),
        ),
    ];
    for (name, bytes) in msgs {
        std::fs::write(dir.join(name), bytes).expect("seed written");
    }
}
