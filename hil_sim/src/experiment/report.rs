//! `report.md` and `summary.json`: the tables over seeds, the bounds, the
//! paper's figures beside this reproduction's, and the plots.
//!
//! The tables have one row per setting, its parameters in their own columns
//! (so a reader, or a test, can find a row's runs in `runs.csv`), and one
//! column per strategy: `mean ± sd (n)` over seeds, the lowest mean in bold.
//!
//! It builds text and JSON values only: it must not write a file (the
//! experiment's `run` does) nor draw a chart (`plots` does; the report only
//! links them).

use std::fmt::Write;

use serde_json::{Value, json};

use super::aggregate::{Cell, Results, Stats};
use super::plots::Drawn;
use super::store::{RunRecord, TAIL_FRACTION, actor_digest};
use super::suite::{Group, ReferenceMetric, Setting, Suite};
use super::{Options, Outcome};
use crate::bounds::BoundsCache;

/// A figure of the tables: which metric, its heading, and whether the bounds
/// are for the fleet at the start or at the end.
struct Table {
    heading: &'static str,
    metric: fn(&RunRecord) -> f64,
    at_end: bool,
}

const TABLES: [Table; 2] = [
    Table {
        heading: "Time-averaged idleness (s)",
        metric: |r| r.avg_idleness_s,
        at_end: false,
    },
    Table {
        heading: "Idleness at the end of the run (s)",
        metric: |r| r.tail_idleness_s,
        at_end: true,
    },
];

/// The text of a table cell: `mean ± sd (n)`, `n` the runs it is over.
pub fn cell_text(s: &Stats) -> String {
    format!("{:.1} ± {:.1} ({})", s.mean, s.sd, s.n)
}

/// Each strategy's information model(s) in the runs, `strategy: label`
/// joined by `; ` in strategy order (a strategy run with several is listed
/// with each).
fn information_models(results: &Results) -> String {
    let pairs: std::collections::BTreeSet<(String, String)> = results
        .records()
        .map(|r| (r.strategy.clone(), r.info.clone()))
        .collect();
    pairs
        .iter()
        .map(|(strategy, info)| format!("{strategy}: {info}"))
        .collect::<Vec<_>>()
        .join("; ")
}

/// MAGEC's actor file(s) in the runs, each with the digest its runs are
/// keyed by, joined by `; ` (empty without MAGEC runs). A report written by
/// a binary that still embeds an older shipped file shows another digest
/// than the file's.
fn actors(results: &Results) -> String {
    let names: std::collections::BTreeSet<&str> = results
        .records()
        .filter(|r| !r.model.is_empty())
        .map(|r| r.model.as_str())
        .collect();
    names
        .iter()
        .map(|name| format!("`{name}` ({})", actor_digest(name)))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The report as markdown.
pub fn markdown(
    suite: &Suite,
    results: &Results,
    outcome: &Outcome,
    drawn: &[Drawn],
    opts: &Options,
    bounds: &mut BoundsCache,
) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Experiment suite `{}`\n", suite.name);
    let _ = writeln!(md, "{}\n", suite.description);
    let _ = writeln!(md, "- Command: `{}`", opts.command);
    let _ = writeln!(
        md,
        "- Runs: {} distinct ({} seed{}: {}{}); {} run by this invocation, {} found finished; {} failed",
        outcome.runs,
        suite.seeds.len(),
        if suite.seeds.len() == 1 { "" } else { "s" },
        suite
            .seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        if suite.quick { "; quick variant" } else { "" },
        outcome.executed,
        outcome.skipped,
        outcome.failures.len()
    );
    let _ = writeln!(
        md,
        "- Wall-clock of this invocation: {:.1} s with {} worker thread{}",
        outcome.wall_s,
        outcome.jobs,
        if outcome.jobs == 1 { "" } else { "s" }
    );
    let _ = writeln!(
        md,
        "- World: the exact event-driven simulation (`hil-sim run`); every row of `runs.csv` is one run; \
         every plot is in `plots/` as PNG and as SVG"
    );
    let actors = actors(results);
    if !actors.is_empty() {
        let _ = writeln!(md, "- MAGEC's actor: {actors}");
    }
    let _ = writeln!(
        md,
        "- Information model (what a robot learns besides its own visits; `runs.csv` column `info`): {}\n",
        information_models(results)
    );
    let _ = writeln!(
        md,
        "Idleness is the mean over nodes of the time since each node's last visit. *Time-averaged* \
         averages it over the whole run (the MAGEC paper's plotted metric); *at the end* averages the \
         per-second values over the last {:.0} % of the run. Cells are the mean ± standard deviation (and the number of runs) \
         over seeds (n − 1), in seconds; the lowest mean of a row is in bold. *Ideal cyclic* is the \
         steady state of robots spaced evenly on the optimal closed walk, the *lower bound* what no \
         strategy can beat (`hil_sim::bounds`), both for the robots patrolling at the start \
         (time-averaged table) or at the end (end table).\n",
        TAIL_FRACTION * 100.0
    );

    for g in &suite.groups {
        let _ = writeln!(md, "## {}\n", g.name);
        if !g.description.is_empty() {
            let _ = writeln!(md, "{}\n", g.description);
        }
        for t in &TABLES {
            let _ = writeln!(md, "### {}\n", t.heading);
            table(&mut md, g, suite, results, t, bounds);
        }
        let plots: Vec<&Drawn> = drawn.iter().filter(|d| d.group == g.name).collect();
        if !plots.is_empty() {
            let _ = writeln!(md, "### Plots\n");
            for d in plots {
                let _ = writeln!(md, "![{title}]({png})\n", title = d.title, png = d.png);
            }
        }
    }

    if !suite.references.is_empty() {
        references(&mut md, suite, results);
    }
    if !suite.notes.trim().is_empty() {
        let _ = writeln!(md, "## Notes\n\n{}\n", suite.notes.trim());
    }
    if !outcome.failures.is_empty() {
        let _ = writeln!(md, "## Failed runs\n");
        for f in &outcome.failures {
            let _ = writeln!(md, "- `{}`: {}", f.key, f.error);
        }
        md.push('\n');
    }
    if !outcome.plot_errors.is_empty() {
        let _ = writeln!(md, "## Plots not drawn\n");
        for e in &outcome.plot_errors {
            let _ = writeln!(md, "- {e}");
        }
        md.push('\n');
    }
    md
}

fn table(
    md: &mut String,
    g: &Group,
    suite: &Suite,
    results: &Results,
    t: &Table,
    bounds: &mut BoundsCache,
) {
    let robots_head = if t.at_end { "robots at end" } else { "robots" };
    let _ = write!(
        md,
        "| map | {robots_head} | radius (m) | comms (%) | attrition (s) |"
    );
    for k in &g.strategies {
        let _ = write!(md, " {k} |");
    }
    let _ = writeln!(md, " ideal cyclic | lower bound |");
    let _ = writeln!(md, "|{}", "---|".repeat(5 + g.strategies.len() + 2));
    for s in &g.settings {
        let robots = if t.at_end {
            s.robots_at_end()
        } else {
            s.agents
        };
        let cells: Vec<Option<Stats>> = g
            .strategies
            .iter()
            .map(|&k| results.cell(s, k, &suite.seeds).stats(t.metric))
            .collect();
        let best = cells
            .iter()
            .flatten()
            .map(|c| c.mean)
            .fold(f64::INFINITY, f64::min);
        let _ = write!(
            md,
            "| {} | {} | {} | {} | {} |",
            s.map,
            robots,
            s.radius_text(),
            s.comms * 100.0,
            s.attrition_text()
        );
        for c in &cells {
            let text = match c {
                Some(c) if c.mean == best => format!("**{}**", cell_text(c)),
                Some(c) => cell_text(c),
                None => "failed".into(),
            };
            let _ = write!(md, " {text} |");
        }
        match bounds.get(&s.map, robots, s.speed_mps) {
            Some(b) => {
                let _ = writeln!(md, " {:.1} | {:.1} |", b.cyclic_s, b.lower_bound_s);
            }
            None => {
                let _ = writeln!(md, " – | – |");
            }
        }
    }
    md.push('\n');
}

/// The setting of `group` a paper figure refers to.
fn referenced<'a>(
    suite: &'a Suite,
    r: &super::suite::Reference,
) -> Option<(&'a Group, &'a Setting)> {
    let g = suite.groups.iter().find(|g| g.name == r.group)?;
    let s = g.settings.iter().find(|s| {
        same(s.obs_radius_m, r.obs_radius_m.0)
            && same(s.comms, r.comms)
            && s.attrition_s.is_empty() != r.attrition
    })?;
    Some((g, s))
}

fn same(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() < 1e-9
}

fn references(md: &mut String, suite: &Suite, results: &Results) {
    let _ = writeln!(md, "## Compared with the paper\n");
    let _ = writeln!(
        md,
        "The paper's figures were read off the authors' plots (about ±5–10 s). Without attrition \
         they are plateau values, compared here with the idleness at the end; with attrition, the \
         value at t = 1800 s.\n"
    );
    let _ = writeln!(
        md,
        "| setting | strategy | paper | this reproduction | source |\n|---|---|---|---|---|"
    );
    for r in &suite.references {
        let Some((g, s)) = referenced(suite, r) else {
            continue;
        };
        let Ok(k) = firmware_agent::strategy::StrategyKind::parse(&r.strategy) else {
            continue;
        };
        let cell = results.cell(s, k, &suite.seeds);
        let ours = cell
            .stats(match r.metric {
                ReferenceMetric::Tail => |x: &RunRecord| x.tail_idleness_s,
                ReferenceMetric::Avg => |x: &RunRecord| x.avg_idleness_s,
            })
            .map(|c| {
                format!(
                    "{} s ({})",
                    cell_text(&c),
                    match r.metric {
                        ReferenceMetric::Tail => "at the end",
                        ReferenceMetric::Avg => "time-averaged",
                    }
                )
            })
            .unwrap_or_else(|| "failed".into());
        let _ = writeln!(
            md,
            "| {} ({}) | {} | {} | {} | {} |",
            s.label(),
            g.name,
            r.strategy,
            r.paper,
            ours,
            r.source
        );
    }
    md.push('\n');
}

fn stats_json(cell: &Cell<'_>) -> Value {
    let s = |f: fn(&RunRecord) -> f64| serde_json::to_value(cell.stats(f)).unwrap_or(Value::Null);
    json!({
        "seeds": cell.runs.len(),
        "avg_idleness_s": s(|r| r.avg_idleness_s),
        "tail_idleness_s": s(|r| r.tail_idleness_s),
        "worst_idleness_s": s(|r| r.worst_idleness_s),
        "mean_interval_s": s(|r| r.mean_interval_s),
        "messages_sent": s(|r| r.messages_sent as f64),
    })
}

/// `summary.json`: the invocation and, per group and setting, every
/// strategy's figures over seeds with the bounds.
pub fn summary_json(
    suite: &Suite,
    results: &Results,
    outcome: &Outcome,
    opts: &Options,
    bounds: &mut BoundsCache,
) -> Value {
    let groups: Vec<Value> = suite
        .groups
        .iter()
        .map(|g| {
            let settings: Vec<Value> = g
                .settings
                .iter()
                .map(|s| {
                    let strategies: serde_json::Map<String, Value> = g
                        .strategies
                        .iter()
                        .map(|&k| {
                            (
                                k.name().to_string(),
                                stats_json(&results.cell(s, k, &suite.seeds)),
                            )
                        })
                        .collect();
                    json!({
                        "map": s.map,
                        "agents": s.agents,
                        "robots_at_end": s.robots_at_end(),
                        "obs_radius_m": super::suite::Radius(s.obs_radius_m),
                        "comms": s.comms,
                        "burst": s.burst,
                        "attrition_s": s.attrition_s,
                        "duration_s": s.duration_s,
                        "speed_mps": s.speed_mps,
                        "bounds_at_start": bounds.get(&s.map, s.agents, s.speed_mps),
                        "bounds_at_end": bounds.get(&s.map, s.robots_at_end(), s.speed_mps),
                        "strategies": strategies,
                    })
                })
                .collect();
            json!({ "name": g.name, "description": g.description, "settings": settings })
        })
        .collect();
    json!({
        "suite": suite.name,
        "description": suite.description,
        "quick": suite.quick,
        "command": opts.command,
        "seeds": suite.seeds,
        "tail_fraction": TAIL_FRACTION,
        "outcome": outcome,
        "groups": groups,
    })
}
