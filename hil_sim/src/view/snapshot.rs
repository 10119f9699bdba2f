//! `hil-sim snapshot`: the fleet at one moment of a recording, as a PNG
//! drawn with the reports' plotting code (plotters, the reports' font and
//! PNG encoder): the graph, nodes coloured by idleness on the live view's
//! scale with a colour bar, the robots with their ids (lost ones grey) and
//! a dashed line to each one's goal.
//!
//! Owns the drawing and the choice of the moment; the recording is read by
//! [`super::recording`] and needs nothing beside it (the map travels in the
//! recording's `magec.map` metadata).
//!
//! It must not rebuild the fleet's state from frames: it takes the recorded
//! idleness and robots documents as they are (the last at or before the
//! moment), as the view showed them.

use std::error::Error;
use std::path::Path;

use firmware_agent::map::Map;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::channels::{IDLENESS_TOPIC, ROBOTS_TOPIC};
use super::recording::Recording;
use super::scale::IdlenessScale;
use super::state::{IdlenessDoc, RobotsDoc};
use crate::font::FONT;

use super::sinks::MAP_METADATA;

/// Why no snapshot was drawn.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    #[error("{path}: {problem}")]
    Recording { path: String, problem: String },
    #[error("cannot draw {path}: {problem}")]
    Draw { path: String, problem: String },
}

/// The fleet at one moment.
#[derive(Clone, Debug)]
pub struct Moment {
    pub map: Map,
    pub idleness: IdlenessDoc,
    pub robots: RobotsDoc,
}

/// The map a recording carries.
pub fn recorded_map(rec: &Recording) -> Result<Map, String> {
    let meta = rec
        .metadata
        .get(MAP_METADATA)
        .ok_or_else(|| format!("no `{MAP_METADATA}` metadata (not written by hil-sim?)"))?;
    let graph = meta
        .get("graph")
        .ok_or("`magec.map` has no `graph` entry")?;
    let name = meta.get("name").map_or("recorded", String::as_str);
    firmware_agent::map::parse_graph(name, graph.as_bytes())
        .map(|m| m.renamed(name))
        .map_err(|e| format!("its map: {e}"))
}

/// The last idleness and robots documents at or before fleet time `at_s`
/// (`None`: the end of the recording).
pub fn moment(path: &str, rec: &Recording, at_s: Option<f64>) -> Result<Moment, SnapshotError> {
    let fail = |problem: String| SnapshotError::Recording {
        path: path.to_string(),
        problem,
    };
    let map = recorded_map(rec).map_err(fail)?;
    fn docs<T: serde::de::DeserializeOwned>(
        rec: &Recording,
        topic: &str,
    ) -> Result<Vec<T>, String> {
        rec.on(topic)
            .map(|m| serde_json::from_slice(&m.data).map_err(|e| format!("a {topic} message: {e}")))
            .collect()
    }
    let idle: Vec<IdlenessDoc> = docs(rec, IDLENESS_TOPIC).map_err(fail)?;
    let robots: Vec<RobotsDoc> = docs(rec, ROBOTS_TOPIC).map_err(fail)?;
    let (Some(first), Some(last)) = (idle.first(), idle.last()) else {
        return Err(fail(format!("no {IDLENESS_TOPIC} messages")));
    };
    let t = at_s.unwrap_or(last.time_s);
    if !(t >= first.time_s && t <= last.time_s) {
        return Err(fail(format!(
            "nothing recorded at {t} s: the recording covers {} s to {} s of fleet time",
            first.time_s, last.time_s
        )));
    }
    let pick_i = idle.iter().rposition(|d| d.time_s <= t).unwrap_or(0);
    let pick_r = robots.iter().rposition(|d| d.time_s <= t);
    let robots = pick_r
        .map(|k| robots[k].clone())
        .ok_or_else(|| fail(format!("no {ROBOTS_TOPIC} message at or before {t} s")))?;
    let idleness = idle[pick_i].clone();
    if idleness.nodes.len() != map.node_count() {
        return Err(fail(format!(
            "{IDLENESS_TOPIC} has {} nodes, the map {}",
            idleness.nodes.len(),
            map.node_count()
        )));
    }
    Ok(Moment {
        map,
        idleness,
        robots,
    })
}

/// Draws `m` into `png` (`size` pixels).
pub fn draw(
    m: &Moment,
    scale: &IdlenessScale,
    png: &Path,
    size: (u32, u32),
) -> Result<(), SnapshotError> {
    crate::font::register().map_err(|problem| SnapshotError::Draw {
        path: png.display().to_string(),
        problem,
    })?;
    let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let result = (|| -> Result<(), Box<dyn Error>> {
        {
            let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
            render(&root, m, scale)?;
            root.present()?;
        }
        crate::experiment::plots::write_png(png, &pixels, size)
    })();
    result.map_err(|e| SnapshotError::Draw {
        path: png.display().to_string(),
        problem: e.to_string(),
    })
}

fn rgb(c: (f64, f64, f64)) -> RGBColor {
    let b = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBColor(b(c.0), b(c.1), b(c.2))
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    m: &Moment,
    scale: &IdlenessScale,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (w, _) = root.dim_in_pixel();
    let (plot, bar) = root.split_horizontally(w.saturating_sub(110));
    let pos = m.map.positions();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for q in pos {
        x0 = x0.min(f64::from(q.x));
        x1 = x1.max(f64::from(q.x));
        y0 = y0.min(f64::from(q.y));
        y1 = y1.max(f64::from(q.y));
    }
    // Equal metres per pixel on both axes, with a margin.
    let (pw, ph) = plot.dim_in_pixel();
    let (pw, ph) = (f64::from(pw.max(1)), f64::from(ph.max(1)));
    let span = ((x1 - x0) / pw).max((y1 - y0) / ph).max(1e-3) * 1.12;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (hx, hy) = (span * pw / 2.0, span * ph / 2.0);
    let d = &m.idleness;
    let title = format!(
        "{} at {:.0} s: average idleness {:.1} s, worst {:.1} s (node {})",
        m.map.name(),
        d.time_s,
        d.average_s,
        d.worst_s,
        d.worst_node
    );
    let mut c = ChartBuilder::on(&plot)
        .caption(title, (FONT, 18))
        .margin(10)
        .build_cartesian_2d(cx - hx..cx + hx, cy - hy..cy + hy)?;
    let edge = RGBColor(170, 170, 170);
    for u in 0..m.map.node_count() {
        for &v in m.map.neighbours(u as proto::NodeId) {
            if usize::from(v) > u {
                let (a, b) = (pos[u], pos[usize::from(v)]);
                c.draw_series(std::iter::once(PathElement::new(
                    vec![
                        (f64::from(a.x), f64::from(a.y)),
                        (f64::from(b.x), f64::from(b.y)),
                    ],
                    edge.stroke_width(2),
                )))?;
            }
        }
    }
    let many = m.map.node_count() > 60;
    for (u, q) in pos.iter().enumerate() {
        let p = (f64::from(q.x), f64::from(q.y));
        let col = rgb(scale.rgb(d.nodes[u]));
        c.draw_series(std::iter::once(Circle::new(
            p,
            if many { 5 } else { 8 },
            col.filled(),
        )))?;
        c.draw_series(std::iter::once(Circle::new(
            p,
            if many { 5 } else { 8 },
            BLACK.stroke_width(1),
        )))?;
        if !many {
            c.draw_series(std::iter::once(Text::new(
                format!("{u}"),
                (p.0 + span * 9.0, p.1 + span * 9.0),
                (FONT, 11).into_font().color(&RGBColor(60, 60, 60)),
            )))?;
        }
    }
    for r in &m.robots.robots {
        let (Some(x), Some(y)) = (r.x_m, r.y_m) else {
            continue;
        };
        let p = (f64::from(x), f64::from(y));
        let col = if r.lost {
            RGBColor(140, 140, 140)
        } else {
            RGBColor(25, 60, 200)
        };
        if let (false, Some(gx), Some(gy)) = (r.lost, r.goal_x_m, r.goal_y_m) {
            c.draw_series(std::iter::once(plotters::element::DashedPathElement::new(
                vec![p, (f64::from(gx), f64::from(gy))],
                6,
                4,
                col.stroke_width(2),
            )))?;
        }
        // A triangle pointing along the heading.
        let h = f64::from(r.heading_rad);
        let s = span * 14.0;
        let tri = [(0.0, 1.3), (2.5, 0.9), (-2.5, -0.9)].map(|(a, k): (f64, f64)| {
            let ang = h + a;
            (p.0 + s * k.abs() * ang.cos(), p.1 + s * k.abs() * ang.sin())
        });
        c.draw_series(std::iter::once(Polygon::new(tri.to_vec(), col.filled())))?;
        let label = if r.lost {
            format!("robot {} (lost)", r.id)
        } else {
            format!("robot {}", r.id)
        };
        c.draw_series(std::iter::once(Text::new(
            label,
            (p.0 + s, p.1 - s),
            (FONT, 14).into_font().color(&col),
        )))?;
    }
    colour_bar(&bar, scale)
}

/// The colour bar: the scale from 0 s (bottom) to its top, with ticks.
fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    scale: &IdlenessScale,
) -> Result<(), Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let mut c = ChartBuilder::on(area)
        .margin_top(50)
        .margin_bottom(30)
        .margin_right(10)
        .y_label_area_size(50)
        .caption("idleness (s)", (FONT, 13))
        .build_cartesian_2d(0.0..1.0, 0.0..scale.max_s)?;
    c.configure_mesh()
        .disable_x_mesh()
        .disable_y_mesh()
        .disable_x_axis()
        .y_labels(7)
        .label_style((FONT, 12))
        .draw()?;
    let steps = 100;
    c.draw_series((0..steps).map(|i| {
        let a = scale.max_s * i as f64 / steps as f64;
        let b = scale.max_s * (i + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, a), (1.0, b)], rgb(scale.rgb((a + b) / 2.0)).filled())
    }))?;
    Ok(())
}
