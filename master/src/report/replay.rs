//! `master replay`: one self-contained HTML page that animates a genome's
//! episode (walls, waypoints, robots coloured by acting brain, rangefinder
//! rays) with play/pause and a time slider. The episode is re-simulated
//! here with the exact evaluation, so the page shows what was scored.
//!
//! Beside the arena, the genome's CPPN and each robot's substrate brains
//! ([`super::network`]): the acting brain is outlined in its robot's
//! colour and its neurons coloured by their activation at the current
//! step; preference methods show every brain's preference output.
//!
//! Opened with `#selftest`, the page draws every step of every environment
//! once, counts the neurons whose colour changed from one step to the next
//! (`data-activation-changes`) and marks `<body data-selftest="ok">` (the
//! headless-browser test).

use std::fmt::Write as _;

use common::evaluate::{EvalError, Evaluation};
use common::genome::Genome;
use common::inspect::{NetworkView, trace};
use common::{Domain, Method, ProfileKind};

use super::html::escape;
use super::network::{brain_svg, cppn_svg};

/// An activation rounded to 3 decimals: a thousandth of the colour scale,
/// and a third of the page's size.
fn milli(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// The drawings: the CPPN, and per robot a box per brain.
fn networks(net: &NetworkView) -> (String, String) {
    let cppn = cppn_svg(&net.cppn, "CPPN");
    let mut brains = String::new();
    let several = net.robots.len() > 1;
    for (r, robot) in net.robots.iter().enumerate() {
        let _ = write!(brains, "<div class=\"robot\" data-robot=\"{r}\">");
        for (b, view) in robot.iter().enumerate() {
            let title = if several {
                format!("robot {r}, brain {b}")
            } else {
                format!("brain {b}")
            };
            let _ = write!(
                brains,
                "<div class=\"brainbox\" data-brain=\"{b}\">{}</div>",
                brain_svg(view, &title)
            );
        }
        brains.push_str("</div>");
    }
    (cppn, brains)
}

/// What the page is titled with.
#[derive(Debug, Clone)]
pub struct ReplayLabel {
    /// Heading, e.g. "run 12, generation 80".
    pub title: String,
}

/// A rendered replay.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The page.
    pub page: String,
    /// The evaluation it shows.
    pub evaluation: Evaluation,
    /// The genome's networks.
    pub network: NetworkView,
}

impl Replay {
    /// The drawings as standalone SVG files: `(file name, SVG)`, the CPPN
    /// as `cppn.svg` and each brain as `brain-<b>.svg`, or
    /// `robot-<r>-brain-<b>.svg` where robots differ (team patrol).
    pub fn drawings(&self) -> Vec<(String, String)> {
        let net = &self.network;
        let mut files = vec![("cppn.svg".to_string(), cppn_svg(&net.cppn, "CPPN"))];
        let several = net.robots.len() > 1;
        for (r, robot) in net.robots.iter().enumerate() {
            for (b, view) in robot.iter().enumerate() {
                let (name, title) = if several {
                    (
                        format!("robot-{r}-brain-{b}.svg"),
                        format!("robot {r}, brain {b}"),
                    )
                } else {
                    (format!("brain-{b}.svg"), format!("brain {b}"))
                };
                files.push((name, brain_svg(view, &title)));
            }
        }
        files
    }
}

/// Simulates the genome and renders the page.
pub fn replay_page(
    genome: &Genome,
    domain: Domain,
    method: Method,
    profile: ProfileKind,
    label: &ReplayLabel,
) -> Result<Replay, EvalError> {
    let (net, traced) = trace(genome, domain, method, profile)?;
    let eval = traced.evaluation;
    let scenes = common::scene::scene(domain, profile);
    let envs: Vec<serde_json::Value> = scenes
        .iter()
        .zip(&eval.envs)
        .zip(&traced.steps)
        .map(|((scene, env), acts)| {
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
            // Per step, per robot: [acting brain, its neuron values,
            // every brain's preference].
            let acts: Vec<serde_json::Value> = acts
                .iter()
                .map(|robots| {
                    serde_json::Value::Array(
                        robots
                            .iter()
                            .map(|a| {
                                let values: Vec<f64> =
                                    a.values.iter().copied().map(milli).collect();
                                let prefs: Vec<f64> =
                                    a.preferences.iter().copied().map(milli).collect();
                                serde_json::json!([a.brain, values, prefs])
                            })
                            .collect(),
                    )
                })
                .collect();
            serde_json::json!({
                "scene": scene,
                "score": env.score,
                "steps": steps,
                "acts": acts,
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
    let (cppn, brains) = networks(&net);
    let page = TEMPLATE
        .replace("{{TITLE}}", &escape(&label.title))
        .replace("{{CPPN}}", &cppn)
        .replace("{{BRAINS}}", &brains)
        .replace("{{DATA}}", &json);
    Ok(Replay {
        page,
        evaluation: eval,
        network: net,
    })
}

const TEMPLATE: &str = r##"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{{TITLE}}</title>
<style>
body{font-family:sans-serif;margin:1em;color:#222}
#bar{display:flex;gap:0.6em;align-items:center;flex-wrap:wrap;margin:0.5em 0}
#slider{width:420px}canvas{border:1px solid #aaa;background:#fff}
.key{display:inline-block;width:0.9em;height:0.9em;margin:0 3px 0 10px;border-radius:50%}
#main{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
#nets{max-width:800px}#nets h3{margin:0.3em 0;font-size:1em}
.robot{display:flex;flex-wrap:wrap;gap:6px}.brainbox{border:3px solid transparent;border-radius:4px;opacity:0.45}
.brainbox.acting{opacity:1}#prefs{font-size:0.85em;margin:0.3em 0}
.pref{display:inline-block;height:0.8em;vertical-align:middle;margin:0 4px}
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
<div id="main">
<div><canvas id="view" width="720" height="720"></canvas>
<div id="legend"></div></div>
<div id="nets">
<h3>Brains <select id="robot"></select> <small>(acting brain outlined; neurons coloured by activation, white 0 to orange 1)</small></h3>
<div id="prefs"></div>
<div id="brains">{{BRAINS}}</div>
<h3>CPPN</h3>
<div id="cppn">{{CPPN}}</div>
</div>
</div>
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
  drawBrains();
}
function heat(v) {
  const t = Math.max(0, Math.min(1, v));
  return `rgb(255,${Math.round(255 - 96 * t)},${Math.round(255 - 255 * t)})`;
}
let robot = 0;
const robots = document.querySelectorAll(".robot");
robots.forEach((el, r) => { const o = document.createElement("option"); o.value = r;
  o.textContent = `robot ${r}`; $("robot").appendChild(o); });
if (robots.length < 2) $("robot").style.display = "none";
function showRobot() {
  robots.forEach((el, r) => { el.style.display = r === robot ? "flex" : "none"; });
}
$("robot").onchange = ev => { robot = +ev.target.value; showRobot(); draw(); };
// Colours the selected robot's acting brain by its neuron values at the
// current step; the other brains are dimmed and keep their last colours.
function drawBrains() {
  const e = D.envs[env];
  if (!e.acts || e.acts.length === 0) return;
  const a = e.acts[Math.min(step, e.acts.length - 1)][robot];
  if (!a) return;
  const [brain, values, prefs] = a;
  const boxes = robots[robot].querySelectorAll(".brainbox");
  boxes.forEach((box, b) => {
    const on = b === brain;
    box.classList.toggle("acting", on);
    box.style.borderColor = on ? colour(b) : "transparent";
    if (on) box.querySelectorAll("circle.neuron").forEach(c => {
      c.setAttribute("fill", heat(values[+c.dataset.k]));
    });
  });
  $("prefs").innerHTML = prefs.length === 0 ? "" : "preference outputs: " + prefs.map((p, b) =>
    `<span class="key" style="background:${colour(b)}"></span>${p.toFixed(3)}` +
    `<span class="pref" style="width:${Math.round(60 * p)}px;background:${colour(b)}"></span>`).join("");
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
showRobot();
selectEnv(0);
// "#selftest": draw every step of every environment once for every robot,
// counting neuron colours that change from one step to the next, then
// stop half way through the first (what the headless-browser test looks at).
if (location.hash === "#selftest") {
  playing = false;
  let changes = 0;
  const fills = () => Array.from(document.querySelectorAll(".brainbox.acting circle.neuron"),
    c => c.getAttribute("fill")).join(" ");
  robots.forEach((el, r) => {
    robot = r; showRobot();
    D.envs.forEach((e, i) => {
      selectEnv(i);
      let before = fills();
      for (step = 0; step < e.steps.length; step++) {
        // The arena once (robot 0's pass), the brains for every robot.
        if (r === 0) draw(); else drawBrains();
        const now = fills();
        if (now !== before) changes++;
        before = now;
      }
    });
  });
  robot = 0; showRobot();
  selectEnv(0); step = Math.floor(D.envs[0].steps.length / 2); draw();
  document.body.dataset.activationChanges = changes;
  document.body.dataset.selftest = "ok";
}
document.body.dataset.ready = "1";
requestAnimationFrame(tick);
</script></body></html>
"##;
