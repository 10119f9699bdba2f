//! The learning curve as a PNG: mean reward per decision and the greedy
//! Cumberland evaluation against the update number.
//!
//! Text is drawn with the font `hil_sim::font` registers; without it the
//! plot is not drawn and the caller is told why.

use std::path::Path;

use plotters::prelude::*;

use crate::train::UpdateRow;

/// Draws `rows` to `path` (PNG, 900 × 500).
pub fn learning_curve(rows: &[UpdateRow], path: &Path) -> Result<(), String> {
    hil_sim::font::register()?;
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(450);
        let n = rows.len().max(1) as f64;

        let rewards: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| (r.update as f64 + 1.0, r.mean_reward))
            .collect();
        let (lo, hi) = bounds(rewards.iter().map(|p| p.1));
        let mut c = ChartBuilder::on(&left)
            .caption("mean reward per decision", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..n + 1.0, lo..hi)?;
        c.configure_mesh().x_desc("update").draw()?;
        c.draw_series(LineSeries::new(rewards, &BLUE))?;

        let evals: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.eval_avg_idleness_s.is_finite())
            .map(|r| (r.update as f64 + 1.0, r.eval_avg_idleness_s))
            .collect();
        let (lo, hi) = bounds(evals.iter().map(|p| p.1).chain([47.9]));
        let mut c = ChartBuilder::on(&right)
            .caption("greedy Cumberland eval (s)", ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..n + 1.0, lo.min(0.0)..hi)?;
        c.configure_mesh()
            .x_desc("update")
            .y_desc("avg idleness (s)")
            .draw()?;
        c.draw_series(LineSeries::new(evals.clone(), &RED))?;
        c.draw_series(evals.iter().map(|&p| Circle::new(p, 3, RED.filled())))?;
        // The ideal cyclic figure for 6 robots (anchors.md §1.2).
        c.draw_series(LineSeries::new(
            [(0.0, 47.9), (n + 1.0, 47.9)],
            &BLACK.mix(0.4),
        ))?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| format!("cannot draw {}: {e}", path.display()))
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
