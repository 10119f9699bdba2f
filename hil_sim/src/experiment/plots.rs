//! The charts of an experiment, each drawn twice by the same code: PNG
//! (bitmap, text through the font [`crate::font`] registers) and SVG.
//!
//! - `timeseries`: per setting, the mean idleness over time of every
//!   strategy with its min–max band over seeds, the attrition times as
//!   vertical lines, and the ideal cyclic figure and the lower bound for the
//!   robots still patrolling (steps down to fewer robots at each loss);
//! - `bars`: the idleness at the end, per setting and strategy, with the
//!   spread over seeds;
//! - `sweep`: idleness against the delivered fraction of messages;
//! - `scaling`: idleness against the fleet size, one panel per map.

use std::error::Error;
use std::path::Path;

use firmware_agent::strategy::StrategyKind;
use image::ImageEncoder;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::aggregate::{BandPoint, Results, Stats};
use super::store::RunRecord;
use super::suite::{Group, PlotKind, Setting, Suite};
use crate::bounds::BoundsCache;
use crate::font::FONT;

/// A chart written to `plots/`: where the report finds it.
#[derive(Clone, Debug)]
pub struct Drawn {
    pub group: String,
    pub title: String,
    /// The PNG's path relative to the output directory (the SVG is beside it).
    pub png: String,
}

/// Every chart drawn, and what could not be.
#[derive(Default)]
pub struct DrawOutcome {
    pub plots: Vec<Drawn>,
    pub errors: Vec<String>,
}

/// The colour of a strategy: the same in every chart.
pub fn colour(k: StrategyKind) -> RGBColor {
    match k {
        StrategyKind::Magec => RGBColor(214, 39, 40),
        StrategyKind::Ahpa => RGBColor(31, 119, 180),
        StrategyKind::Sebs => RGBColor(44, 160, 44),
        StrategyKind::Cbls => RGBColor(255, 127, 14),
        StrategyKind::Gbs => RGBColor(148, 103, 189),
        StrategyKind::Dtag => RGBColor(140, 86, 75),
        StrategyKind::Dtap => RGBColor(227, 119, 194),
        StrategyKind::Hcr => RGBColor(188, 189, 34),
        StrategyKind::Cyclic => RGBColor(23, 190, 207),
        StrategyKind::Random => RGBColor(127, 127, 127),
        StrategyKind::Cr => RGBColor(0, 0, 128),
        StrategyKind::Hpcc => RGBColor(128, 0, 0),
    }
}

/// A chart's data, whatever the backend.
enum Chart {
    Timeseries {
        title: String,
        duration_s: f64,
        lines: Vec<(StrategyKind, Vec<BandPoint>)>,
        attrition_s: Vec<f64>,
        /// Ideal cyclic and lower bound as steps over time.
        cyclic: Vec<(f64, f64)>,
        lower: Vec<(f64, f64)>,
    },
    Bars {
        title: String,
        categories: Vec<String>,
        /// Per strategy, per category.
        bars: Vec<(StrategyKind, Vec<Option<Stats>>)>,
    },
    Sweep {
        title: String,
        lines: Vec<(StrategyKind, Vec<SweepPoint>)>,
    },
    Scaling {
        title: String,
        /// Per map: per strategy (robots, stats); then the bounds per robots.
        panels: Vec<ScalingPanel>,
    },
}

/// One point of the sweep: the delivered share and both figures there.
struct SweepPoint {
    comms_pct: f64,
    end: Stats,
    avg: Stats,
}

struct ScalingPanel {
    map: String,
    lines: Vec<(StrategyKind, Vec<(f64, Stats)>)>,
    cyclic: Vec<(f64, f64)>,
    lower: Vec<(f64, f64)>,
}

/// Draws every chart the suite's groups ask for into `dir`.
pub fn draw_all(
    suite: &Suite,
    results: &Results,
    dir: &Path,
    bounds: &mut BoundsCache,
) -> DrawOutcome {
    let mut out = DrawOutcome::default();
    if let Err(e) = crate::font::register() {
        out.errors.push(format!("no chart drawn: {e}"));
        return out;
    }
    for g in &suite.groups {
        for kind in &g.plots {
            for (name, chart, size) in charts(*kind, g, suite, results, bounds) {
                let title = match &chart {
                    Chart::Timeseries { title, .. }
                    | Chart::Bars { title, .. }
                    | Chart::Sweep { title, .. }
                    | Chart::Scaling { title, .. } => title.clone(),
                };
                match save(dir, &name, size, &chart) {
                    Ok(()) => out.plots.push(Drawn {
                        group: g.name.clone(),
                        title,
                        png: format!("plots/{name}.png"),
                    }),
                    Err(e) => out.errors.push(format!("{name}: {e}")),
                }
            }
        }
    }
    out
}

/// Draws `chart` as `dir/name.png` and `dir/name.svg`.
fn save(dir: &Path, name: &str, size: (u32, u32), chart: &Chart) -> Result<(), String> {
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let bitmap = || -> Result<(), Box<dyn Error>> {
        let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
            render(&root, chart)?;
            root.present()?;
        }
        write_png(&png, &pixels, size)
    };
    bitmap().map_err(|e| format!("cannot draw {}: {e}", png.display()))?;
    let vector = || -> Result<(), Box<dyn Error>> {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        render(&root, chart)?;
        root.present()?;
        Ok(())
    };
    vector().map_err(|e| format!("cannot draw {}: {e}", svg.display()))
}

/// Writes RGB `pixels` of `size` as a PNG (every bitmap this crate draws).
/// plotters' own PNG writer uses the encoder's default level; the best level
/// with adaptive filters makes the files about 2× smaller.
pub(crate) fn write_png(png: &Path, pixels: &[u8], size: (u32, u32)) -> Result<(), Box<dyn Error>> {
    let file = std::io::BufWriter::new(std::fs::File::create(png)?);
    image::codecs::png::PngEncoder::new_with_quality(
        file,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    )
    .write_image(pixels, size.0, size.1, image::ColorType::Rgb8)?;
    Ok(())
}

/// A file-name-safe slug.
fn slug(s: &str) -> String {
    let mut out = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    out.trim_matches('-').to_string()
}

fn setting_slug(s: &Setting) -> String {
    slug(&format!(
        "{}-n{}-r{}-c{}-a{}",
        s.map,
        s.agents,
        s.radius_text().replace('∞', "inf"),
        s.comms * 100.0,
        s.attrition_text()
    ))
}

/// Points a time-series line keeps at most: about one per pixel and a half
/// of the plot's width, so nothing visible is lost while the files stay
/// small (1800 per-second samples would draw three points per pixel).
const MAX_LINE_POINTS: usize = 600;

/// Every k-th sample (the last one kept), at most [`MAX_LINE_POINTS`].
fn thin(band: Vec<BandPoint>) -> Vec<BandPoint> {
    let step = band.len().div_ceil(MAX_LINE_POINTS).max(1);
    if step == 1 {
        return band;
    }
    let last = band.last().copied();
    let mut out: Vec<BandPoint> = band.into_iter().step_by(step).collect();
    if let Some(l) = last
        && out.last().is_none_or(|p| p.t_s != l.t_s)
    {
        out.push(l);
    }
    out
}

/// The bound for the robots patrolling at each time, as steps.
fn bound_steps(
    s: &Setting,
    bounds: &mut BoundsCache,
    pick: fn(&crate::bounds::Bounds) -> f64,
) -> Vec<(f64, f64)> {
    let mut times: Vec<f64> = s
        .attrition_s
        .iter()
        .copied()
        .filter(|&t| t < s.duration_s)
        .collect();
    times.sort_by(f64::total_cmp);
    let mut steps = Vec::new();
    let mut from = 0.0;
    let mut robots = s.agents;
    for t in times.into_iter().chain([s.duration_s]) {
        if let Some(b) = bounds.get(&s.map, robots, s.speed_mps) {
            steps.push((from, pick(&b)));
            steps.push((t, pick(&b)));
        }
        from = t;
        robots = robots.saturating_sub(1);
    }
    steps
}

fn charts(
    kind: PlotKind,
    g: &Group,
    suite: &Suite,
    results: &Results,
    bounds: &mut BoundsCache,
) -> Vec<(String, Chart, (u32, u32))> {
    let seeds = &suite.seeds;
    let end = |r: &RunRecord| r.tail_idleness_s;
    let avg = |r: &RunRecord| r.avg_idleness_s;
    match kind {
        PlotKind::Timeseries => g
            .settings
            .iter()
            .map(|s| {
                let lines = g
                    .strategies
                    .iter()
                    .map(|&k| (k, thin(results.cell(s, k, seeds).band())))
                    .filter(|(_, b)| !b.is_empty())
                    .collect();
                let chart = Chart::Timeseries {
                    title: s.label(),
                    duration_s: s.duration_s,
                    lines,
                    attrition_s: s.attrition_s.clone(),
                    cyclic: bound_steps(s, bounds, |b| b.cyclic_s),
                    lower: bound_steps(s, bounds, |b| b.lower_bound_s),
                };
                (
                    format!("{}-timeseries-{}", slug(&g.name), setting_slug(s)),
                    chart,
                    (1000, 600),
                )
            })
            .collect(),
        PlotKind::Bars => {
            let categories = g
                .settings
                .iter()
                .map(|s| {
                    format!(
                        "r {} · {} % · {}",
                        s.radius_text(),
                        s.comms * 100.0,
                        if s.attrition_s.is_empty() {
                            "no loss".to_string()
                        } else {
                            format!("lost {}", s.attrition_text())
                        }
                    )
                })
                .collect();
            let bars = g
                .strategies
                .iter()
                .map(|&k| {
                    (
                        k,
                        g.settings
                            .iter()
                            .map(|s| results.cell(s, k, seeds).stats(end))
                            .collect(),
                    )
                })
                .collect();
            vec![(
                format!("{}-bars", slug(&g.name)),
                Chart::Bars {
                    title: format!(
                        "{}: idleness at the end of the run ({} robots at the start)",
                        g.name,
                        g.settings.first().map_or(0, |s| s.agents)
                    ),
                    categories,
                    bars,
                },
                (1200, 620),
            )]
        }
        PlotKind::Sweep => {
            let lines = g
                .strategies
                .iter()
                .map(|&k| {
                    let mut pts: Vec<SweepPoint> = g
                        .settings
                        .iter()
                        .filter_map(|s| {
                            let c = results.cell(s, k, seeds);
                            Some(SweepPoint {
                                comms_pct: s.comms * 100.0,
                                end: c.stats(end)?,
                                avg: c.stats(avg)?,
                            })
                        })
                        .collect();
                    pts.sort_by(|a, b| a.comms_pct.total_cmp(&b.comms_pct));
                    (k, pts)
                })
                .collect();
            let first = g.settings.first();
            vec![(
                format!("{}-sweep", slug(&g.name)),
                Chart::Sweep {
                    title: format!(
                        "{}: idleness against messages delivered{}",
                        g.name,
                        first
                            .map(|s| format!(
                                " ({}, {} robots, radius {} m, robots lost at {} s)",
                                s.map,
                                s.agents,
                                s.radius_text(),
                                s.attrition_text()
                            ))
                            .unwrap_or_default()
                    ),
                    lines,
                },
                (1000, 600),
            )]
        }
        PlotKind::Scaling => {
            // One figure per (condition, attrition) combination; a panel per map.
            let mut figures: Vec<(String, Vec<&Setting>)> = Vec::new();
            for s in &g.settings {
                let id = format!(
                    "r{}-c{}-a{}",
                    s.radius_text(),
                    s.comms * 100.0,
                    s.attrition_text()
                );
                match figures.iter_mut().find(|f| f.0 == id) {
                    Some(f) => f.1.push(s),
                    None => figures.push((id, vec![s])),
                }
            }
            figures
                .into_iter()
                .map(|(id, settings)| {
                    let mut maps: Vec<&str> = Vec::new();
                    for s in &settings {
                        if !maps.contains(&s.map.as_str()) {
                            maps.push(&s.map);
                        }
                    }
                    let panels = maps
                        .iter()
                        .map(|&m| {
                            let on_map: Vec<&&Setting> =
                                settings.iter().filter(|s| s.map == m).collect();
                            let lines = g
                                .strategies
                                .iter()
                                .map(|&k| {
                                    (
                                        k,
                                        on_map
                                            .iter()
                                            .filter_map(|s| {
                                                Some((
                                                    s.agents as f64,
                                                    results.cell(s, k, seeds).stats(avg)?,
                                                ))
                                            })
                                            .collect(),
                                    )
                                })
                                .collect();
                            let at = |pick: fn(&crate::bounds::Bounds) -> f64,
                                      bounds: &mut BoundsCache| {
                                on_map
                                    .iter()
                                    .filter_map(|s| {
                                        Some((
                                            s.agents as f64,
                                            pick(&bounds.get(&s.map, s.agents, s.speed_mps)?),
                                        ))
                                    })
                                    .collect()
                            };
                            ScalingPanel {
                                map: m.to_string(),
                                lines,
                                cyclic: at(|b| b.cyclic_s, bounds),
                                lower: at(|b| b.lower_bound_s, bounds),
                            }
                        })
                        .collect::<Vec<_>>();
                    let s0 = settings[0];
                    let title = format!(
                        "{}: time-averaged idleness against fleet size · radius {} · {} % delivered · {}",
                        g.name,
                        s0.radius_label(),
                        s0.comms * 100.0,
                        s0.losses_label()
                    );
                    let rows = panels.len().div_ceil(4).max(1) as u32;
                    (
                        format!("{}-scaling-{}", slug(&g.name), slug(&id)),
                        Chart::Scaling { title, panels },
                        (1400, 60 + 340 * rows),
                    )
                })
                .collect()
        }
    }
}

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

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Chart,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    match chart {
        Chart::Timeseries {
            title,
            duration_s,
            lines,
            attrition_s,
            cyclic,
            lower,
        } => {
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
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3))
                });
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
        }
        Chart::Bars {
            title,
            categories,
            bars,
        } => {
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
                c.draw_series(rects)?.label(k.name()).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], col.filled())
                });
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
        }
        Chart::Sweep { title, lines } => {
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
                    let series: Vec<(f64, f64)> =
                        pts.iter().map(|p| (p.comms_pct, stat(p).mean)).collect();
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
        }
        Chart::Scaling { title, panels } => {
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
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 14, y)], col.stroke_width(2))
                    });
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
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_strategy_has_its_own_colour() {
        let cols: Vec<RGBColor> = StrategyKind::ALL.iter().map(|&k| colour(k)).collect();
        for (i, a) in cols.iter().enumerate() {
            for b in &cols[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn thinning_keeps_the_ends_and_the_limit() {
        let band: Vec<BandPoint> = (0..=1800)
            .map(|t| BandPoint {
                t_s: t as f64,
                mean: t as f64,
                min: 0.0,
                max: 0.0,
            })
            .collect();
        let thinned = thin(band);
        assert!(thinned.len() <= MAX_LINE_POINTS + 1, "{}", thinned.len());
        assert_eq!(thinned.first().map(|p| p.t_s), Some(0.0));
        assert_eq!(thinned.last().map(|p| p.t_s), Some(1800.0));
        let short: Vec<BandPoint> = thinned[..10].to_vec();
        assert_eq!(thin(short.clone()), short);
    }

    #[test]
    fn slugs_are_file_names() {
        assert_eq!(slug("comms-sweep"), "comms-sweep");
        assert_eq!(slug("r ∞ · 10 %"), "r-10");
    }
}
