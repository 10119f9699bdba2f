//! `hil-sim`: run patrol scenarios in the simulated world, list the maps.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use firmware_agent::map::{SHIPPED_MAPS, shipped};
use firmware_agent::strategy::StrategyKind;
use firmware_agent::tour::{DEFAULT_RESTARTS, FLEET_TOUR_SEED, Tour};
use hil_sim::cli::{ReportArgs, ScenarioArgs, parse_strategy, report};
use hil_sim::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "hil-sim",
    version,
    about = "Simulated patrol fleets: run scenarios, list maps."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one scenario in the exact event-driven world.
    Run(RunArgs),
    /// List the shipped maps with their size and cyclic tour length.
    Maps {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args)]
struct RunArgs {
    /// Decision rule: random, cr, hcr, hpcc, cyclic, gbs, sebs, cbls, dtag, dtap, ahpa, or magec (the learned policy).
    #[arg(long, default_value = "cyclic", value_parser = parse_strategy)]
    strategy: StrategyKind,
    /// MAGEC's actor (with --strategy magec): a shipped model (magec-lean-int8, magec-lean) or a path to an ONNX file from `model-export export`.
    #[arg(long, value_name = "NAME|PATH", default_value = firmware_agent::policy::DEFAULT_MODEL)]
    model: String,
    #[command(flatten)]
    scenario: ScenarioArgs,
    #[command(flatten)]
    report: ReportArgs,
}

fn main() -> ExitCode {
    let cli: Cli = match hil_sim::cli::parse_args() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let result = match cli.command {
        Command::Run(args) => run(args),
        Command::Maps { json } => {
            maps(json);
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(msg) => {
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
    }
}

fn run(a: RunArgs) -> Result<(), String> {
    let scenario = Scenario {
        model: a.model,
        ..a.scenario.scenario(a.strategy)
    };
    let out = scenario
        .run(a.report.out.is_some())
        .map_err(|e| e.to_string())?;
    report(&scenario, &out, &a.report)
}

fn maps(json: bool) {
    let rows: Vec<_> = SHIPPED_MAPS
        .iter()
        .filter_map(|name| shipped(name))
        .map(|m| {
            let tour = Tour::solve(&m, DEFAULT_RESTARTS, FLEET_TOUR_SEED);
            serde_json::json!({
                "name": m.name(),
                "nodes": m.node_count(),
                "edges": m.edge_count(),
                "total_edge_length_m": m.total_edge_length(),
                "tour_length_m": tour.length_m(),
            })
        })
        .collect();
    if json {
        println!("{}", serde_json::Value::Array(rows));
        return;
    }
    println!(
        "{:<16} {:>6} {:>6} {:>18} {:>15}",
        "map", "nodes", "edges", "edge length (m)", "tour (m)"
    );
    for r in rows {
        println!(
            "{:<16} {:>6} {:>6} {:>18.1} {:>15.1}",
            r["name"].as_str().unwrap_or(""),
            r["nodes"].as_u64().unwrap_or(0),
            r["edges"].as_u64().unwrap_or(0),
            r["total_edge_length_m"].as_f64().unwrap_or(0.0),
            r["tour_length_m"].as_f64().unwrap_or(0.0),
        );
    }
}
