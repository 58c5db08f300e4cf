//! The `worker` binary as a person uses it: `eval` prints the evaluation
//! JSON, the same genome gives identical bits in separate processes, bad
//! input gives one clear line and a non-zero exit; `fingerprint` and
//! `bench` work.

use std::process::{Command, Output};

use serde_json::Value;

const WORKER: &str = env!("CARGO_BIN_EXE_worker");

fn golden(name: &str) -> String {
    format!(
        "{}/../common/tests/golden/{name}",
        env!("CARGO_MANIFEST_DIR")
    )
}

fn worker(args: &[&str]) -> Output {
    Command::new(WORKER)
        .args(args)
        .output()
        .expect("run worker")
}

/// Golden genomes of all four domains, with their domain and method.
const GOLDEN_CASES: [(&str, &str, &str); 4] = [
    ("team_patrol-MT2-h1gauss-o59.json", "team_patrol", "MT"),
    ("two_rooms-2M-init-o7.json", "two_rooms", "2M"),
    ("lone_patrol-MT3-init-o6.json", "lone_patrol", "MT"),
    ("dual_task-1M-h1gauss-o22.json", "dual_task", "1M"),
];

/// `worker eval` arguments for a genome file, domain, method and profile.
fn eval_args<'a>(g: &'a str, domain: &'a str, method: &'a str, profile: &'a str) -> [&'a str; 9] {
    [
        "eval",
        "--genome",
        g,
        "--domain",
        domain,
        "--method",
        method,
        "--profile",
        profile,
    ]
}

fn stderr_line(o: &Output) -> String {
    let s = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(s.trim_end().lines().count(), 1, "one line of error: {s:?}");
    s
}

#[test]
fn eval_prints_the_evaluation_object() {
    let g = golden("team_patrol-2M-h1gauss-o5.json");
    let o = worker(&[
        "eval",
        "--genome",
        &g,
        "--domain",
        "team_patrol",
        "--method",
        "2M",
        "--profile",
        "original",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    // golden.tsv: 3.1372168680149719 (printed with 17 digits) and robot 0 brain use 894/470.
    assert_eq!(
        v["fitness"].as_f64().unwrap(),
        "3.1372168680149719".parse::<f64>().unwrap()
    );
    assert_eq!(v["per_env"].as_array().unwrap().len(), 1);
    assert_eq!(v["brain_steps"][0], serde_json::json!([894, 470]));
    assert_eq!(v["robot_steps"], 3 * 1364);
    assert!(v["collisions"].is_u64());
    let env = &v["envs"][0];
    assert_eq!(env["steps"], 1364);
    assert_eq!(env["robots"].as_array().unwrap().len(), 3);
    assert_eq!(env["robots"][0]["final_pose"].as_array().unwrap().len(), 3);
    assert!(env.get("trajectory").is_none());
}

#[test]
fn eval_with_trajectory_records_every_step() {
    let g = golden("dual_task-MT2-init-o13.json");
    let o = worker(&[
        "eval",
        "--genome",
        &g,
        "--domain",
        "dual_task",
        "--method",
        "MT",
        "--trajectory",
    ]);
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    for env in v["envs"].as_array().unwrap() {
        let t = env["trajectory"].as_array().unwrap();
        assert_eq!(t.len(), 225);
        assert_eq!(t[0]["poses"][0].as_array().unwrap().len(), 3);
    }
    assert_eq!(v["envs"][1]["trajectory"][0]["brains"][0], 1);
}

#[test]
fn the_same_genome_gives_identical_bits_in_two_processes() {
    for (file, domain, method) in GOLDEN_CASES {
        for profile in ["corrected", "original"] {
            let g = golden(file);
            let args = eval_args(&g, domain, method, profile);
            let (a, b) = (worker(&args), worker(&args));
            assert!(a.status.success() && b.status.success());
            assert_eq!(a.stdout, b.stdout, "{file} {profile}");
            // Shortest round-trip decimals: the text pins the bits.
            let v: Value = serde_json::from_slice(&a.stdout).unwrap();
            assert!(v["fitness"].as_f64().unwrap() >= 1e-7);
        }
    }
}

#[test]
fn bad_arguments_give_one_line_and_a_nonzero_exit() {
    let g = golden("dual_task-1M-init-o0.json");
    let o = worker(&["eval", "--genome", &g, "--domain", "dual", "--method", "1M"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr_line(&o).contains("unknown domain 'dual'"));
    let o = worker(&[
        "eval",
        "--genome",
        &g,
        "--domain",
        "dual_task",
        "--method",
        "4M",
    ]);
    assert!(stderr_line(&o).contains("unknown method '4M'"));
    let o = worker(&["eval", "--genome", &g, "--domain", "dual_task"]);
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("--method"));
    let o = worker(&[
        "eval",
        "--genome",
        "/nonexistent/genome.json",
        "--domain",
        "dual_task",
        "--method",
        "1M",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr_line(&o).contains("cannot read genome file /nonexistent/genome.json"));
    let o = worker(&[
        "eval",
        "--genome",
        &g,
        "--domain",
        "team_patrol",
        "--method",
        "1M",
    ]);
    assert!(stderr_line(&o).contains("needs [x1 y1 x2 y2 z]"));
}

#[test]
fn a_bad_genome_file_gives_one_line() {
    let dir = std::env::temp_dir().join(format!("worker-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(golden("dual_task-1M-init-o0.json")).unwrap();
    let cases = [
        (
            "truncated.json",
            text[..text.len() / 2].to_string(),
            "genome JSON",
        ),
        (
            "into-input.json",
            text.replacen("\"target\": 5", "\"target\": 2", 1),
            "is an input neuron",
        ),
        (
            "binary.json",
            "\u{1}\u{2}garbage".to_string(),
            "genome JSON",
        ),
    ];
    for (name, body, want) in cases {
        let p = dir.join(name);
        std::fs::write(&p, body).unwrap();
        let o = worker(&[
            "eval",
            "--genome",
            p.to_str().unwrap(),
            "--domain",
            "dual_task",
            "--method",
            "1M",
        ]);
        assert_eq!(o.status.code(), Some(1), "{name}");
        let line = stderr_line(&o);
        assert!(line.contains(want), "{name}: {line}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn fingerprint_is_stable_across_processes() {
    let (a, b) = (worker(&["fingerprint"]), worker(&["fingerprint"]));
    assert!(a.status.success());
    assert_eq!(a.stdout, b.stdout);
    let fp = String::from_utf8(a.stdout).unwrap();
    assert_eq!(fp.trim().len(), 16);
    assert!(fp.trim().chars().all(|c| c.is_ascii_hexdigit()));
}

/// Every lane path (`MBH_LANES` picks it: AVX-512, AVX2, the scalar calls)
/// gives the same fingerprint and the same evaluations of golden genomes
/// in every domain, in separate processes. On a CPU without a path, asking
/// for it gives the next narrower one, and the test still passes (it then
/// proves less).
#[test]
fn every_lane_path_gives_the_same_bits() {
    // MBH_LANES set to `lanes`, or removed for None.
    let run_with = |lanes: Option<&str>, args: &[&str]| {
        let mut c = Command::new(WORKER);
        c.args(args);
        match lanes {
            Some(l) => c.env("MBH_LANES", l),
            None => c.env_remove("MBH_LANES"),
        };
        let o = c.output().expect("run worker");
        assert!(o.status.success(), "{lanes:?} {args:?}");
        o.stdout
    };
    let run = |lanes: &str, args: &[&str]| run_with(Some(lanes), args);
    for (file, domain, method) in GOLDEN_CASES {
        let g = golden(file);
        for profile in ["corrected", "original"] {
            let args = eval_args(&g, domain, method, profile);
            let widest = run("avx512", &args);
            for lanes in ["avx2", "portable"] {
                assert_eq!(run(lanes, &args), widest, "{file} {profile} {lanes}");
            }
        }
    }
    // The choice is honoured: bench reports the path it ran on.
    let bench_args = [
        "bench",
        "--genomes",
        "1",
        "--domain",
        "dual_task",
        "--method",
        "1M",
        "--json",
    ];
    let lanes_of = |out: Vec<u8>| -> String {
        let v: Value = serde_json::from_slice(out.split(|&b| b == b'\n').next().unwrap()).unwrap();
        v["lanes"].as_str().unwrap().to_string()
    };
    let bench = |lanes: &str| lanes_of(run(lanes, &bench_args));
    assert_eq!(bench("portable"), "portable");
    let widest_path = bench("avx512");
    assert!(["avx512", "avx2", "portable"].contains(&widest_path.as_str()));
    if widest_path != "portable" {
        assert_eq!(bench("avx2"), "avx2");
    }
    // Unset, the path is AVX2 where the CPU has it: AVX-512 is opt-in
    // (it measured slower, `docs/performance.md` section 6).
    let default_path = lanes_of(run_with(None, &bench_args));
    let expected = if widest_path == "portable" {
        "portable"
    } else {
        "avx2"
    };
    assert_eq!(default_path, expected);
    // A typo in MBH_LANES is an error, not silently the default path.
    let o = Command::new(WORKER)
        .args(["fingerprint"])
        .env("MBH_LANES", "avx-512")
        .output()
        .expect("run worker");
    assert!(!o.status.success());
    assert!(stderr_line(&o).contains("MBH_LANES must be avx512, avx2 or portable"));
    let widest = run("avx512", &["fingerprint"]);
    for lanes in ["avx2", "portable"] {
        assert_eq!(run(lanes, &["fingerprint"]), widest, "fingerprint {lanes}");
    }
}

#[test]
fn bench_prints_figures_per_domain() {
    let o = worker(&["bench", "--genomes", "2", "--method", "1M,MT", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 8);
    for r in &rows {
        assert!(r["evaluations_per_second"].as_f64().unwrap() > 0.0);
        assert!(r["ns_per_robot_step"].as_f64().unwrap() > 0.0);
        let share = r["decode_share"].as_f64().unwrap();
        assert!((0.0..1.0).contains(&share));
    }
    let o = worker(&["bench", "--genomes", "0"]);
    assert!(!o.status.success());
}
