//! From results to charts' data: which charts each plot kind makes for a
//! group, what each holds (lines thinned to what a plot can show, the
//! bounds as steps over time). It draws nothing: [`super::draw`] does.

use super::{
    Bars, Chart, Scaling, ScalingPanel, Sweep, SweepPoint, Timeseries, setting_slug, slug,
};
use crate::bounds::BoundsCache;
use crate::experiment::aggregate::{BandPoint, Results};
use crate::experiment::store::RunRecord;
use crate::experiment::suite::{Group, PlotKind, Setting, Suite};

/// Points a time-series line keeps at most: about one per pixel and a half
/// of the plot's width, so nothing visible is lost while the files stay
/// small (1800 per-second samples would draw three points per pixel).
pub(super) const MAX_LINE_POINTS: usize = 600;

/// Every k-th sample (the last one kept), at most [`MAX_LINE_POINTS`].
pub(super) fn thin(band: Vec<BandPoint>) -> Vec<BandPoint> {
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

/// The charts of `kind` for group `g`: a name, the chart, its size in
/// pixels.
pub(super) fn charts(
    kind: PlotKind,
    g: &Group,
    suite: &Suite,
    results: &Results,
    bounds: &mut BoundsCache,
) -> Vec<(String, Chart, (u32, u32))> {
    match kind {
        PlotKind::Timeseries => timeseries(g, suite, results, bounds),
        PlotKind::Bars => bars(g, suite, results),
        PlotKind::Sweep => sweep(g, suite, results),
        PlotKind::Scaling => scaling(g, suite, results, bounds),
    }
}

/// Per setting: idleness over time, every strategy with its band over seeds.
fn timeseries(
    g: &Group,
    suite: &Suite,
    results: &Results,
    bounds: &mut BoundsCache,
) -> Vec<(String, Chart, (u32, u32))> {
    let seeds = &suite.seeds;
    g.settings
        .iter()
        .map(|s| {
            let lines = g
                .strategies
                .iter()
                .map(|&k| (k, thin(results.cell(s, k, seeds).band())))
                .filter(|(_, b)| !b.is_empty())
                .collect();
            let chart = Chart::Timeseries(Timeseries {
                title: s.label(),
                duration_s: s.duration_s,
                lines,
                attrition_s: s.attrition_s.clone(),
                cyclic: bound_steps(s, bounds, |b| b.cyclic_s),
                lower: bound_steps(s, bounds, |b| b.lower_bound_s),
            });
            (
                format!("{}-timeseries-{}", slug(&g.name), setting_slug(s)),
                chart,
                (1000, 600),
            )
        })
        .collect()
}

/// Idleness at the end of the run, per setting and strategy.
fn bars(g: &Group, suite: &Suite, results: &Results) -> Vec<(String, Chart, (u32, u32))> {
    let seeds = &suite.seeds;
    let end = |r: &RunRecord| r.tail_idleness_s;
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
        Chart::Bars(Bars {
            title: format!(
                "{}: idleness at the end of the run ({} robots at the start)",
                g.name,
                g.settings.first().map_or(0, |s| s.agents)
            ),
            categories,
            bars,
        }),
        (1200, 620),
    )]
}

/// Idleness (at the end and time-averaged) against the delivered share.
fn sweep(g: &Group, suite: &Suite, results: &Results) -> Vec<(String, Chart, (u32, u32))> {
    let seeds = &suite.seeds;
    let end = |r: &RunRecord| r.tail_idleness_s;
    let avg = |r: &RunRecord| r.avg_idleness_s;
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
        Chart::Sweep(Sweep {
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
        }),
        (1000, 600),
    )]
}

/// Time-averaged idleness against the fleet size, a panel per map; one
/// figure per (condition, attrition).
fn scaling(
    g: &Group,
    suite: &Suite,
    results: &Results,
    bounds: &mut BoundsCache,
) -> Vec<(String, Chart, (u32, u32))> {
    let seeds = &suite.seeds;
    let avg = |r: &RunRecord| r.avg_idleness_s;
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
                    let on_map: Vec<&&Setting> = settings.iter().filter(|s| s.map == m).collect();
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
                    let at = |pick: fn(&crate::bounds::Bounds) -> f64, bounds: &mut BoundsCache| {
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
                Chart::Scaling(Scaling { title, panels }),
                (1400, 60 + 340 * rows),
            )
        })
        .collect()
}
