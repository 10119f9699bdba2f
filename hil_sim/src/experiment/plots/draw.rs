//! Drawing a chart's data on a plotters backend (the same code for PNG and
//! SVG): one function per chart kind, with the legend, dashes and axis
//! ranges they share. It computes no figure: [`super::data`] does.

use std::error::Error;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::{Bars, Chart, Scaling, Sweep, SweepPoint, Timeseries, colour};
use crate::font::FONT;

/// The legend every chart draws: a light box at `position`, text of `size`.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    c: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    c.configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FONT, size))
        .draw()
}

/// A dashed legend mark `width` pixels long.
fn dashes(
    x: i32,
    y: i32,
    width: i32,
    style: ShapeStyle,
) -> DashedPathElement<std::vec::IntoIter<(i32, i32)>, i32> {
    DashedPathElement::new(vec![(x, y), (x + width, y)], 4, 3, style)
}

fn y_range(values: impl Iterator<Item = f64>) -> f64 {
    let hi = values.filter(|v| v.is_finite()).fold(0.0, f64::max);
    if hi > 0.0 { hi * 1.08 } else { 1.0 }
}

pub(super) fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Chart,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    match chart {
        Chart::Timeseries(c) => timeseries(root, c),
        Chart::Bars(c) => bars(root, c),
        Chart::Sweep(c) => sweep(root, c),
        Chart::Scaling(c) => scaling(root, c),
    }
}

fn timeseries<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Timeseries,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let Timeseries {
        title,
        duration_s,
        lines,
        attrition_s,
        cyclic,
        lower,
    } = chart;
    let y_max = y_range(
        lines
            .iter()
            .flat_map(|(_, b)| b.iter().map(|p| p.max))
            .chain(cyclic.iter().map(|p| p.1)),
    );
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..*duration_s, 0.0..y_max)?;
    c.configure_mesh()
        .x_desc("time (s)")
        .y_desc("average idleness (s)")
        .axis_desc_style((FONT, 16))
        .label_style((FONT, 13))
        .draw()?;
    for (k, band) in lines {
        let col = colour(*k);
        let mut poly: Vec<(f64, f64)> = band.iter().map(|p| (p.t_s, p.max)).collect();
        poly.extend(band.iter().rev().map(|p| (p.t_s, p.min)));
        c.draw_series(std::iter::once(Polygon::new(poly, col.mix(0.15).filled())))?;
    }
    for (k, band) in lines {
        let col = colour(*k);
        c.draw_series(LineSeries::new(
            band.iter().map(|p| (p.t_s, p.mean)),
            col.stroke_width(2),
        ))?
        .label(k.name())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
    }
    if !cyclic.is_empty() {
        c.draw_series(DashedLineSeries::new(
            cyclic.iter().copied(),
            8,
            5,
            BLACK.stroke_width(1),
        ))?
        .label("ideal cyclic tour (robots left)")
        .legend(|(x, y)| dashes(x, y, 18, BLACK.stroke_width(1)));
    }
    if !lower.is_empty() {
        let grey = RGBColor(90, 90, 90);
        c.draw_series(DashedLineSeries::new(
            lower.iter().copied(),
            2,
            4,
            grey.stroke_width(1),
        ))?
        .label("lower bound, any strategy")
        .legend(move |(x, y)| dashes(x, y, 18, grey.stroke_width(1)));
    }
    let kill = RGBColor(0, 0, 0);
    for (i, &t) in attrition_s.iter().filter(|&&t| t < *duration_s).enumerate() {
        let s = c.draw_series(DashedLineSeries::new(
            [(t, 0.0), (t, y_max)],
            6,
            6,
            kill.stroke_width(2),
        ))?;
        if i == 0 {
            s.label("robot lost (attrition)").legend(move |(x, y)| {
                PathElement::new(vec![(x + 9, y - 7), (x + 9, y + 7)], kill.stroke_width(2))
            });
        }
        c.draw_series(std::iter::once(Text::new(
            format!("robot lost, {t} s"),
            // At the foot of the line, clear of the legend.
            (t + duration_s * 0.006, y_max * 0.05),
            (FONT, 13).into_font().color(&kill),
        )))?;
    }
    legend(&mut c, SeriesLabelPosition::UpperLeft, 13)?;
    Ok(())
}

fn bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Bars,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let Bars {
        title,
        categories,
        bars,
    } = chart;
    let y_max = y_range(
        bars.iter()
            .flat_map(|(_, v)| v.iter().flatten().map(|s| s.max)),
    );
    let n = categories.len().max(1);
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n as f64, 0.0..y_max)?;
    let label = |x: &f64| {
        let i = x.floor() as usize;
        if (x - i as f64 - 0.5).abs() < 1e-6 {
            categories.get(i).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    c.configure_mesh()
        .disable_x_mesh()
        .x_labels(2 * n + 1)
        .x_label_formatter(&label)
        .x_desc("setting (observation radius · messages delivered · attrition)")
        .y_desc("idleness, last 10 % of the run (s)")
        .axis_desc_style((FONT, 16))
        .label_style((FONT, 12))
        .draw()?;
    let m = bars.len().max(1) as f64;
    let width = 0.8 / m;
    for (j, (k, values)) in bars.iter().enumerate() {
        let col = colour(*k);
        let rects = values.iter().enumerate().filter_map(|(i, s)| {
            let s = (*s)?;
            let x0 = i as f64 + 0.1 + j as f64 * width;
            Some(Rectangle::new(
                [(x0, 0.0), (x0 + width * 0.9, s.mean)],
                col.filled(),
            ))
        });
        c.draw_series(rects)?
            .label(k.name())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], col.filled()));
        let spreads = values.iter().enumerate().filter_map(|(i, s)| {
            let s = (*s)?;
            let x = i as f64 + 0.1 + (j as f64 + 0.45) * width;
            Some(PathElement::new(
                vec![(x, s.min), (x, s.max)],
                BLACK.stroke_width(1),
            ))
        });
        c.draw_series(spreads)?;
    }
    legend(&mut c, SeriesLabelPosition::UpperLeft, 13)?;
    Ok(())
}

fn sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Sweep,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let Sweep { title, lines } = chart;
    let y_max = y_range(
        lines
            .iter()
            .flat_map(|(_, p)| p.iter().flat_map(|q| [q.end.max, q.avg.max])),
    );
    let mut c = ChartBuilder::on(root)
        .caption(title, (FONT, 18))
        .margin(14)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(-2.0..102.0, 0.0..y_max)?;
    c.configure_mesh()
        .x_desc("messages delivered (%)")
        .y_desc("idleness (s)")
        .axis_desc_style((FONT, 16))
        .label_style((FONT, 13))
        .draw()?;
    for (k, pts) in lines {
        let col = colour(*k);
        for (which, pick, dashed) in [
            ("at the end of the run", 0usize, false),
            ("time-averaged", 1, true),
        ] {
            let stat = |p: &SweepPoint| if pick == 0 { p.end } else { p.avg };
            let series: Vec<(f64, f64)> = pts.iter().map(|p| (p.comms_pct, stat(p).mean)).collect();
            let label = format!("{}, {which}", k.name());
            if dashed {
                c.draw_series(DashedLineSeries::new(
                    series.clone(),
                    8,
                    5,
                    col.stroke_width(2),
                ))?
                .label(label)
                .legend(move |(x, y)| dashes(x, y, 18, col.stroke_width(2)));
            } else {
                c.draw_series(LineSeries::new(series.clone(), col.stroke_width(2)))?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2))
                    });
            }
            c.draw_series(series.iter().map(|&p| Circle::new(p, 4, col.filled())))?;
            c.draw_series(pts.iter().map(|p| {
                let s = stat(p);
                PathElement::new(
                    vec![(p.comms_pct, s.min), (p.comms_pct, s.max)],
                    col.stroke_width(1),
                )
            }))?;
        }
    }
    legend(&mut c, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}

fn scaling<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Scaling,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let Scaling { title, panels } = chart;
    let (top, body) = root.split_vertically(50);
    top.titled(title, (FONT, 18))?;
    let rows = panels.len().div_ceil(4).max(1);
    let areas = body.split_evenly((rows, 4));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let y_max = y_range(
            panel
                .lines
                .iter()
                .flat_map(|(_, p)| p.iter().map(|(_, s)| s.max))
                .chain(panel.cyclic.iter().map(|p| p.1)),
        );
        let x_max = panel
            .lines
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.0))
            .fold(1.0, f64::max);
        let mut c = ChartBuilder::on(area)
            .caption(&panel.map, (FONT, 16))
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max + 1.0, 0.0..y_max)?;
        let whole = |x: &f64| format!("{x:.0}");
        c.configure_mesh()
            .x_labels(x_max as usize + 2)
            .x_label_formatter(&whole)
            .x_desc("robots")
            .y_desc("idleness (s)")
            .axis_desc_style((FONT, 13))
            .label_style((FONT, 11))
            .draw()?;
        for (k, pts) in &panel.lines {
            let col = colour(*k);
            c.draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1.mean)),
                col.stroke_width(2),
            ))?
            .label(k.name())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], col.stroke_width(2)));
            c.draw_series(
                pts.iter()
                    .map(|p| Circle::new((p.0, p.1.mean), 3, col.filled())),
            )?;
        }
        c.draw_series(DashedLineSeries::new(
            panel.cyclic.iter().copied(),
            6,
            4,
            BLACK.stroke_width(1),
        ))?
        .label("ideal cyclic (fleet at start)")
        .legend(|(x, y)| dashes(x, y, 14, BLACK.stroke_width(1)));
        let grey = RGBColor(90, 90, 90);
        c.draw_series(DashedLineSeries::new(
            panel.lower.iter().copied(),
            2,
            4,
            grey.stroke_width(1),
        ))?
        .label("lower bound")
        .legend(move |(x, y)| dashes(x, y, 14, grey.stroke_width(1)));
        legend(&mut c, SeriesLabelPosition::UpperRight, 11)?;
    }
    Ok(())
}
