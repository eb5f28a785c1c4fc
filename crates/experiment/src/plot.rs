//! PNG line plots (plotters, with the DejaVu font Debian ships in fonts-dejavu-core).

use crate::{Error, Result};
use plotters::prelude::*;
use std::path::Path;

/// Candidate font files, first found wins.
const FONTS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers the font once per process; the error (no font file, an unreadable one) is kept
/// and given to every later caller.
fn register_font() -> Result<()> {
    static FAILED: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    let failed = FAILED.get_or_init(|| {
        let Some(path) = FONTS.iter().find(|p| Path::new(p).is_file()) else {
            return Some(format!(
                "no DejaVuSans.ttf in {FONTS:?}: install the Debian package fonts-dejavu-core"
            ));
        };
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) => return Some(format!("{path}: {e}")),
        };
        // plotters keeps fonts for the process's life: the bytes are leaked once, here.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .err()
            .map(|_| format!("{path}: not a font plotters can read"))
    });
    failed.clone().map_or(Ok(()), |msg| Err(Error::Plot(msg)))
}

/// One named series of (x, y) points, drawn as a line (dashed where `dashed`) or as markers,
/// with vertical bars (x, low, high) where given (e.g. confidence intervals).
#[derive(Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub markers: bool,
    pub dashed: bool,
    pub bars: Vec<(f64, f64, f64)>,
    /// Its colour's index in the palette (default: its position among the panel's series).
    pub colour: Option<usize>,
}

/// Panels side by side, each with its own series, written as one PNG.
pub fn panels(path: &Path, title: &str, x_label: &str, panels: &[(&str, Vec<Series>)]) -> Result<()> {
    register_font()?;
    draw(path, title, x_label, panels)
        .map_err(|e| Error::Plot(format!("cannot write {}: {e}", path.display())))
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

fn draw(path: &Path, title: &str, x_label: &str, panels: &[(&str, Vec<Series>)]) -> DrawResult {
    let width = 520 * panels.len().max(1) as u32;
    let root = BitMapBackend::new(path, (width, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (area, (y_label, series)) in areas.iter().zip(panels) {
        let bar_ends =
            |s: &'_ Series| s.bars.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]).collect::<Vec<_>>();
        let ends: Vec<(f64, f64)> = series.iter().flat_map(bar_ends).collect();
        let pts = series
            .iter()
            .flat_map(|s| s.points.iter())
            .chain(&ends)
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in pts {
            x0 = x0.min(*x);
            x1 = x1.max(*x);
            y0 = y0.min(*y);
            y1 = y1.max(*y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        let pad = ((y1 - y0) * 0.05).max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
        chart.configure_mesh().x_desc(x_label).y_desc(*y_label).label_style(("sans-serif", 13)).draw()?;
        for (k, s) in series.iter().enumerate() {
            let color = Palette99::pick(s.colour.unwrap_or(k)).to_rgba();
            let pts: Vec<(f64, f64)> =
                s.points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
            let drawn = if s.markers {
                chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, color.filled())))?
            } else if s.dashed {
                chart.draw_series(DashedLineSeries::new(pts, 6, 4, color.stroke_width(1)))?
            } else {
                chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?
            };
            drawn
                .label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
            let bars = s.bars.iter().filter(|(x, lo, hi)| x.is_finite() && lo.is_finite() && hi.is_finite());
            chart.draw_series(
                bars.map(|&(x, lo, hi)| PathElement::new(vec![(x, lo), (x, hi)], color.stroke_width(1))),
            )?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()?;
    }
    root.present()?;
    Ok(())
}
