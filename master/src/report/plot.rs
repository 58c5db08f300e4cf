//! The report's figures as SVG (plotters, SVG backend): Figure 4's fitness
//! panels, species over generations, and the champions' complexity.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::analysis::{Curve, DomainAnalysis, MIN_BAND_RUNS, SpeciesRun, fitness_range};

/// Fitness figure size in pixels.
pub const SIZE: (u32, u32) = (760, 480);
/// Species figure size: the count on the left, sizes per method on the right.
pub const SPECIES_SIZE: (u32, u32) = (1000, 460);
/// Complexity figure size: neurons, links, modules side by side.
pub const COMPLEXITY_SIZE: (u32, u32) = (1000, 330);

/// One colour per method in the canonical order (1M, SPG, MT, 2M, 3M, MMP,
/// MMR, MMD): a qualitative palette that survives greyscale printing.
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(0, 114, 178),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(213, 94, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 30),
];

/// Colours of species in the stacked plot, cycled by species id (a
/// species keeps its colour for its whole life).
const SPECIES_PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of a method, shared by the figure and the HTML tables.
pub fn colour(method: common::Method) -> RGBColor {
    let i = common::Method::ALL
        .iter()
        .position(|m| *m == method)
        .unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

fn render(
    size: (u32, u32),
    what: &str,
    draw: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| format!("plotting {what}: {e}"))?;
        draw(&root).map_err(|e| format!("plotting {what}: {e}"))?;
        root.present()
            .map_err(|e| format!("plotting {what}: {e}"))?;
    }
    Ok(svg)
}

/// Whether the figures of these curves draw confidence bands: only when
/// every method has at least [`MIN_BAND_RUNS`] runs.
pub fn bands_drawn(curves: &[Curve]) -> bool {
    curves
        .iter()
        .all(|c| c.points.first().is_none_or(|p| p.n >= MIN_BAND_RUNS))
}

/// How one panel of method curves is drawn.
struct Panel<'a> {
    title: &'a str,
    y_desc: &'a str,
    curves: &'a [Curve],
    /// The values' range: the band is clipped to it, and the axis never
    /// leaves it.
    range: (f64, Option<f64>),
    legend: bool,
}

/// Renders one domain's fitness panel to an SVG string: mean champion
/// fitness per method, with 95% bands clipped to the domain's fitness
/// range when there are enough runs, the y-axis fitted to what is drawn.
pub fn fitness_svg(a: &DomainAnalysis, title: &str) -> Result<String, String> {
    let title = if bands_drawn(&a.curves) {
        title.to_string()
    } else {
        format!("{title}: means only (band needs {MIN_BAND_RUNS}+ runs)")
    };
    render(SIZE, a.domain.as_str(), |root| {
        panel(
            root,
            &Panel {
                title: &title,
                y_desc: "mean champion fitness",
                curves: &a.curves,
                range: fitness_range(a.domain),
                legend: true,
            },
        )
        .map_err(|e| e.to_string())
    })
}

/// The species figure of a domain: the mean species count per method, and
/// the species' sizes over the generations of one run per method, stacked
/// in species order (each band is one species; they sum to the population).
pub fn species_svg(a: &DomainAnalysis, title: &str) -> Result<String, String> {
    render(SPECIES_SIZE, a.domain.as_str(), |root| {
        let (left, right) = root.split_horizontally(SPECIES_SIZE.0 * 2 / 5);
        panel(
            &left,
            &Panel {
                title: &format!("{title}: species"),
                y_desc: "species (mean over runs)",
                curves: &a.species,
                range: (0.0, None),
                legend: true,
            },
        )
        .map_err(|e| e.to_string())?;
        let n = a.species_runs.len().max(1);
        let cols = n.min(4);
        let rows = n.div_ceil(cols);
        let cells = right.split_evenly((rows, cols));
        for (cell, run) in cells.iter().zip(&a.species_runs) {
            stacked(cell, run).map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

/// The complexity figure of a domain: the champion CPPN's neurons and
/// links, and its modules, mean over runs per method.
pub fn complexity_svg(a: &DomainAnalysis, title: &str) -> Result<String, String> {
    render(COMPLEXITY_SIZE, a.domain.as_str(), |root| {
        let parts = root.split_evenly((1, 3));
        let panels = [
            ("champion CPPN neurons", &a.neurons, true),
            ("champion CPPN links", &a.links, false),
            ("champion modules", &a.modules, false),
        ];
        for (area, (what, curves, legend)) in parts.iter().zip(panels) {
            panel(
                area,
                &Panel {
                    title: &format!("{title}: {what}"),
                    y_desc: what,
                    curves,
                    range: (0.0, None),
                    legend,
                },
            )
            .map_err(|e| e.to_string())?;
        }
        Ok(())
    })
}

/// `(low, high)` of a point as drawn: the band clipped to `range`, or the
/// mean alone when bands are not drawn.
fn drawn_band(
    p: &super::analysis::CurvePoint,
    bands: bool,
    range: (f64, Option<f64>),
) -> (f64, f64) {
    if !bands {
        return (p.mean, p.mean);
    }
    let hi = range.1.map_or(p.high, |m| p.high.min(m));
    (p.low.max(range.0), hi)
}

fn panel<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    p: &Panel<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let bands = bands_drawn(p.curves);
    let last = p
        .curves
        .iter()
        .filter_map(|c| c.points.last().map(|q| q.generation))
        .max()
        .unwrap_or(1)
        .max(2);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for q in p.curves.iter().flat_map(|c| &c.points) {
        let (l, h) = drawn_band(q, bands, p.range);
        lo = lo.min(l).min(q.mean);
        hi = hi.max(h).max(q.mean);
    }
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (p.range.0, p.range.1.unwrap_or(1.0));
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    // The padding never takes the axis out of the values' range.
    let y0 = (lo - pad).max(p.range.0);
    let y1 = p.range.1.map_or(hi + pad, |m| (hi + pad).min(m));
    let y1 = if y1 > y0 { y1 } else { y0 + 1e-3 };
    let mut chart = ChartBuilder::on(root)
        .caption(p.title, ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(1u32..last, y0..y1)?;
    let span = y1 - y0;
    chart
        .configure_mesh()
        .x_desc("generation")
        .y_desc(p.y_desc)
        .y_label_formatter(&|v| tick(*v, span))
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    if bands {
        for c in p.curves {
            let col = colour(c.method);
            let mut band: Vec<(u32, f64)> = c
                .points
                .iter()
                .map(|q| (q.generation, drawn_band(q, true, p.range).1))
                .collect();
            band.extend(
                c.points
                    .iter()
                    .rev()
                    .map(|q| (q.generation, drawn_band(q, true, p.range).0)),
            );
            chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))?;
        }
    }
    for c in p.curves {
        let col = colour(c.method);
        let series = chart.draw_series(LineSeries::new(
            c.points.iter().map(|q| (q.generation, q.mean)),
            col.stroke_width(2),
        ))?;
        if p.legend {
            let n = c.points.first().map_or(0, |q| q.n);
            series
                .label(format!("{} (n={n})", c.method))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                });
        }
    }
    if p.legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .position(SeriesLabelPosition::LowerRight)
            .draw()?;
    }
    Ok(())
}

/// An axis label with as many decimals as an axis of this span needs
/// (`25`, not `25.0`, on a species axis).
fn tick(v: f64, span: f64) -> String {
    let digits = if span >= 5.0 {
        0
    } else if span >= 0.5 {
        1
    } else if span >= 0.05 {
        2
    } else {
        3
    };
    format!("{v:.digits$}")
}

/// One run's species sizes, stacked in ascending species id.
fn stacked<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &SpeciesRun,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let title = format!(
        "{} run {} (replicate {})",
        run.method, run.run, run.replicate
    );
    let first = run.generations.first().map_or(1, |g| g.0);
    let last = run.generations.last().map_or(2, |g| g.0).max(first + 1);
    let top = run
        .generations
        .iter()
        .map(|(_, s)| s.iter().map(|x| x.size).sum::<u32>())
        .max()
        .unwrap_or(1)
        .max(1);
    let mut chart = ChartBuilder::on(root)
        .caption(&title, ("sans-serif", 13))
        .margin(6)
        .x_label_area_size(24)
        .y_label_area_size(36)
        .build_cartesian_2d(first..last, 0u32..top)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_labels(4)
        .y_labels(4)
        .label_style(("sans-serif", 10))
        .draw()?;
    // Per species: (generation, bottom, top) while it lives.
    let mut bands: std::collections::BTreeMap<u64, Vec<(u32, u32, u32)>> = Default::default();
    for (g, sizes) in &run.generations {
        let mut base = 0;
        for s in sizes {
            bands
                .entry(s.id)
                .or_default()
                .push((*g, base, base + s.size));
            base += s.size;
        }
    }
    for (id, band) in &bands {
        let col = SPECIES_PALETTE[(*id % SPECIES_PALETTE.len() as u64) as usize];
        let mut outline: Vec<(u32, u32)> = band.iter().map(|&(g, _, t)| (g, t)).collect();
        outline.extend(band.iter().rev().map(|&(g, b, _)| (g, b)));
        if band.len() == 1 {
            // A species of one generation: a sliver as wide as a generation.
            let (g, b, t) = band[0];
            outline = vec![(g, b), (g, t), (g + 1, t), (g + 1, b)];
        }
        chart.draw_series(std::iter::once(Polygon::new(
            outline,
            col.mix(0.85).filled(),
        )))?;
    }
    Ok(())
}
