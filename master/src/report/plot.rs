//! Figure 4's panels as SVG: mean champion fitness per generation, one curve
//! per method with its 95% confidence band (plotters, SVG backend).

use plotters::prelude::*;

use super::analysis::DomainAnalysis;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (760, 480);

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

/// The colour of a method, shared by the figure and the HTML tables.
pub fn colour(method: common::Method) -> RGBColor {
    let i = common::Method::ALL
        .iter()
        .position(|m| *m == method)
        .unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

/// Renders one domain's panel to an SVG string.
pub fn fitness_svg(a: &DomainAnalysis, title: &str) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw(&root, a, title).map_err(|e| format!("plotting {}: {e}", a.domain))?;
        root.present()
            .map_err(|e| format!("plotting {}: {e}", a.domain))?;
    }
    Ok(svg)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    a: &DomainAnalysis,
    title: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let last = a
        .curves
        .iter()
        .filter_map(|c| c.points.last().map(|p| p.generation))
        .max()
        .unwrap_or(1)
        .max(2);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in a.curves.iter().flat_map(|c| &c.points) {
        lo = lo.min(p.low).min(p.mean);
        hi = hi.max(p.high).max(p.mean);
    }
    if !lo.is_finite() || !hi.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(1u32..last, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("generation")
        .y_desc("mean champion fitness")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for c in &a.curves {
        let col = colour(c.method);
        let mut band: Vec<(u32, f64)> = c.points.iter().map(|p| (p.generation, p.high)).collect();
        band.extend(c.points.iter().rev().map(|p| (p.generation, p.low)));
        chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))?;
    }
    for c in &a.curves {
        let col = colour(c.method);
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.generation, p.mean)),
                col.stroke_width(2),
            ))?
            .label(c.method.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    Ok(())
}
