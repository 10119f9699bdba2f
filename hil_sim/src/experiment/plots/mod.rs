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
//!
//! `data` turns the results into each chart's data, `draw` draws it; this
//! module names the files and writes them.

use std::error::Error;
use std::path::Path;

use firmware_agent::strategy::StrategyKind;
use image::ImageEncoder;
use plotters::prelude::*;

use super::aggregate::{BandPoint, Results, Stats};
use super::suite::{Setting, Suite};
use crate::bounds::BoundsCache;

mod data;
mod draw;

use data::charts;
use draw::render;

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
    Timeseries(Timeseries),
    Bars(Bars),
    Sweep(Sweep),
    Scaling(Scaling),
}

/// Per setting: every strategy's mean idleness over time with its band.
struct Timeseries {
    title: String,
    duration_s: f64,
    lines: Vec<(StrategyKind, Vec<BandPoint>)>,
    attrition_s: Vec<f64>,
    /// Ideal cyclic and lower bound as steps over time.
    cyclic: Vec<(f64, f64)>,
    lower: Vec<(f64, f64)>,
}

/// Idleness at the end of the run, per setting and strategy.
struct Bars {
    title: String,
    categories: Vec<String>,
    /// Per strategy, per category.
    bars: Vec<(StrategyKind, Vec<Option<Stats>>)>,
}

/// Idleness against the share of messages delivered.
struct Sweep {
    title: String,
    lines: Vec<(StrategyKind, Vec<SweepPoint>)>,
}

/// Idleness against the fleet size, a panel per map.
struct Scaling {
    title: String,
    /// Per map: per strategy (robots, stats); then the bounds per robots.
    panels: Vec<ScalingPanel>,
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

impl Chart {
    fn title(&self) -> &str {
        match self {
            Chart::Timeseries(c) => &c.title,
            Chart::Bars(c) => &c.title,
            Chart::Sweep(c) => &c.title,
            Chart::Scaling(c) => &c.title,
        }
    }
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
                let title = chart.title().to_string();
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

#[cfg(test)]
mod tests {
    use super::data::{MAX_LINE_POINTS, thin};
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
