//! The live page (`master serve --live ADDR`): a read-only HTTP view of the serving master, experiments, runs, workers, evaluations/s and the fitness curves so far, refreshing itself.
//!
//! Two GET routes and nothing else: `/` is one self-contained page (no
//! external resources, like the replay and the report) that fetches
//! `/live.json` every two seconds. Like the read-only gRPC calls it needs
//! no token, and nothing on it can change state: any other method is
//! refused by the router (405).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Router;
use axum::extract::{Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use serde::Deserialize;
use serde_json::{Value, json};
use tokio::net::TcpListener;

use common::Domain;

use super::Master;
use crate::report::analysis::fitness_curves;
use crate::report::data::RunData;
use crate::report::plot::colour;
use crate::run::GenerationStats;
use crate::store::RunRow;

/// How often the curves of an experiment are recomputed at most (they
/// read every stored generation's champion fitness of its runs).
const CURVES_EVERY: Duration = Duration::from_secs(2);
/// ...and never more often than this many times their last computation's
/// time apart, so that a page left open on a large experiment costs the
/// master at most a tenth of a core.
const CURVES_DUTY: u32 = 10;

/// Runs the live page on `listener` until `shutdown` completes.
pub async fn serve_live(
    master: Arc<Master>,
    listener: TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let state = Live {
        master,
        curves: Arc::new(Mutex::new(None)),
    };
    let app = Router::new()
        .route("/", get(page))
        .route("/live.json", get(data))
        .with_state(state);
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await
}

#[derive(Clone)]
struct Live {
    master: Arc<Master>,
    /// (experiment, generations stored, when, the curves JSON).
    curves: Arc<Mutex<Option<CurvesCache>>>,
}

struct CurvesCache {
    experiment: u64,
    generations: u64,
    at: Instant,
    took: Duration,
    json: Value,
    /// Per run, its champion fitness by generation so far (only newer
    /// generations are read at each refresh).
    fitness: std::collections::HashMap<u64, Vec<(u32, f64)>>,
}

#[derive(Debug, Deserialize)]
struct Which {
    /// The experiment whose curves to draw (default: the newest).
    experiment: Option<u64>,
}

async fn page() -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        PAGE,
    )
}

async fn data(State(live): State<Live>, Query(which): Query<Which>) -> Response {
    match tokio::task::spawn_blocking(move || snapshot(&live, which.experiment)).await {
        Ok(Ok(v)) => (
            [
                (header::CONTENT_TYPE, "application/json"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            v.to_string(),
        )
            .into_response(),
        Ok(Err((status, e))) => (status, e).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// What the page shows, read from the store and the scheduler.
fn snapshot(live: &Live, asked: Option<u64>) -> Result<Value, (StatusCode, String)> {
    let m = &live.master;
    let internal = |e: String| (StatusCode::INTERNAL_SERVER_ERROR, e);
    let experiments = m.store.experiments().map_err(|e| internal(e.to_string()))?;
    if let Some(id) = asked
        && !experiments.iter().any(|e| e.id == id)
    {
        return Err((StatusCode::NOT_FOUND, format!("no experiment {id}")));
    }
    let chosen = asked.or_else(|| experiments.iter().map(|e| e.id).max());
    let runs = m.store.runs(None).map_err(|e| internal(e.to_string()))?;
    let (workers, busy): (Vec<Value>, Vec<u32>) = {
        let s = m.sched.lock().expect("scheduler lock");
        let workers = s
            .workers()
            .map(|w| {
                let info = crate::wire::worker_to_wire(w, s.worker_leases(w.id));
                json!({
                    "name": info.name,
                    "slots": info.slots,
                    "live_leases": info.live_leases,
                    "evaluations": info.evaluations,
                    "evaluations_per_second": info.evaluations_per_second,
                })
            })
            .collect();
        let busy = runs.iter().map(|r| s.workers_busy(r.id) as u32).collect();
        (workers, busy)
    };
    let run_json: Vec<Value> = runs
        .iter()
        .zip(&busy)
        .map(|(r, busy)| {
            json!({
                "id": r.id,
                "experiment": r.experiment_id,
                "domain": r.plan.domain.as_str(),
                "method": r.plan.method.as_str(),
                "replicate": r.plan.replicate,
                "state": r.state.as_str(),
                "generation": r.generation,
                "generations": r.plan.generations,
                "best_fitness": r.best_fitness,
                "species": r.last.as_ref().map_or(0, |g| g.species),
                "evaluations": r.evaluations,
                "workers_busy": busy,
            })
        })
        .collect();
    let curves = match chosen {
        Some(id) => {
            let stored: u64 = runs
                .iter()
                .filter(|r| r.experiment_id == id)
                .map(|r| u64::from(r.generation))
                .sum();
            let name = experiments
                .iter()
                .find(|e| e.id == id)
                .map_or("", |e| e.name.as_str());
            curves(live, id, name, &runs, stored).map_err(internal)?
        }
        None => Value::Null,
    };
    Ok(json!({
        "fingerprint": m.fingerprint,
        "version": env!("CARGO_PKG_VERSION"),
        "experiments": experiments.iter().map(|e| json!({
            "id": e.id, "name": e.name, "runs_total": e.runs_total, "runs_done": e.runs_done,
            "cancelled": e.cancelled,
        })).collect::<Vec<_>>(),
        "experiment": chosen,
        "runs": run_json,
        "evaluations": runs.iter().map(|r| r.evaluations).sum::<u64>(),
        "evaluations_per_second": workers
            .iter()
            .filter_map(|w| w["evaluations_per_second"].as_f64())
            .sum::<f64>(),
        "workers": workers,
        "curves": curves,
    }))
}

/// Mean champion fitness per method and domain of one experiment, cached
/// until its runs store more generations and [`CURVES_EVERY`] has passed.
fn curves(live: &Live, id: u64, name: &str, runs: &[RunRow], stored: u64) -> Result<Value, String> {
    let mut cache = live.curves.lock().expect("curves lock");
    if let Some(c) = cache.as_ref()
        && c.experiment == id
        && (c.generations == stored || c.at.elapsed() < CURVES_EVERY.max(c.took * CURVES_DUTY))
    {
        return Ok(c.json.clone());
    }
    let started = Instant::now();
    let mut fitness = match cache.take() {
        Some(c) if c.experiment == id => c.fitness,
        _ => Default::default(),
    };
    let mut data = Vec::new();
    for r in runs.iter().filter(|r| r.experiment_id == id) {
        let known = fitness.entry(r.id).or_default();
        let after = known.last().map_or(0, |&(g, _)| g);
        known.extend(
            live.master
                .store
                .champion_fitness_after(r.id, after)
                .map_err(|e| e.to_string())?,
        );
        data.push(RunData::of_row(
            r,
            known
                .iter()
                .map(|&(generation, champion_fitness)| GenerationStats {
                    generation,
                    champion_fitness,
                    best_fitness: 0.0,
                    mean_fitness: 0.0,
                    species: 0,
                    champion_modules: 0,
                    champion_brains_used: 0,
                    evaluations: 0,
                    champion_neurons: 0,
                    champion_links: 0,
                    species_sizes: Vec::new(),
                })
                .collect(),
            None,
        ));
    }
    let mut domains_seen: Vec<Domain> = data.iter().map(|r| r.domain).collect();
    domains_seen.sort_by_key(|d| Domain::ALL.iter().position(|x| x == d));
    domains_seen.dedup();
    let domains: Vec<Value> = domains_seen
        .iter()
        .map(|&domain| {
            let curves = fitness_curves(&data, domain);
            json!({
                "domain": domain.as_str(),
                "methods": curves.iter().map(|c| {
                    let col = colour(c.method);
                    json!({
                        "method": c.method.as_str(),
                        "colour": format!("rgb({},{},{})", col.0, col.1, col.2),
                        "runs": c.points.first().map_or(0, |p| p.n),
                        "points": c.points.iter().map(|p| [f64::from(p.generation), p.mean]).collect::<Vec<_>>(),
                    })
                }).collect::<Vec<_>>(),
            })
        })
        .collect();
    let json = json!({ "experiment": id, "name": name, "domains": domains });
    *cache = Some(CurvesCache {
        experiment: id,
        generations: stored,
        at: Instant::now(),
        took: started.elapsed(),
        json: json.clone(),
        fitness,
    });
    Ok(json)
}

const PAGE: &str = r##"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>MB-HyperNEAT master</title>
<style>
body{font-family:sans-serif;margin:1em 2em;color:#222}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:2px 7px;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}#status{color:#666}
.bar{display:inline-block;height:0.7em;background:#0072b2;vertical-align:middle}
.panel{display:inline-block;vertical-align:top;margin:0 1em 1em 0}
h2{font-size:1.1em;border-bottom:1px solid #ccc;margin-top:1.5em}
</style></head><body>
<h1>MB-HyperNEAT master</h1>
<div id="status">connecting...</div>
<div id="summary"></div>
<h2>Fitness so far <select id="experiment"></select></h2>
<div id="curves"></div>
<h2>Workers</h2><div id="workers"></div>
<h2>Runs</h2><div id="runs"></div>
<script>
"use strict";
const $ = id => document.getElementById(id);
const esc = s => String(s).replace(/[&<>"']/g, c => ({"&":"&amp;","<":"&lt;",">":"&gt;","\"":"&quot;","'":"&#39;"})[c]);
let chosen = null;
$("experiment").onchange = ev => { chosen = +ev.target.value; refresh(); };
function table(head, rows) {
  return "<table><tr>" + head.map(h => `<th class="${h[1] || ""}">${esc(h[0])}</th>`).join("") + "</tr>" +
    rows.join("") + "</table>";
}
function rate(x) {
  if (!(x > 0)) return "-";
  return x >= 10 ? Math.round(x).toLocaleString("en-US") : x.toFixed(x >= 1 ? 1 : 2);
}
// One domain's curves as SVG: mean champion fitness per method.
function plot(d) {
  const W = 460, H = 260, L = 48, B = 30, T = 24, R = 10;
  const pts = d.methods.flatMap(m => m.points);
  if (pts.length === 0) return "";
  const g1 = Math.max(2, ...pts.map(p => p[0])), y0 = Math.min(...pts.map(p => p[1])),
        y1 = Math.max(...pts.map(p => p[1]));
  const pad = Math.max((y1 - y0) * 0.05, 1e-3), lo = Math.max(0, y0 - pad), hi = y1 + pad;
  const X = g => L + (W - L - R) * (g - 1) / (g1 - 1), Y = v => T + (H - T - B) * (hi - v) / (hi - lo);
  let s = `<svg class="curve" data-domain="${esc(d.domain)}" width="${W}" height="${H}" viewBox="0 0 ${W} ${H}">` +
    `<text x="${L}" y="16" font-size="13">${esc(d.domain)}</text>` +
    `<line x1="${L}" y1="${H - B}" x2="${W - R}" y2="${H - B}" stroke="#333"/>` +
    `<line x1="${L}" y1="${T}" x2="${L}" y2="${H - B}" stroke="#333"/>`;
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4;
    s += `<text x="${L - 4}" y="${Y(v) + 4}" font-size="10" text-anchor="end">${v.toFixed(hi - lo < 0.5 ? 3 : hi - lo < 5 ? 2 : 0)}</text>`;
  }
  s += `<text x="${W - R}" y="${H - 8}" font-size="10" text-anchor="end">generation ${g1}</text>`;
  d.methods.forEach((m, i) => {
    const line = m.points.map(p => `${X(p[0]).toFixed(1)},${Y(p[1]).toFixed(1)}`).join(" ");
    s += `<polyline fill="none" stroke="${m.colour}" stroke-width="2" points="${line}"/>` +
      `<text x="${L + 110 + 70 * i}" y="16" font-size="10" fill="${m.colour}">${esc(m.method)} (n=${m.runs})</text>`;
  });
  return s + "</svg>";
}
// Evaluations/s: the sum of the workers' rates as the master measures them.
function render(d, now) {
  const evals = d.evaluations, perSec = d.evaluations_per_second;
  const running = d.runs.filter(r => r.state === "running").length;
  $("status").textContent = `updated ${new Date(now).toLocaleTimeString()} · mbhyperneat ${d.version} · fingerprint ${d.fingerprint}`;
  const n = (k, what) => `<b>${k.toLocaleString("en-US")}</b> ${what}${k === 1 ? "" : "s"}`;
  $("summary").innerHTML = `<p>${n(d.experiments.length, "experiment")}, ${n(d.runs.length, "run")} ` +
    `(${running} running), ${n(d.workers.length, "worker")} with ${d.workers.reduce((s, w) => s + w.slots, 0)} slots, ` +
    `<b>${evals.toLocaleString("en-US")}</b> evaluations, <b id="rate">${rate(perSec)}</b> evaluations/s.</p>` +
    table([["experiment", "l"], ["name", "l"], ["runs"], ["done"]], d.experiments.map(e =>
      `<tr><td class="l">${e.id}</td><td class="l">${esc(e.name)}${e.cancelled ? " (cancelled)" : ""}</td>` +
      `<td>${e.runs_total}</td><td>${e.runs_done}</td></tr>`));
  const sel = $("experiment");
  if (sel.options.length !== d.experiments.length) {
    sel.innerHTML = d.experiments.map(e => `<option value="${e.id}">${e.id}: ${esc(e.name)}</option>`).join("");
  }
  if (d.experiment !== null) sel.value = d.experiment;
  $("curves").innerHTML = d.curves && d.curves.domains ?
    d.curves.domains.map(x => `<div class="panel">${plot(x)}</div>`).join("") : "<p>no generation yet</p>";
  $("workers").innerHTML = d.workers.length === 0 ? "<p>no worker connected</p>" :
    table([["worker", "l"], ["slots"], ["live leases"], ["evaluations"], ["evaluations/s"]], d.workers.map(w =>
      `<tr><td class="l">${esc(w.name)}</td><td>${w.slots}</td><td>${w.live_leases}</td>` +
      `<td>${w.evaluations}</td><td>${rate(w.evaluations_per_second)}</td></tr>`));
  // Running runs first, then the rest, newest first; at most 200 rows.
  const order = d.runs.slice().sort((a, b) => (a.state === "running" ? 0 : 1) - (b.state === "running" ? 0 : 1) || b.id - a.id);
  $("runs").innerHTML = table([["run", "l"], ["experiment"], ["domain", "l"], ["method", "l"], ["rep"], ["state", "l"],
      ["generation"], ["progress", "l"], ["best"], ["species"], ["workers"]],
    order.slice(0, 200).map(r => `<tr data-run="${r.id}"><td class="l">${r.id}</td><td>${r.experiment}</td>` +
      `<td class="l">${esc(r.domain)}</td><td class="l">${esc(r.method)}</td><td>${r.replicate}</td>` +
      `<td class="l">${esc(r.state)}</td><td class="generation">${r.generation}</td>` +
      `<td class="l"><span class="bar" style="width:${Math.round(80 * r.generation / Math.max(1, r.generations))}px"></span> ${r.generation}/${r.generations}</td>` +
      `<td>${r.best_fitness.toFixed(4)}</td><td>${r.species}</td><td>${r.workers_busy}</td></tr>`)) +
    (order.length > 200 ? `<p>${order.length - 200} more runs: <code>master status</code> lists every one.</p>` : "");
  document.body.dataset.generations = d.runs.reduce((s, r) => s + r.generation, 0);
  document.body.dataset.ready = "1";
}
async function refresh() {
  try {
    const q = chosen === null ? "" : `?experiment=${chosen}`;
    const r = await fetch("live.json" + q, { cache: "no-store" });
    if (!r.ok) throw new Error(`${r.status} ${await r.text()}`);
    render(await r.json(), Date.now());
  } catch (e) {
    $("status").textContent = `cannot reach the master (${e.message}); retrying`;
  }
}
refresh();
setInterval(refresh, 2000);
</script></body></html>
"##;
