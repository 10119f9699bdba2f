//! The learning curve as a PNG, four panels against the update number: the
//! mean reward per decision, the value loss, the critic's explained
//! variance and the validation score (idleness over the best classic
//! strategy's, with the level line at 1).
//!
//! Text is drawn with the font `hil_sim::font` registers; without it the
//! plot is not drawn and the caller is told why.
//!
//! It draws only: it must not read the progress file (`train::read_progress`
//! does) nor compute a figure (the rows arrive computed).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::train::UpdateRow;

/// Draws `rows` to `path` (PNG, 1000 × 700).
pub fn learning_curve(rows: &[UpdateRow], path: &Path) -> Result<(), String> {
    hil_sim::font::register()?;
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
        root.fill(&WHITE)?;
        let panels = root.split_evenly((2, 2));
        let series = |f: fn(&UpdateRow) -> f64| -> Vec<(f64, f64)> {
            rows.iter()
                .map(|r| (r.update as f64 + 1.0, f(r)))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        let n = rows.len().max(1) as f64;
        panel(
            &panels[0],
            "mean reward per decision",
            n,
            &series(|r| r.mean_reward),
            None,
            &BLUE,
        )?;
        panel(
            &panels[1],
            "value loss (normalised)",
            n,
            &series(|r| r.value_loss),
            None,
            &MAGENTA,
        )?;
        panel(
            &panels[2],
            "critic's explained variance",
            n,
            &series(|r| r.explained_variance),
            Some(1.0),
            &GREEN,
        )?;
        panel(
            &panels[3],
            "validation: idleness / best classic",
            n,
            &series(|r| r.validation),
            Some(1.0),
            &RED,
        )?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| format!("cannot draw {}: {e}", path.display()))
}

/// One panel: `points` as a line (with dots when sparse), and a grey
/// horizontal line at `level`.
fn panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    caption: &str,
    updates: f64,
    points: &[(f64, f64)],
    level: Option<f64>,
    colour: &RGBColor,
) -> Result<(), Box<dyn std::error::Error>> {
    let (lo, hi) = bounds(points.iter().map(|p| p.1).chain(level));
    let mut c = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..updates + 1.0, lo..hi)?;
    c.configure_mesh().x_desc("update").draw()?;
    if let Some(y) = level {
        c.draw_series(LineSeries::new(
            [(0.0, y), (updates + 1.0, y)],
            &BLACK.mix(0.4),
        ))?;
    }
    c.draw_series(LineSeries::new(points.to_vec(), colour))?;
    if points.len() * 4 < updates as usize {
        c.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
    }
    Ok(())
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.1).max(1e-3);
    (lo - pad, hi + pad)
}
