//! The analysis commands on a real experiment: `master run` of the smoke
//! experiment ends in a report; `master report`, `export` and `replay` read
//! it from the database file and from a serving master alike; the replay
//! page runs in headless Chromium without a console message and shows the
//! maze; a golden genome's replay shows the original code's fitness.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use e2e::*;

fn ok(o: &std::process::Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn failed(o: &std::process::Output) -> String {
    assert!(!o.status.success(), "expected a failure");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Parses CSV text without quoting (the report's files never need it).
fn csv(text: &str) -> Vec<BTreeMap<String, String>> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), head.len(), "{l}");
            head.iter()
                .map(|h| h.to_string())
                .zip(cells.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect()
}

fn f(row: &BTreeMap<String, String>, k: &str) -> f64 {
    row[k]
        .parse()
        .unwrap_or_else(|_| panic!("{k}: {:?}", row[k]))
}

fn chromium() -> std::path::PathBuf {
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if let Ok(o) = Command::new("sh")
            .args(["-c", &format!("command -v {name}")])
            .output()
            && o.status.success()
        {
            return String::from_utf8_lossy(&o.stdout).trim().into();
        }
    }
    panic!("headless Chromium is needed (apt-get install chromium; scripts/test.sh installs it)");
}

/// Loads the page with `#selftest` in headless Chromium: returns the DOM
/// and every console message.
fn browse(page: &Path, screenshot: Option<&Path>) -> (String, Vec<String>) {
    browse_url(&format!("file://{}#selftest", page.display()), screenshot)
}

/// Loads a URL in headless Chromium: returns the DOM and every console message.
fn browse_url(url: &str, screenshot: Option<&Path>) -> (String, Vec<String>) {
    let mut cmd = Command::new(chromium());
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-logging=stderr",
        "--v=0",
        "--window-size=800,900",
        "--virtual-time-budget=2000",
    ]);
    match screenshot {
        Some(p) => cmd.arg(format!("--screenshot={}", p.display())),
        None => cmd.arg("--dump-dom"),
    };
    let o = cmd.arg(url).output().expect("chromium runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let console = String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect();
    (String::from_utf8_lossy(&o.stdout).into_owned(), console)
}

/// Pixels of the replay's wall colour (#2b3f55) in a PNG screenshot.
fn wall_pixels(png_file: &Path) -> usize {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(png_file).expect("screenshot"),
    ));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("a frame");
    let channels = info.color_type.samples();
    buf[..info.buffer_size()]
        .chunks(channels)
        .filter(|p| {
            channels >= 3
                && (i32::from(p[0]) - 0x2b).abs() <= 6
                && (i32::from(p[1]) - 0x3f).abs() <= 6
                && (i32::from(p[2]) - 0x55).abs() <= 6
        })
        .count()
}

#[test]
fn the_smoke_experiment_ends_in_a_report_that_every_source_agrees_on() {
    let dir = TempDir::new("report");
    let db = dir.join("smoke.sqlite");
    let out = dir.join("out");
    let smoke = repo().join("experiments/smoke.toml");
    let o = run(
        "master",
        &[
            "run",
            smoke.to_str().unwrap(),
            "--db",
            db.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let stdout = ok(&o);
    assert!(stdout.contains("report written to"), "{stdout}");
    let rep = out.join("experiment-1");

    // The page: self-contained, with the figure, both tables and the profile.
    let html = read(&rep.join("report.html"));
    for needle in [
        "<svg",
        "Kruskal-Wallis on generations to reach fitness 1",
        "Bonferroni-corrected p-values (6 comparisons)",
        "Profile <b>corrected</b>",
        "brains used &ge;5%",
    ] {
        assert!(html.contains(needle), "report.html lacks {needle:?}");
    }
    assert!(!html.contains("src=\"http"), "the page loads nothing");
    let svg = read(&rep.join("fitness_dual_task.svg"));
    assert!(
        svg.contains("<polyline") || svg.contains("<path"),
        "no curve"
    );
    let flat = svg.split_whitespace().collect::<Vec<_>>().join(" ");
    for m in ["1M", "MT", "2M", "MMD"] {
        assert!(
            flat.contains(&format!("> {m} (n=2) </text>")),
            "{m} missing from the legend"
        );
    }
    // Two runs per method: a 95% band would be 12.7 standard errors wide,
    // so the figure draws the means alone and says so.
    assert!(!svg.contains("<polygon"), "no band with 2 runs");
    assert!(flat.contains("means only (band needs 3+ runs)"), "{flat}");
    // Every figure of the page opens in a browser without a message.
    let (_, console) = browse(&rep.join("report.html"), None);
    assert!(console.is_empty(), "{console:?}");

    // The exported history, and the curves recomputed from it here.
    let export = dir.join("history.csv");
    ok(&run(
        "master",
        &[
            "export",
            "--experiment",
            "1",
            "--db",
            db.to_str().unwrap(),
            "--out",
            export.to_str().unwrap(),
        ],
    ));
    let history = csv(&read(&export));
    let runs: BTreeMap<String, Vec<&BTreeMap<String, String>>> =
        history.iter().fold(BTreeMap::new(), |mut m, r| {
            m.entry(r["run"].clone()).or_insert_with(Vec::new).push(r);
            m
        });
    assert_eq!(runs.len(), 8, "4 methods x 2 runs");
    let last = runs.values().map(Vec::len).max().unwrap();
    let curves = csv(&read(&rep.join("curves.csv")));
    assert!(!curves.is_empty());
    for c in &curves {
        let g: usize = c["generation"].parse().unwrap();
        // Every smoke run is done: a run that stopped early keeps its final value.
        let values: Vec<f64> = runs
            .values()
            .filter(|r| r[0]["method"] == c["method"])
            .map(|r| f(r[(g - 1).min(r.len() - 1)], "champion_fitness"))
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        assert_eq!(values.len(), 2);
        assert!((f(c, "mean") - mean).abs() < 1e-12, "{c:?} vs {mean}");
        assert!(f(c, "ci_low") <= f(c, "mean") && f(c, "mean") <= f(c, "ci_high"));
    }
    assert_eq!(
        curves.len(),
        4 * last,
        "every method to the last generation"
    );
    let finals = csv(&read(&rep.join("runs.csv")));
    for r in &finals {
        let h = &runs[&r["run"]];
        let solved = h
            .iter()
            .find(|g| f(g, "champion_fitness") >= 1.0)
            .map_or(200.0, |g| f(g, "generation"));
        assert_eq!(
            f(r, "value"),
            solved,
            "generations to solve of run {}",
            r["run"]
        );
        assert!(f(r, "brains_used_5pct") <= f(r, "brains_used"));
        assert!(f(r, "brains_used") <= f(r, "modules"));
    }
    // Species: replicate 0 of each method, every generation, each summing
    // to the population; one stacked band per species in the figure.
    let species = csv(&read(&rep.join("species.csv")));
    let mut sums: BTreeMap<(String, u32), u32> = BTreeMap::new();
    let mut ids = std::collections::BTreeSet::new();
    for r in &species {
        assert_eq!(r["replicate"], "0");
        *sums
            .entry((r["run"].clone(), r["generation"].parse().unwrap()))
            .or_default() += r["size"].parse::<u32>().unwrap();
        ids.insert((r["run"].clone(), r["species_id"].clone()));
    }
    for (run, h) in &runs {
        if h[0]["replicate"] != "0" {
            continue;
        }
        for g in h {
            let key = (run.clone(), g["generation"].parse().unwrap());
            assert_eq!(sums.get(&key), Some(&300), "run {run} generation {}", key.1);
        }
        let species_count: usize = sums.keys().filter(|(r, _)| r == run).count();
        assert_eq!(species_count, h.len(), "run {run}: every generation");
    }
    for (run, g) in sums.keys() {
        let count = species
            .iter()
            .filter(|r| &r["run"] == run && r["generation"] == g.to_string())
            .count();
        let stored = f(runs[run][(*g - 1) as usize], "species") as usize;
        assert_eq!(count, stored, "run {run} generation {g}: the species count");
    }
    let species_svg = read(&rep.join("species_dual_task.svg"));
    assert_eq!(
        species_svg.matches("<polygon").count(),
        ids.len(),
        "one band per species (no count band with 2 runs)"
    );
    // Complexity: the mean of the exported champion sizes.
    for c in csv(&read(&rep.join("complexity.csv"))) {
        let g: usize = c["generation"].parse().unwrap();
        let of = |k: &str| -> f64 {
            let v: Vec<f64> = runs
                .values()
                .filter(|r| r[0]["method"] == c["method"])
                .map(|r| f(r[(g - 1).min(r.len() - 1)], k))
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        assert_eq!(f(&c, "cppn_neurons"), of("champion_neurons"), "{c:?}");
        assert_eq!(f(&c, "cppn_links"), of("champion_links"), "{c:?}");
        assert_eq!(f(&c, "modules"), of("champion_modules"), "{c:?}");
        assert_eq!(f(&c, "species"), of("species"), "{c:?}");
        assert!(
            f(&c, "cppn_neurons") >= 7.0,
            "bias, 4 inputs, W and B at least"
        );
    }
    let tests = csv(&read(&rep.join("tests.csv")));
    assert_eq!(tests.len(), 1 + 6, "Kruskal-Wallis and the 6 pairs");
    for t in &tests[1..] {
        let p = f(t, "p");
        assert!((f(t, "p_bonferroni") - (p * 6.0).min(1.0)).abs() < 1e-15);
    }

    // JSON lines export: one line per stored generation.
    let jsonl = ok(&run(
        "master",
        &[
            "export",
            "--experiment",
            "1",
            "--db",
            db.to_str().unwrap(),
            "--format",
            "jsonl",
        ],
    ));
    assert_eq!(jsonl.lines().count(), history.len());
    let first: serde_json::Value = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
    assert_eq!(first["generation"], 1);

    // The same report and export from a serving master.
    let port = free_port();
    let mut master = start_master(&dir, port, &db, &[], "master.log");
    let addr = format!("http://127.0.0.1:{port}");
    let rep2 = dir.join("from-master");
    ok(&run(
        "master",
        &[
            "report",
            "--experiment",
            "1",
            "--addr",
            &addr,
            "--out",
            rep2.to_str().unwrap(),
        ],
    ));
    assert_eq!(
        read(&rep.join("report.json")),
        read(&rep2.join("report.json"))
    );
    assert_eq!(
        read(&rep.join("report.html")),
        read(&rep2.join("report.html"))
    );
    let csv2 = ok(&run(
        "master",
        &["export", "--experiment", "1", "--addr", &addr],
    ));
    assert_eq!(csv2, read(&export));
    let page2 = dir.join("replay-master.html");
    ok(&run(
        "master",
        &[
            "replay",
            "--run",
            "3",
            "--addr",
            &addr,
            "--out",
            page2.to_str().unwrap(),
        ],
    ));
    master.kill();

    // Bad input: clear errors, nothing created.
    let missing = dir.join("nope.sqlite");
    let e = failed(&run(
        "master",
        &[
            "report",
            "--experiment",
            "1",
            "--db",
            missing.to_str().unwrap(),
            "--out",
            "x",
        ],
    ));
    assert!(e.contains("does not exist"), "{e}");
    assert!(!missing.exists());
    let e = failed(&run(
        "master",
        &[
            "report",
            "--experiment",
            "9",
            "--db",
            db.to_str().unwrap(),
            "--out",
            "x",
        ],
    ));
    assert!(e.contains("no experiment 9"), "{e}");
    let e = failed(&run(
        "master",
        &[
            "replay",
            "--run",
            "1",
            "--generation",
            "9999",
            "--db",
            db.to_str().unwrap(),
            "--out",
            "x.html",
        ],
    ));
    assert!(e.contains("has no generation 9999"), "{e}");

    // The replay of a stored champion, in a real browser.
    let page = dir.join("replay.html");
    ok(&run(
        "master",
        &[
            "replay",
            "--run",
            "3",
            "--db",
            db.to_str().unwrap(),
            "--out",
            page.to_str().unwrap(),
        ],
    ));
    assert_eq!(
        read(&page),
        read(&page2),
        "the db and the master give the same page"
    );
    let (dom, console) = browse(&page, None);
    assert!(console.is_empty(), "console messages: {console:#?}");
    assert!(
        dom.contains("data-selftest=\"ok\""),
        "the page did not draw every step"
    );
    let shot = dir.join("replay.png");
    browse(&page, Some(&shot));
    let walls = wall_pixels(&shot);
    assert!(walls > 500, "the screenshot shows {walls} wall pixels");
}

#[test]
fn a_golden_genomes_replay_shows_the_original_codes_fitness() {
    let dir = TempDir::new("replay-golden");
    let tsv = read(&repo().join("common/tests/golden/golden.tsv"));
    let row = tsv
        .lines()
        .find(|l| l.starts_with("team_patrol-1M-h1gauss-o8.json"))
        .expect("the golden row");
    let cells: Vec<&str> = row.split('\t').collect();
    let expected: f64 = cells[4].parse().unwrap();
    let genome = repo().join("common/tests/golden").join(cells[0]);
    let page = dir.join("golden.html");
    let stdout = ok(&run(
        "master",
        &[
            "replay",
            "--genome",
            genome.to_str().unwrap(),
            "--domain",
            "team_patrol",
            "--method",
            "1M",
            "--profile",
            "original",
            "--out",
            page.to_str().unwrap(),
        ],
    ));
    let shown: f64 = stdout
        .split_whitespace()
        .nth(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    assert_eq!(shown, expected, "{stdout}");
    let (dom, console) = browse(&page, None);
    assert!(console.is_empty(), "console messages: {console:#?}");
    assert!(dom.contains("data-selftest=\"ok\""));
    let e = failed(&run(
        "master",
        &[
            "replay",
            "--genome",
            genome.to_str().unwrap(),
            "--domain",
            "team_patrol",
            "--out",
            "x.html",
        ],
    ));
    assert!(e.contains("--method"), "{e}");
}

/// `(neurons, links)` of each `<svg>` that follows a `marker` in `html`, in
/// order (each counted up to its `</svg>`).
fn drawn(html: &str, marker: &str) -> Vec<(usize, usize)> {
    html.split(marker)
        .skip(1)
        .map(|chunk| {
            let svg = &chunk[..chunk.find("</svg>").expect("a whole svg")];
            (
                svg.matches("class=\"neuron\"").count(),
                svg.matches("class=\"link\"").count(),
            )
        })
        .collect()
}

#[test]
fn the_replay_draws_every_neuron_and_link_and_animates_the_acting_brain() {
    use common::evaluate::build_minds;
    use common::genome::{Genome, GenomeLimits};
    use common::profile::Original;
    use common::{Domain, Method};

    let dir = TempDir::new("replay-networks");
    for (name, domain, method) in [
        (
            "team_patrol-MT2-h1gauss-o59",
            Domain::TeamPatrol,
            Method::Mt,
        ),
        (
            "dual_task-2M-h1gauss-o35",
            Domain::DualTask,
            Method::TwoModules,
        ),
    ] {
        let file = repo().join(format!("common/tests/golden/{name}.json"));
        let genome = Genome::from_json(&read(&file), &GenomeLimits::default()).unwrap();
        // What the drawings must hold, from the evaluation core itself.
        let minds = build_minds::<Original>(&genome, domain, method);
        let brains: Vec<(usize, usize)> = minds
            .iter()
            .flat_map(|m| &m.brains)
            .map(|b| (b.input_count() + b.target_count(), b.links()))
            .collect();
        let cppn = (genome.neurons().len(), genome.links().len());

        let page = dir.join(&format!("{name}.html"));
        let svgs = dir.join(name);
        ok(&run(
            "master",
            &[
                "replay",
                "--genome",
                file.to_str().unwrap(),
                "--domain",
                domain.as_str(),
                "--method",
                method.as_str(),
                "--profile",
                "original",
                "--out",
                page.to_str().unwrap(),
                "--svg",
                svgs.to_str().unwrap(),
            ],
        ));
        let (dom, console) = browse(&page, None);
        assert!(console.is_empty(), "{name}: console messages: {console:#?}");
        assert!(dom.contains("data-selftest=\"ok\""), "{name}");
        assert_eq!(
            drawn(&dom, "class=\"cppn\""),
            vec![cppn],
            "{name}: the CPPN"
        );
        assert_eq!(
            drawn(&dom, "class=\"brainbox"),
            brains,
            "{name}: the brains"
        );
        let changes: usize = dom
            .split("data-activation-changes=\"")
            .nth(1)
            .and_then(|s| s.split('"').next())
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| panic!("{name}: no activation count"));
        assert!(changes >= 10, "{name}: activations changed {changes} times");
        assert!(
            dom.contains("class=\"brainbox acting\""),
            "{name}: an acting brain"
        );
        assert_eq!(
            dom.contains("<div id=\"prefs\">preference outputs:"),
            method.has_preference(),
            "{name}: preferences shown for preference methods only"
        );

        // The same drawings as standalone files.
        assert_eq!(
            drawn(&read(&svgs.join("cppn.svg")), "class=\"cppn\""),
            vec![cppn]
        );
        let several = minds.len() > 1;
        let mut k = 0;
        for (r, m) in minds.iter().enumerate() {
            for b in 0..m.brains.len() {
                let f = if several {
                    format!("robot-{r}-brain-{b}.svg")
                } else {
                    format!("brain-{b}.svg")
                };
                assert_eq!(
                    drawn(&read(&svgs.join(&f)), "class=\"brain\""),
                    vec![brains[k]],
                    "{name}: {f}"
                );
                k += 1;
            }
        }
    }
}

/// The attribute `name="..."` of the first element that has it.
fn attribute(dom: &str, name: &str) -> Option<String> {
    let rest = dom.split(&format!("{name}=\"")).nth(1)?;
    rest.split('"').next().map(str::to_string)
}

/// A raw HTTP/1.1 request to the live page: the status line.
fn http_status(port: u16, method: &str, path: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out.lines().next().unwrap_or_default().to_string()
}

#[test]
fn the_live_page_shows_a_serving_masters_runs_advancing() {
    let dir = TempDir::new("live");
    let db = dir.join("live.sqlite");
    let (port, live) = (free_port(), free_port());
    let live_addr = format!("127.0.0.1:{live}");
    let mut master = start_master(&dir, port, &db, &["--live", &live_addr], "master.log");
    let url = format!("http://{live_addr}/");
    // Before any experiment: the page says so, without an error.
    let (dom, console) = browse_url(&url, None);
    assert!(console.is_empty(), "{console:#?}");
    assert_eq!(attribute(&dom, "data-ready").as_deref(), Some("1"), "{dom}");
    assert!(dom.contains("no worker connected"), "{dom}");

    let toml = dir.join("live.toml");
    std::fs::write(
        &toml,
        "name = \"live\"\nseed = 4\ndomains = [\"dual_task\"]\nmethods = [\"1M\", \"MMD\"]\n\
         runs = 1\ngenerations = 400\npopulation = 60\n",
    )
    .unwrap();
    let addr = format!("http://127.0.0.1:{port}");
    ok(&run(
        "master",
        &["submit", toml.to_str().unwrap(), "--addr", &addr],
    ));
    let mut worker = start_worker(&dir, port, "w1", &[]);
    let generations = |dom: &str| -> u64 {
        attribute(dom, "data-generations")
            .and_then(|g| g.parse().ok())
            .unwrap_or_else(|| panic!("no generation count in {dom}"))
    };
    wait_until(Duration::from_secs(60), "a stored generation", || {
        max_generation(&db) >= 2
    });
    let (first, console) = browse_url(&url, None);
    assert!(console.is_empty(), "{console:#?}");
    let g1 = generations(&first);
    assert!(g1 >= 2, "{first}");
    assert!(
        first.contains("<td class=\"l\">live</td>"),
        "the experiment is listed"
    );
    assert!(first.contains("<tr data-run=\"1\">"), "run 1 is listed");
    assert!(
        first.contains("class=\"curve\" data-domain=\"dual_task\""),
        "the fitness curves"
    );
    assert!(first.contains(">w1</td>"), "the worker is listed");
    wait_until(Duration::from_secs(60), "more generations", || {
        u64::from(max_generation(&db)) > g1
    });
    let (second, _) = browse_url(&url, None);
    let g2 = generations(&second);
    assert!(g2 > g1, "the page shows {g1} then {g2} generations");
    // Run 1's generation cell advanced too.
    let cell = |dom: &str| -> u32 {
        dom.split("<tr data-run=\"1\">")
            .nth(1)
            .and_then(|r| r.split("<td class=\"generation\">").nth(1))
            .and_then(|c| c.split('<').next())
            .and_then(|c| c.parse().ok())
            .expect("run 1's generation")
    };
    assert!(cell(&second) >= cell(&first));

    // Read-only: nothing but GET is served, and only the two routes.
    assert!(http_status(live, "GET", "/").contains("200"));
    assert!(http_status(live, "GET", "/live.json").contains("200"));
    for method in ["POST", "PUT", "DELETE"] {
        let status = http_status(live, method, "/");
        assert!(status.contains("405"), "{method}: {status}");
    }
    assert!(http_status(live, "GET", "/control").contains("404"));
    assert!(http_status(live, "GET", "/live.json?experiment=x").contains("400"));
    assert!(http_status(live, "GET", "/live.json?experiment=99").contains("404"));
    worker.kill();
    master.kill();
}
