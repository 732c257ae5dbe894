//! Line charts of per-epoch and per-round figures (training loss, mAP and NDS per round) as PNG.

use std::path::Path;

use anyhow::Context as _;
use rsu_perception::render::{Canvas, Rgb};

/// One line of a chart: its points `(x, y)` in data units.
#[derive(Debug, Clone)]
pub struct Series {
    /// The legend's name.
    pub name: String,
    /// Line colour.
    pub colour: Rgb,
    /// Points, drawn in order.
    pub points: Vec<(f64, f64)>,
}

/// The vertical axis.
#[derive(Debug, Clone, Copy)]
pub enum YAxis {
    /// Logarithmic over the data's positive range (losses).
    Log,
    /// Linear over `lo..hi` (scores in 0..1).
    Linear(f64, f64),
}

const W: u32 = 640;
const H: u32 = 360;
const MARGIN: f64 = 40.0;
const INK: Rgb = [0, 0, 0];

/// Draws `series` over `x_lo..x_hi` and writes the PNG; the title and a legend line with each
/// series' name in its colour go above the plot, `footer` below it. Nothing is written when no
/// series has a point.
pub fn line_chart(
    path: &Path,
    title: &str,
    footer: &str,
    (x_lo, x_hi): (f64, f64),
    y: YAxis,
    series: &[Series],
) -> anyhow::Result<()> {
    let values: Vec<f64> = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite() && (matches!(y, YAxis::Linear(..)) || *v > 0.0))
        .collect();
    if values.is_empty() {
        return Ok(());
    }
    let (lo, hi, log) = match y {
        YAxis::Log => (
            values.iter().copied().fold(f64::INFINITY, f64::min).ln(),
            values
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                .ln(),
            true,
        ),
        YAxis::Linear(lo, hi) => (lo, hi, false),
    };
    let span = (hi - lo).max(1e-6);
    let x_span = (x_hi - x_lo).max(1e-6);
    let (w, h) = (f64::from(W), f64::from(H));
    let px = |x: f64, v: f64| {
        let v = if log { v.ln() } else { v };
        (
            MARGIN + (w - 2.0 * MARGIN) * (x - x_lo) / x_span,
            h - MARGIN - (h - 2.0 * MARGIN) * (v - lo) / span,
        )
    };
    let mut c = Canvas::new(W, H, [255, 255, 255]);
    c.line((MARGIN, h - MARGIN), (w - MARGIN, h - MARGIN), 1, INK);
    c.line((MARGIN, MARGIN), (MARGIN, h - MARGIN), 1, INK);
    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.1.is_finite() && (!log || p.1 > 0.0))
            .map(|&(x, v)| px(x, v))
            .collect();
        for seg in pts.windows(2) {
            c.line(seg[0], seg[1], 2, s.colour);
        }
        for p in &pts {
            c.circle(*p, 3.0, s.colour);
        }
    }
    c.text(MARGIN as i64, 6, title, 2, INK);
    let mut x = MARGIN as i64;
    for s in series {
        c.text(x, 22, &s.name, 2, s.colour);
        x += 12 * (s.name.len() as i64 + 2);
    }
    let range = if log {
        format!("y {:.3}..{:.3} (log)", lo.exp(), hi.exp())
    } else {
        format!("y {lo:.2}..{hi:.2}")
    };
    c.text(
        MARGIN as i64,
        i64::from(H) - 25,
        &format!("{footer}  {range}"),
        2,
        INK,
    );
    c.write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}
