//! `master replay`: one self-contained HTML page that animates a genome's
//! episode (walls, waypoints, robots coloured by acting brain, rangefinder
//! rays) with play/pause and a time slider. The episode is re-simulated
//! here with the exact evaluation, so the page shows what was scored.
//!
//! Opened with `#selftest`, the page draws every step of every environment
//! once and marks `<body data-selftest="ok">` (the headless-browser test).

use common::evaluate::{EvalError, Evaluation, evaluate};
use common::genome::Genome;
use common::{Domain, Method, ProfileKind};

use super::html::escape;

/// What the page is titled with.
#[derive(Debug, Clone)]
pub struct ReplayLabel {
    /// Heading, e.g. "run 12, generation 80".
    pub title: String,
}

/// Simulates the genome and renders the page.
pub fn replay_page(
    genome: &Genome,
    domain: Domain,
    method: Method,
    profile: ProfileKind,
    label: &ReplayLabel,
) -> Result<(String, Evaluation), EvalError> {
    let eval = evaluate(genome, domain, method, profile, true)?;
    let scenes = common::scene::scene(domain, profile);
    let envs: Vec<serde_json::Value> = scenes
        .iter()
        .zip(&eval.envs)
        .map(|(scene, env)| {
            // Poses rounded to 0.01 units: a tenth of a pixel at any zoom
            // the page offers, and a third of the file size.
            let steps: Vec<serde_json::Value> = env
                .trajectory
                .as_deref()
                .unwrap_or_default()
                .iter()
                .map(|s| {
                    let poses: Vec<[f64; 3]> = s
                        .poses
                        .iter()
                        .map(|p| {
                            [
                                (p[0] * 100.0).round() / 100.0,
                                (p[1] * 100.0).round() / 100.0,
                                (p[2] * 1000.0).round() / 1000.0,
                            ]
                        })
                        .collect();
                    serde_json::json!([poses, s.brains])
                })
                .collect();
            serde_json::json!({
                "scene": scene,
                "score": env.score,
                "steps": steps,
            })
        })
        .collect();
    let brains = eval.brain_steps.iter().map(Vec::len).max().unwrap_or(1);
    let data = serde_json::json!({
        "title": label.title,
        "domain": domain.as_str(),
        "method": method.as_str(),
        "profile": profile.to_string(),
        "fitness": eval.fitness,
        "brains": brains,
        "brain_steps": eval.brain_steps,
        "envs": envs,
    });
    // `</` cannot end the script element early: JSON escapes it.
    let json = data.to_string().replace("</", "<\\/");
    let page = TEMPLATE
        .replace("{{TITLE}}", &escape(&label.title))
        .replace("{{DATA}}", &json);
    Ok((page, eval))
}

const TEMPLATE: &str = r##"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{TITLE}}</title>
<style>
body{font-family:sans-serif;margin:1em;color:#222}
#bar{display:flex;gap:0.6em;align-items:center;flex-wrap:wrap;margin:0.5em 0}
#slider{width:420px}canvas{border:1px solid #aaa;background:#fff}
.key{display:inline-block;width:0.9em;height:0.9em;margin:0 3px 0 10px;border-radius:50%}
</style></head><body>
<h2 id="title"></h2>
<div id="info"></div>
<div id="bar">
<select id="env"></select>
<button id="play">pause</button>
<input id="slider" type="range" min="0" value="0">
<span id="step"></span>
<label>speed <select id="speed"><option>1</option><option selected>2</option><option>5</option><option>10</option></select></label>
<label><input id="rays" type="checkbox" checked> rays</label>
<label><input id="trail" type="checkbox" checked> trail</label>
</div>
<canvas id="view" width="720" height="720"></canvas>
<div id="legend"></div>
<script id="episode" type="application/json">{{DATA}}</script>
<script>
"use strict";
const D = JSON.parse(document.getElementById("episode").textContent);
const PALETTE = ["#0072b2","#e69f00","#009e73","#cc79a7","#d55e00","#56b4e9","#f0e442","#000000"];
const colour = b => PALETTE[b % PALETTE.length];
const WALL = "#2b3f55";
const $ = id => document.getElementById(id);
const canvas = $("view"), ctx = canvas.getContext("2d");
let env = 0, step = 0, playing = true, last = 0;
$("title").textContent = D.title;
$("info").textContent = `${D.domain}, ${D.method}, ${D.profile} profile: fitness ${D.fitness}` +
  ` (per environment: ${D.envs.map(e => e.score.toFixed(4)).join(", ")})`;
D.envs.forEach((e, i) => { const o = document.createElement("option"); o.value = i;
  o.textContent = `${e.scene.name} (${e.steps.length} steps)`; $("env").appendChild(o); });
let legend = "acting brain:";
for (let b = 0; b < D.brains; b++) {
  const used = D.brain_steps.reduce((s, r) => s + (r[b] || 0), 0);
  legend += `<span class="key" style="background:${colour(b)}"></span>brain ${b} (${used} steps)`;
}
$("legend").innerHTML = legend;
function view(e) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  const add = (x, y) => { x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y); };
  e.scene.walls.forEach(w => { add(w[0], w[1]); add(w[2], w[3]); });
  e.scene.marks.forEach(m => add(m.at[0], m.at[1]));
  e.steps.forEach(s => s[0].forEach(p => add(p[0], p[1])));
  const pad = e.scene.ray_range + 10;
  x0 -= pad; y0 -= pad; x1 += pad; y1 += pad;
  const k = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
  return { k, x0, y0 };
}
function hit(walls, px, py, qx, qy, range) {
  let best = range;
  for (const w of walls) {
    const ax = w[0], ay = w[1], bx = w[2], by = w[3];
    const bot = (bx - ax) * (qy - py) - (by - ay) * (qx - px);
    if (bot === 0) continue;
    const r = ((ay - py) * (qx - px) - (ax - px) * (qy - py)) / bot;
    const s = ((ay - py) * (bx - ax) - (ax - px) * (by - ay)) / bot;
    if (r > 0 && r < 1 && s > 0 && s < 1) {
      const hx = ax + r * (bx - ax), hy = ay + r * (by - ay);
      best = Math.min(best, Math.hypot(hx - px, hy - py));
    }
  }
  return best;
}
function draw() {
  const e = D.envs[env], sc = e.scene, v = view(e);
  const X = x => (x - v.x0) * v.k, Y = y => (y - v.y0) * v.k;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.lineCap = "round";
  ctx.strokeStyle = WALL; ctx.lineWidth = 3;
  sc.walls.forEach(w => { ctx.beginPath(); ctx.moveTo(X(w[0]), Y(w[1])); ctx.lineTo(X(w[2]), Y(w[3])); ctx.stroke(); });
  ctx.font = "11px sans-serif";
  sc.marks.forEach(m => {
    ctx.beginPath(); ctx.arc(X(m.at[0]), Y(m.at[1]), m.radius * v.k, 0, 2 * Math.PI);
    ctx.fillStyle = "rgba(0,160,0,0.15)"; ctx.fill(); ctx.strokeStyle = "#2a8a2a"; ctx.lineWidth = 1; ctx.stroke();
    ctx.fillStyle = "#2a6a2a"; ctx.fillText(m.label, X(m.at[0]) + 4, Y(m.at[1]) - 4);
  });
  if (e.steps.length === 0) return;
  const s = e.steps[Math.min(step, e.steps.length - 1)];
  if ($("trail").checked) {
    for (let r = 0; r < s[0].length; r++) {
      ctx.lineWidth = 1.5;
      for (let t = 1; t <= step && t < e.steps.length; t++) {
        const a = e.steps[t - 1][0][r], b = e.steps[t][0][r];
        ctx.strokeStyle = colour(e.steps[t][1][r]); ctx.globalAlpha = 0.45;
        ctx.beginPath(); ctx.moveTo(X(a[0]), Y(a[1])); ctx.lineTo(X(b[0]), Y(b[1])); ctx.stroke();
      }
      ctx.globalAlpha = 1;
    }
  }
  s[0].forEach((p, r) => {
    const [x, y, h] = p, c = colour(s[1][r]);
    if ($("rays").checked) {
      ctx.strokeStyle = "rgba(200,0,0,0.55)"; ctx.lineWidth = 1;
      sc.ray_angles.forEach(a => {
        const t = h + a, qx = x + Math.cos(t) * sc.ray_range, qy = y + Math.sin(t) * sc.ray_range;
        const d = hit(sc.walls, x, y, qx, qy, sc.ray_range);
        ctx.beginPath(); ctx.moveTo(X(x), Y(y)); ctx.lineTo(X(x + Math.cos(t) * d), Y(y + Math.sin(t) * d)); ctx.stroke();
      });
    }
    ctx.beginPath(); ctx.arc(X(x), Y(y), sc.robot_radius * v.k, 0, 2 * Math.PI);
    ctx.fillStyle = c; ctx.fill(); ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke();
    ctx.beginPath(); ctx.moveTo(X(x), Y(y));
    ctx.lineTo(X(x + Math.cos(h) * sc.robot_radius * 1.6), Y(y + Math.sin(h) * sc.robot_radius * 1.6));
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2; ctx.stroke();
  });
  $("step").textContent = `step ${step + 1} / ${e.steps.length}, brains ${s[1].join(", ")}`;
  $("slider").value = step;
}
function selectEnv(i) {
  env = i; step = 0; $("slider").max = Math.max(0, D.envs[env].steps.length - 1); draw();
}
$("env").onchange = ev => selectEnv(+ev.target.value);
$("slider").oninput = ev => { step = +ev.target.value; draw(); };
$("play").onclick = () => { playing = !playing; $("play").textContent = playing ? "pause" : "play"; };
$("rays").onchange = draw; $("trail").onchange = draw;
function tick(now) {
  if (playing && now - last > 33) {
    last = now;
    const n = D.envs[env].steps.length;
    step = Math.min(step + +$("speed").value, n - 1);
    if (step >= n - 1) { playing = false; $("play").textContent = "play"; }
    draw();
  }
  requestAnimationFrame(tick);
}
selectEnv(0);
// "#selftest": draw every step of every environment once, then stop half
// way through the first (what the headless-browser test looks at).
if (location.hash === "#selftest") {
  playing = false;
  D.envs.forEach((e, i) => { selectEnv(i); for (step = 0; step < e.steps.length; step++) draw(); });
  selectEnv(0); step = Math.floor(D.envs[0].steps.length / 2); draw();
  document.body.dataset.selftest = "ok";
}
document.body.dataset.ready = "1";
requestAnimationFrame(tick);
</script></body></html>
"##;
