//! Network drawings as standalone SVG: the CPPN (neurons by activation function, links by weight) and each substrate brain on its substrate coordinates.
//!
//! Hand-written SVG rather than plotters: these are graph drawings, not
//! charts, and the replay page animates them, so every neuron is a
//! `<circle class="neuron">` with a stable id and every link a
//! `<path class="link">`. Styles are attributes, so a file stands alone
//! (a paper's figure) and looks the same inside the page.

use std::fmt::Write;

use common::genome::{Activation, NeuronKind};
use common::inspect::{BrainView, CppnView, SubstrateRole};

use super::html::escape;

/// CPPN drawing size in pixels.
pub const CPPN_SIZE: (f64, f64) = (460.0, 340.0);
/// Brain drawing size in pixels.
pub const BRAIN_SIZE: (f64, f64) = (380.0, 300.0);
/// Positive weights.
const POSITIVE: &str = "#1f5fb4";
/// Negative weights.
const NEGATIVE: &str = "#c0392b";
/// Largest substrate weight or bias magnitude (`docs/spec/evolution.md` section 2).
const BRAIN_WEIGHT_MAX: f64 = common::substrate::WEIGHT_SCALE;

/// The fill of a CPPN neuron: by kind, and hidden ones by function.
pub fn cppn_fill(kind: NeuronKind, activation: Option<Activation>) -> &'static str {
    match (kind, activation) {
        (NeuronKind::Bias, _) => "#999999",
        (NeuronKind::Input, _) => "#ffffff",
        (_, Some(Activation::BipolarSigmoid)) => "#8fb8e8",
        (_, Some(Activation::Gaussian)) => "#8fd19e",
        (_, Some(Activation::Abs)) => "#f4c27a",
        (_, Some(Activation::Sine)) => "#c9a7e0",
        (_, None) => "#dddddd",
    }
}

fn stroke(weight: f64, max: f64) -> (&'static str, f64) {
    let colour = if weight < 0.0 { NEGATIVE } else { POSITIVE };
    (colour, 0.4 + 2.6 * (weight.abs() / max).min(1.0))
}

fn open(h: &mut String, (w, ht): (f64, f64), class: &str, title: &str) {
    let _ = write!(
        h,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"{class}\" width=\"{w}\" height=\"{ht}\" \
         viewBox=\"0 0 {w} {ht}\" font-family=\"sans-serif\"><title>{}</title>\
         <rect width=\"{w}\" height=\"{ht}\" fill=\"#ffffff\"/>",
        escape(title)
    );
}

/// The CPPN: inputs and bias on the bottom row, outputs on the top, hidden
/// neurons on the layers between (one above their deepest source); links
/// coloured by sign and as thick as their weight, disabled ones dashed,
/// links that go down or sideways (recurrent) curved.
pub fn cppn_svg(view: &CppnView, title: &str) -> String {
    let (w, ht) = CPPN_SIZE;
    let top = view.nodes.iter().map(|n| n.layer).max().unwrap_or(1).max(1);
    let mut pos = std::collections::HashMap::new();
    for layer in 0..=top {
        let row: Vec<&common::inspect::CppnNode> =
            view.nodes.iter().filter(|n| n.layer == layer).collect();
        let y = ht - 40.0 - (ht - 90.0) * f64::from(layer) / f64::from(top);
        for (i, n) in row.iter().enumerate() {
            let x = w * (i as f64 + 1.0) / (row.len() as f64 + 1.0);
            pos.insert(n.id, (x, y));
        }
    }
    // Links as thick as their weight relative to the genome's largest (the
    // weight range is a setting of the experiment).
    let heaviest = view
        .links
        .iter()
        .map(|l| l.weight.abs())
        .fold(f64::MIN_POSITIVE, f64::max);
    let mut h = String::new();
    open(&mut h, CPPN_SIZE, "cppn", title);
    let _ = write!(
        h,
        "<text x=\"8\" y=\"16\" font-size=\"13\">{}</text>",
        escape(title)
    );
    for l in &view.links {
        let (Some(&(x1, y1)), Some(&(x2, y2))) = (pos.get(&l.source), pos.get(&l.target)) else {
            continue;
        };
        let (colour, width) = stroke(l.weight, heaviest);
        let dash = if l.enabled {
            ""
        } else {
            " stroke-dasharray=\"4 3\""
        };
        let d = if l.source == l.target {
            format!("M{x1:.1},{y1:.1} c -18,-26 18,-26 0,0")
        } else if y2 < y1 {
            format!("M{x1:.1},{y1:.1} L{x2:.1},{y2:.1}")
        } else {
            // Recurrent: bow to the side so it does not hide a forward link.
            let (mx, my) = ((x1 + x2) / 2.0 + 30.0, (y1 + y2) / 2.0 - 20.0);
            format!("M{x1:.1},{y1:.1} Q{mx:.1},{my:.1} {x2:.1},{y2:.1}")
        };
        let _ = write!(
            h,
            "<path class=\"link\" data-source=\"{}\" data-target=\"{}\" d=\"{d}\" fill=\"none\" \
             stroke=\"{colour}\" stroke-width=\"{width:.2}\" stroke-opacity=\"0.75\"{dash}>\
             <title>{} -&gt; {}: {:.4}</title></path>",
            l.source, l.target, l.source, l.target, l.weight
        );
    }
    for n in &view.nodes {
        let Some(&(x, y)) = pos.get(&n.id) else {
            continue;
        };
        let _ = write!(
            h,
            "<circle class=\"neuron\" data-id=\"{}\" cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"11\" \
             fill=\"{}\" stroke=\"#333333\"><title>neuron {}: {}</title></circle>\
             <text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"9\" text-anchor=\"middle\">{}</text>",
            n.id,
            cppn_fill(n.kind, n.activation),
            n.id,
            escape(&n.label),
            y + 3.0,
            escape(&n.label)
        );
    }
    // Key.
    let mut x = 8.0;
    for (name, a) in [
        ("sigmoid", Activation::BipolarSigmoid),
        ("gaussian", Activation::Gaussian),
        ("abs", Activation::Abs),
        ("sine", Activation::Sine),
    ] {
        let _ = write!(
            h,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"5\" fill=\"{}\" stroke=\"#333333\"/>\
             <text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\">{name}</text>",
            x + 5.0,
            ht - 10.0,
            cppn_fill(NeuronKind::Hidden, Some(a)),
            x + 13.0,
            ht - 6.5
        );
        x += 70.0;
    }
    let _ = write!(
        h,
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" fill=\"{POSITIVE}\">+ weight</text>\
         <text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" fill=\"{NEGATIVE}\">- weight</text></svg>",
        x + 4.0,
        ht - 6.5,
        x + 60.0,
        ht - 6.5
    );
    h
}

/// Screen position of a substrate point: x in [-1, 1], y from the pie
/// slices (-1.2) at the bottom to the outputs (1) at the top.
fn place((w, ht): (f64, f64), x: f64, y: f64) -> (f64, f64) {
    let (x0, x1, y0, y1) = (-1.1, 1.1, -1.35, 1.15);
    (
        w * (x - x0) / (x1 - x0),
        32.0 + (ht - 44.0) * (y1 - y) / (y1 - y0),
    )
}

/// One substrate brain on its coordinates: inputs at the bottom, hidden in
/// the middle, outputs on top, the preference neuron just below them.
/// Links between neurons of one row (hidden to hidden) bow upwards; a
/// self-link is a loop. Neuron `k` (in [`BrainView`] order) is
/// `<circle class="neuron" data-k="k">`; the page colours it by activation.
pub fn brain_svg(view: &BrainView, title: &str) -> String {
    let size = BRAIN_SIZE;
    let at: Vec<(f64, f64)> = view.neurons.iter().map(|n| place(size, n.x, n.y)).collect();
    let mut h = String::new();
    open(&mut h, size, "brain", title);
    let _ = write!(
        h,
        "<text class=\"brain-title\" x=\"8\" y=\"16\" font-size=\"13\">{}</text>",
        escape(title)
    );
    for l in &view.links {
        let ((x1, y1), (x2, y2)) = (at[l.source], at[l.target]);
        let (colour, width) = stroke(l.weight, BRAIN_WEIGHT_MAX);
        let d = if l.source == l.target {
            format!("M{x1:.1},{y1:.1} c -14,-22 14,-22 0,0")
        } else if (y1 - y2).abs() < 1.0 {
            let (mx, my) = ((x1 + x2) / 2.0, y1 - 12.0 - 0.25 * (x2 - x1).abs());
            format!("M{x1:.1},{y1:.1} Q{mx:.1},{my:.1} {x2:.1},{y2:.1}")
        } else {
            format!("M{x1:.1},{y1:.1} L{x2:.1},{y2:.1}")
        };
        let _ = write!(
            h,
            "<path class=\"link\" d=\"{d}\" fill=\"none\" stroke=\"{colour}\" \
             stroke-width=\"{width:.2}\" stroke-opacity=\"0.6\"><title>{} -&gt; {}: {:.4}</title></path>",
            view.neurons[l.source].label, view.neurons[l.target].label, l.weight
        );
    }
    for (k, (n, &(x, y))) in view.neurons.iter().zip(&at).enumerate() {
        let bias = n.bias.map_or(String::new(), |b| format!(", bias {b:.4}"));
        let ring = match n.role {
            SubstrateRole::Preference => "#7a3e9d",
            _ => "#333333",
        };
        let _ = write!(
            h,
            "<circle class=\"neuron\" data-k=\"{k}\" cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"8\" \
             fill=\"#ffffff\" stroke=\"{ring}\" stroke-width=\"1.5\"><title>{}{bias}</title></circle>",
            escape(&n.label)
        );
        // The lowest row (pie slices) is labelled below, every other row above.
        let below = n.y < -1.1;
        let ty = if below { y + 19.0 } else { y - 11.0 };
        let _ = write!(
            h,
            "<text x=\"{x:.1}\" y=\"{ty:.1}\" font-size=\"8\" text-anchor=\"middle\" fill=\"#555555\">{}</text>",
            escape(&n.label)
        );
    }
    h.push_str("</svg>");
    h
}
