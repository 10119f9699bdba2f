//! `hil-sim`: run patrol scenarios in the simulated world, list the maps.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use firmware_agent::map::{SHIPPED_MAPS, shipped};
use firmware_agent::strategy::StrategyKind;
use firmware_agent::tour::{DEFAULT_RESTARTS, FLEET_TOUR_SEED, Tour};
use hil_sim::scenario::{RunOutput, Scenario, StartMode};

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
    /// Shipped map name (see `hil-sim maps`) or path to a .graph file.
    #[arg(long, default_value = "cumberland")]
    map: String,
    /// Number of robots.
    #[arg(long, default_value_t = 6)]
    agents: usize,
    /// Decision rule: random, cr, hcr, hpcc, cyclic, gbs, sebs, cbls, dtag, dtap, ahpa.
    #[arg(long, default_value = "cyclic", value_parser = parse_strategy)]
    strategy: StrategyKind,
    /// Simulated duration, seconds.
    #[arg(long, default_value_t = 1800.0, allow_negative_numbers = true)]
    duration: f64,
    /// Robot speed, m/s.
    #[arg(long, default_value_t = 0.52, allow_negative_numbers = true)]
    speed: f64,
    /// Relative speed noise per edge (standard deviation as a fraction of the speed).
    #[arg(long, default_value_t = 0.0)]
    speed_noise: f64,
    /// Observation radius in metres, or `inf`.
    #[arg(long, default_value = "40", value_parser = parse_radius, allow_negative_numbers = true)]
    obs_radius: f64,
    /// Fraction of messages delivered (0–1), independently per sender–receiver pair.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    comms: f64,
    /// Make losses bursty (Gilbert–Elliott) with this mean burst length in messages.
    #[arg(long)]
    burst: Option<f64>,
    /// Attrition times in seconds (`300,1100`), or `none`. Each removes the lowest-id live robot.
    #[arg(long, default_value = "300,1100", value_parser = parse_attrition)]
    attrition: Attrition,
    /// Seed for every random draw of the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Start positions: initial (reference poses, else random), random, or tour (evenly along the cyclic tour).
    #[arg(long, default_value = "initial", value_parser = parse_start)]
    start: StartMode,
    /// Print one JSON object instead of the readable summary.
    #[arg(long)]
    json: bool,
    /// Write DIR/timeseries.csv (one row per simulated second) and DIR/summary.json.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

#[derive(Clone)]
struct Attrition(Vec<f64>);

fn parse_strategy(s: &str) -> Result<StrategyKind, String> {
    StrategyKind::parse(s).map_err(|e| e.to_string())
}

fn parse_radius(s: &str) -> Result<f64, String> {
    if s.eq_ignore_ascii_case("inf") {
        return Ok(f64::INFINITY);
    }
    match s.parse::<f64>() {
        Ok(v) if v >= 0.0 => Ok(v),
        _ => Err(format!("expected metres ≥ 0 or `inf`, got {s:?}")),
    }
}

fn parse_attrition(s: &str) -> Result<Attrition, String> {
    if s.eq_ignore_ascii_case("none") || s.is_empty() {
        return Ok(Attrition(Vec::new()));
    }
    s.split(',')
        .map(|t| match t.trim().parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
            _ => Err(format!(
                "expected times in seconds like `300,1100`, or `none`; {t:?} is not one"
            )),
        })
        .collect::<Result<_, _>>()
        .map(Attrition)
}

fn parse_start(s: &str) -> Result<StartMode, String> {
    match s {
        "initial" => Ok(StartMode::Initial),
        "random" => Ok(StartMode::Random),
        "tour" => Ok(StartMode::Tour),
        _ => Err(format!("expected initial, random or tour, got {s:?}")),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version.
            print!("{e}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // One clear line: clap's first line names the flag and the problem.
            let text = e.render().to_string();
            let line = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid arguments");
            eprintln!("{line}");
            return ExitCode::from(2);
        }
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
        map: a.map,
        agents: a.agents,
        strategy: a.strategy,
        duration_s: a.duration,
        speed_mps: a.speed,
        speed_noise: a.speed_noise,
        obs_radius_m: a.obs_radius,
        comms: a.comms,
        burst: a.burst,
        attrition_s: a.attrition.0,
        seed: a.seed,
        start: a.start,
    };
    let out = scenario.run(a.out.is_some()).map_err(|e| e.to_string())?;
    let flat = summary_json(&scenario, &out);
    if let Some(dir) = &a.out {
        write_outputs(dir, &out, &flat)
            .map_err(|e| format!("cannot write to {}: {e}", dir.display()))?;
    }
    if a.json {
        println!("{flat}");
    } else {
        print_summary(&scenario, &out);
    }
    Ok(())
}

/// The `--json` object: every metric at the top level, plus the scenario.
fn summary_json(scenario: &Scenario, out: &RunOutput) -> serde_json::Value {
    let mut v = serde_json::to_value(out).unwrap_or_default();
    if let Some(obj) = v.as_object_mut() {
        obj.insert(
            "scenario".into(),
            serde_json::to_value(scenario).unwrap_or_default(),
        );
    }
    v
}

fn write_outputs(dir: &Path, out: &RunOutput, summary: &serde_json::Value) -> std::io::Result<()> {
    use std::io::Write;
    std::fs::create_dir_all(dir)?;
    let mut csv = std::io::BufWriter::new(std::fs::File::create(dir.join("timeseries.csv"))?);
    writeln!(
        csv,
        "t_s,avg_idleness_s,max_idleness_s,stddev_idleness_s,agents_alive"
    )?;
    for s in &out.series {
        writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{}",
            s.t_s, s.avg_idleness_s, s.max_idleness_s, s.stddev_idleness_s, s.agents_alive
        )?;
    }
    csv.flush()?;
    std::fs::write(dir.join("summary.json"), format!("{summary:#}\n"))
}

fn print_summary(sc: &Scenario, out: &RunOutput) {
    let s = &out.summary;
    let i = &s.idleness;
    let radius = if sc.obs_radius_m.is_finite() {
        format!("{} m", sc.obs_radius_m)
    } else {
        "∞".into()
    };
    let attrition = if sc.attrition_s.is_empty() {
        "none".to_string()
    } else {
        sc.attrition_s
            .iter()
            .map(|t| format!("{t}"))
            .collect::<Vec<_>>()
            .join(", ")
            + " s"
    };
    println!(
        "{} · {} robots · {} · {} s at {} m/s · radius {} · comms {} % · attrition {} · seed {}",
        out.map,
        sc.agents,
        out.strategy,
        sc.duration_s,
        sc.speed_mps,
        radius,
        sc.comms * 100.0,
        attrition,
        sc.seed
    );
    println!(
        "  time-averaged idleness  {:8.1} s   (per-second samples {:.1} s)",
        i.avg_idleness_s, i.avg_idleness_sampled_s
    );
    println!("  mean visit interval     {:8.1} s", i.mean_interval_s);
    println!("  worst idleness          {:8.1} s", i.worst_idleness_s);
    println!(
        "  idleness std dev        {:8.1} s   (intervals {:.1} s)",
        i.stddev_idleness_s, i.stddev_interval_s
    );
    println!(
        "  visits                  {:8}     decisions {}",
        i.visits, s.decisions
    );
    println!(
        "  robots lost             {:8} of {}",
        s.agents_lost, s.agents
    );
    println!(
        "  messages                {:8} sent, {} delivered",
        s.messages_sent, s.messages_delivered
    );
    println!("  simulated {} s in {:.3} s", s.sim_s, out.wall_s);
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
