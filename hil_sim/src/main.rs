//! `hil-sim`: run patrol scenarios in the simulated world, list the maps.
//!
//! It turns flags into the library's configurations and prints what comes back;
//! it must hold no simulation logic (the scenario, SIL, experiments and view
//! are the library's, which the tests use too).

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use firmware_agent::config::FleetKeyHex;
use firmware_agent::map::{Family, SHIPPED_MAPS, SYNTHETIC_MAPS, shipped};
use firmware_agent::robot::ros2::Sensing;
use firmware_agent::strategy::StrategyKind;
use firmware_agent::tour::{DEFAULT_RESTARTS, FLEET_TOUR_SEED, Tour};
use std::path::PathBuf;

use hil_sim::cli::Faults;
use hil_sim::cli::{
    ReportArgs, ScenarioArgs, parse_strategy, print_summary, report, summary_json, write_outputs,
};
use hil_sim::experiment::{self, Suite};
use hil_sim::scenario::Scenario;
use hil_sim::sil::campaign::CampaignPlan;
use hil_sim::sil::record::read_log;
use hil_sim::sil::{self, Freeze, SilConfig, SilOutput};
use std::io::IsTerminal;

mod view_cmd;
use view_cmd::{MonitorArgs, ScaleArgs, SnapshotArgs};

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
    /// Run one scenario software-in-the-loop: one firmware-agent process per robot, over Zenoh on loopback.
    Sil(SilArgs),
    /// Replay a recorded SIL run through one agent's decision logic and check it decides the same.
    Replay(ReplayArgs),
    /// Run an experiment suite (many scenarios × strategies × seeds in parallel) and write tables, plots and a report.
    Experiment(ExperimentArgs),
    /// Attack a running fleet without its key (forged, replayed and malformed frames) and print what was sent, as JSON: for security tests.
    Intruder(IntruderArgs),
    /// Watch a live fleet read-only and serve it to Foxglove (or Lichtblick) over the Foxglove WebSocket protocol.
    Monitor(MonitorArgs),
    /// Draw the fleet at one moment of an MCAP recording as a PNG (graph, idleness colours with a colour bar, robots and goals).
    Snapshot(SnapshotArgs),
    /// Write a generated patrol graph (`firmware_agent::map::generate`) as a .graph file.
    Generate(GenerateArgs),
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
    /// Record the run as MCAP (the live view's channels: scene, idleness, robots, events; poses at 10 Hz of simulated time), for Foxglove or `hil-sim snapshot`.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    #[command(flatten)]
    scale: ScaleArgs,
}

#[derive(clap::Args)]
struct SilArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 20.0)]
    speedup: f64,
    /// The agent binary (default: firmware-agent next to this program).
    #[arg(long, value_name = "FILE")]
    agent_bin: Option<PathBuf>,
    /// Where the agents' configurations and logs and the run log (run.log) go (default: a new directory under the system's temp dir).
    #[arg(long, value_name = "DIR")]
    run_dir: Option<PathBuf>,
    /// TCP port of the harness on 127.0.0.1; agent i listens on PORT + 1 + i.
    #[arg(long, default_value_t = 17447)]
    base_port: u16,
    /// Liveliness lease in milliseconds (wall clock): a frozen agent counts as lost after about this long.
    #[arg(long, default_value_t = 1000)]
    lease_ms: u64,
    /// Freeze an agent with SIGSTOP: ID@T:DURATION in simulated seconds, e.g. 2@200:5 (repeatable).
    #[arg(long, value_parser = parse_freeze)]
    freeze: Vec<Freeze>,
    /// `campaign`: a fault campaign drawn from --seed (SIGKILLs with restarts, SIGSTOP freezes, fleet-wide loss bursts down to 0 %, a clock jump), with recovery measures in the output.
    #[arg(long, value_enum, default_value_t = Faults::None)]
    faults: Faults,
    /// With --faults campaign: print the campaign's plan (JSON with --json) and exit without running.
    #[arg(long)]
    plan_only: bool,
    #[command(flatten)]
    ros: RosArgs,
    /// Serve the fleet view live to Foxglove on HOST:PORT while the run goes (the same channels as run.mcap); without a value, 127.0.0.1:8765.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = hil_sim::view::sinks::DEFAULT_MONITOR_ADDRESS)]
    monitor: Option<String>,
}

/// `hil-sim sil`'s ROS 2 options.
#[derive(clap::Args)]
struct RosArgs {
    /// The robots' interface: `magec` (this project's robot keys) or `ros2` (each robot a ROS 2 robot with Nav2 behind its own Zenoh router on loopback, driven through navigate_to_pose and TF; docs/ros2.md).
    #[arg(long, value_enum, default_value_t = RobotInterface::Magec)]
    robot_interface: RobotInterface,
    /// With --robot-interface ros2: the wire dialect, `rmw_zenoh` (ROS 2 on rmw_zenoh_cpp, the default) or `ros2dds` (a DDS robot behind zenoh-bridge-ros2dds).
    #[arg(long, value_enum)]
    ros_dialect: Option<RosDialect>,
    /// With --robot-interface ros2: where the agents' sensing comes from, `onboard` (computed by each agent from its pose, belief and peers' state messages: what a plain ROS robot allows, the default) or `frames` (the harness publishes each robot's sense frames, as for this project's robots: a robot with a perception process beside Nav2).
    #[arg(long, value_enum)]
    ros_sensing: Option<RosSensing>,
    /// With --robot-interface ros2: the agents' `robot.result_grace_s`, fleet seconds a robot may stand at its goal without Nav2's result before the agent takes the arrival from the pose (default: the agent's, 5 s).
    #[arg(long, value_name = "SECONDS")]
    ros_result_grace_s: Option<f64>,
    /// With --robot-interface ros2: a fault of the simulated Nav2, KIND@FROM:FOR[:ROBOT] in simulated seconds (repeatable); KIND is reject, abort, slow-result, no-attachment, wrong-hash or router-down; without ROBOT, every robot.
    #[arg(long, value_name = "FAULT")]
    nav2_fault: Vec<sil::nav2::Nav2Fault>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RobotInterface {
    Magec,
    Ros2,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RosSensing {
    Onboard,
    Frames,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RosDialect {
    #[value(name = "rmw_zenoh")]
    RmwZenoh,
    #[value(name = "ros2dds")]
    Ros2dds,
}

#[derive(clap::Args)]
struct GenerateArgs {
    /// lattice, random or office.
    #[arg(long, value_parser = parse_family)]
    family: Family,
    /// Nodes (exactly).
    #[arg(long)]
    nodes: usize,
    /// Typical distance between neighbours, metres.
    #[arg(long, default_value_t = 10.0)]
    spacing: f32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The .graph file to write.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
}

fn parse_family(s: &str) -> Result<Family, String> {
    Family::parse(s).ok_or_else(|| format!("expected lattice, random or office, got {s:?}"))
}

#[derive(clap::Args)]
struct ExperimentArgs {
    /// A shipped suite (paper, generalisation) or a path to a suite .toml file.
    #[arg(long, value_name = "NAME|PATH")]
    suite: String,
    /// Where runs.csv, timeseries/, summary.json, plots/ and report.md go. Finished runs found there are not run again.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// The suite's quick variant (fewer seeds, shorter runs).
    #[arg(long)]
    quick: bool,
    /// Runs at once (default: the number of cores).
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// MAGEC's actor for every setting instead of the suite's (a shipped
    /// model or an ONNX file: a candidate measured before it ships).
    #[arg(long, value_name = "NAME|PATH")]
    model: Option<String>,
}

#[derive(clap::Args)]
struct IntruderArgs {
    /// A Zenoh endpoint of the fleet (repeatable: the harness and every agent).
    #[arg(long, required = true)]
    connect: Vec<String>,
    #[arg(long, default_value_t = 1)]
    fleet: u32,
    /// Agents in the fleet.
    #[arg(long)]
    agents: usize,
    /// The fleet's map (a shipped name or a .graph file), for its node count.
    #[arg(long, default_value = "cumberland")]
    map: String,
    /// Attack from this fleet time, seconds.
    #[arg(long, default_value_t = 0.0)]
    from: f64,
    /// Stop at this fleet time, seconds.
    #[arg(long)]
    until: f64,
    /// Seconds of fleet time between attack rounds.
    #[arg(long, default_value_t = 1.0)]
    period: f64,
    /// Malformed frames per round.
    #[arg(long, default_value_t = 6)]
    flood: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args)]
struct ReplayArgs {
    /// The run log: run.mcap or run.log in a SIL run directory.
    log: PathBuf,
    /// Which agent to replay (default: every agent).
    #[arg(long)]
    agent: Option<u16>,
    /// The fleet key file (default: fleet.key beside the log, as `hil-sim sil` writes it).
    #[arg(long, value_name = "PATH")]
    fleet_key_file: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn parse_freeze(s: &str) -> Result<Freeze, String> {
    let bad = || format!("expected ID@T:DURATION like 2@200:5, got {s:?}");
    let (id, rest) = s.split_once('@').ok_or_else(bad)?;
    let (at, dur) = rest.split_once(':').ok_or_else(bad)?;
    let agent = id.trim().parse().map_err(|_| bad())?;
    let at_s: f64 = at.trim().parse().map_err(|_| bad())?;
    let for_s: f64 = dur.trim().parse().map_err(|_| bad())?;
    if !(at_s.is_finite() && at_s >= 0.0 && for_s.is_finite() && for_s > 0.0) {
        return Err(bad());
    }
    Ok(Freeze { agent, at_s, for_s })
}

fn main() -> ExitCode {
    let cli: Cli = match hil_sim::cli::parse_args() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let result = match cli.command {
        Command::Run(args) => run(args),
        Command::Sil(args) => sil(args),
        Command::Replay(args) => replay(args),
        Command::Intruder(args) => intruder(args),
        Command::Experiment(args) => experiment(args),
        Command::Generate(args) => generate(args),
        Command::Monitor(args) => view_cmd::monitor(args),
        Command::Snapshot(args) => view_cmd::snapshot(args),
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
    let series = a.report.out.is_some();
    let out = match &a.record {
        None => scenario.run(series).map_err(|e| e.to_string())?,
        Some(path) => {
            let map = firmware_agent::map::load(&scenario.map).map_err(|e| e.to_string())?;
            hil_sim::view::fast::record_run(&scenario, map, series, path, a.scale.scale()?)?
        }
    };
    report(&scenario, &out, &a.report)
}

fn sil(a: SilArgs) -> Result<(), String> {
    let scenario = Scenario {
        model: a.run.model,
        ..a.run.scenario.scenario(a.run.strategy)
    };
    let agent_bin = match a.agent_bin {
        Some(p) => p,
        None => std::env::current_exe()
            .map_err(|e| format!("cannot find this program's directory: {e}"))?
            .with_file_name("firmware-agent"),
    };
    let run_dir = a
        .run_dir
        .unwrap_or_else(|| std::env::temp_dir().join(format!("magec-sil-{}", std::process::id())));
    let mut cfg = SilConfig::new(scenario.clone(), agent_bin, run_dir);
    cfg.speedup = a.speedup;
    cfg.base_port = a.base_port;
    cfg.lease_ms = a.lease_ms;
    cfg.freezes = a.freeze;
    cfg.monitor = a.monitor;
    cfg.scale = a.run.scale.scale()?;
    if a.run.record.is_some() {
        return Err(
            "--record is for `hil-sim run`: a SIL run always records run.mcap in its run directory"
                .into(),
        );
    }
    if let Some(g) = a.ros.ros_result_grace_s
        && !(g.is_finite() && g > 0.0)
    {
        return Err(format!(
            "--ros-result-grace-s {g}: must be positive and finite (seconds)"
        ));
    }
    cfg.ros2 = ros2_plan(&a.ros, scenario.agents)?;
    if a.faults == Faults::Campaign {
        cfg.campaign = Some(CampaignPlan::generate(
            scenario.seed,
            scenario.duration_s,
            scenario.agents,
        ));
    }
    if a.plan_only {
        let plan = cfg
            .campaign
            .as_ref()
            .ok_or("--plan-only needs --faults campaign")?;
        if a.run.report.json {
            println!("{}", serde_json::to_value(plan).unwrap_or_default());
        } else {
            plan.print();
        }
        return Ok(());
    }
    let out = sil::run(&cfg).map_err(|e| e.to_string())?;
    let mut flat = summary_json(&scenario, &out.run);
    let extras = serde_json::to_value(&out).unwrap_or_default();
    for key in [
        "agents_report",
        "detections",
        "latency",
        "frames",
        "frames_per_s",
        "log_path",
        "mcap_path",
        "view_refused_frames",
        "speedup_asked",
        "speedup_achieved",
        "crashes",
        "campaign",
        "ros2",
    ] {
        flat[key] = extras[key].clone();
    }
    if let Some(dir) = &a.run.report.out {
        write_outputs(dir, &out.run, &flat)
            .map_err(|e| format!("cannot write to {}: {e}", dir.display()))?;
    }
    if a.run.report.json {
        println!("{flat}");
    } else {
        print_summary(&scenario, &out.run);
        print_sil(&out);
        if let Some(c) = &out.campaign {
            c.print();
        }
    }
    Ok(())
}

/// The ROS 2 robots' plan of `--robot-interface ros2` (with its Nav2
/// faults, dialect, sensing and result grace), or `None` for this
/// project's robots; ROS options without it are refused.
fn ros2_plan(a: &RosArgs, agents: usize) -> Result<Option<sil::nav2::Ros2Plan>, String> {
    match a.robot_interface {
        RobotInterface::Ros2 => {
            if let Some(f) = a
                .nav2_fault
                .iter()
                .find(|f| f.robot.is_some_and(|r| usize::from(r) >= agents))
            {
                return Err(format!(
                    "--nav2-fault {}@{}:{}:{}: no robot {} in a fleet of {}",
                    f.kind.name(),
                    f.from_s,
                    f.for_s,
                    f.robot.unwrap_or_default(),
                    f.robot.unwrap_or_default(),
                    agents
                ));
            }
            Ok(Some(sil::nav2::Ros2Plan {
                dialect: match a.ros_dialect.unwrap_or(RosDialect::RmwZenoh) {
                    RosDialect::RmwZenoh => firmware_agent::robot::ros2::wire::Dialect::RmwZenoh,
                    RosDialect::Ros2dds => firmware_agent::robot::ros2::wire::Dialect::Ros2dds,
                },
                faults: a.nav2_fault.clone(),
                sensing: match a.ros_sensing.unwrap_or(RosSensing::Onboard) {
                    RosSensing::Onboard => Sensing::Onboard,
                    RosSensing::Frames => Sensing::Frames,
                },
                result_grace_s: a.ros_result_grace_s,
            }))
        }
        RobotInterface::Magec if !a.nav2_fault.is_empty() => {
            Err("--nav2-fault needs --robot-interface ros2".into())
        }
        RobotInterface::Magec if a.ros_dialect.is_some() => {
            Err("--ros-dialect needs --robot-interface ros2".into())
        }
        RobotInterface::Magec if a.ros_sensing.is_some() => {
            Err("--ros-sensing needs --robot-interface ros2".into())
        }
        RobotInterface::Magec if a.ros_result_grace_s.is_some() => {
            Err("--ros-result-grace-s needs --robot-interface ros2".into())
        }
        RobotInterface::Magec => Ok(None),
    }
}

fn print_sil(out: &SilOutput) {
    println!(
        "  speed-up                {:8.1}×   (asked {}×)",
        out.speedup_achieved, out.speedup_asked
    );
    if let Some(l) = out.latency {
        println!(
            "  one-way latency         {:8.0} µs median, {:.0} µs p99 ({} frames)",
            l.median_us, l.p99_us, l.samples
        );
    }
    let f = &out.frames;
    println!(
        "  frames per s            {:8.0}    on the fleet's keys ({} in all: {} peer messages, {} decisions, {} goals, {} telemetry, {} from the harness)",
        out.frames_per_s, f.total, f.peer_messages, f.decisions, f.goals, f.telemetry, f.harness
    );
    for d in &out.detections {
        let worst = d.delays_s.iter().map(|x| x.1).fold(0.0, f64::max);
        println!(
            "  {} of agent {} at {} s: noticed by {} peers, slowest after {:.3} s; missed by {:?}; notice dropped by the injected loss at {:?}",
            d.cause,
            d.peer,
            d.fault_sim_s,
            d.delays_s.len(),
            worst,
            d.missed_by,
            d.untold
        );
    }
    for r in &out.agents_report {
        println!(
            "  agent {:2}  {:8?}  cpu {:6.2} s ({:.4} per sim s)  peak RSS {:5.1} MB",
            r.id,
            r.fate,
            r.cpu_s.unwrap_or(f64::NAN),
            r.cpu_per_sim_s.unwrap_or(f64::NAN),
            r.peak_rss_bytes.map_or(f64::NAN, |b| b as f64 / 1e6),
        );
    }
    println!(
        "  crashes {}   run log {}   recording {}",
        out.crashes,
        out.log_path.display(),
        out.mcap_path.display()
    );
}

fn experiment(a: ExperimentArgs) -> Result<(), String> {
    let mut suite = Suite::load(&a.suite, a.quick).map_err(|e| e.to_string())?;
    if let Some(m) = &a.model {
        suite = suite.with_model(m);
    }
    let jobs = a.jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    if jobs == 0 {
        return Err("--jobs must be at least 1".into());
    }
    let command = format!(
        "hil-sim experiment --suite {}{}{} --out {}",
        a.suite,
        if a.quick { " --quick" } else { "" },
        a.model
            .as_ref()
            .map(|m| format!(" --model {m}"))
            .unwrap_or_default(),
        a.out.display()
    );
    let opts = experiment::Options {
        jobs,
        progress: std::io::stderr().is_terminal(),
        command,
    };
    eprintln!(
        "suite {}: {} runs planned ({} seeds) on {} threads",
        suite.name,
        suite.planned_runs(),
        suite.seeds.len(),
        jobs
    );
    let out = experiment::run(&suite, &a.out, &opts).map_err(|e| e.to_string())?;
    println!(
        "{} runs: {} run now, {} already finished, {} failed; {:.1} s; report {}",
        out.runs,
        out.executed,
        out.skipped,
        out.failures.len(),
        out.wall_s,
        out.report.display()
    );
    for f in &out.failures {
        eprintln!("failed: {}: {}", f.key, f.error);
    }
    for e in &out.plot_errors {
        eprintln!("plot not drawn: {e}");
    }
    match (out.failures.len(), out.plot_errors.len()) {
        (0, 0) => Ok(()),
        (0, n) => Err(format!("{n} plot(s) could not be drawn")),
        (n, _) => Err(format!(
            "{n} of {} runs failed (the rest are in the report); run again to retry them",
            out.runs
        )),
    }
}

fn intruder(a: IntruderArgs) -> Result<(), String> {
    let map = firmware_agent::map::load(&a.map).map_err(|e| e.to_string())?;
    let cfg = hil_sim::intruder::IntruderConfig {
        connect: a.connect,
        fleet: a.fleet,
        agents: a.agents,
        nodes: map.node_count(),
        from_s: a.from,
        until_s: a.until,
        period_s: a.period,
        flood: a.flood,
        silence_timeout: std::time::Duration::from_secs(30),
        seed: a.seed,
    };
    let report = hil_sim::intruder::run(&cfg).map_err(|e| e.to_string())?;
    println!(
        "{}",
        serde_json::to_string(&report).map_err(|e| e.to_string())?
    );
    Ok(())
}

fn replay(a: ReplayArgs) -> Result<(), String> {
    let log = read_log(&a.log).map_err(|e| e.to_string())?;
    let key_path = a.fleet_key_file.clone().unwrap_or_else(|| {
        a.log
            .parent()
            .unwrap_or(std::path::Path::new("."))
            .join(sil::FLEET_KEY_FILE)
    });
    let key = std::fs::read_to_string(&key_path)
        .map(|text| FleetKeyHex(text.trim().to_owned()))
        .map_err(|e| format!("fleet key {}: {e}", key_path.display()))?;
    let agents: Vec<u16> = match a.agent {
        Some(id) => vec![id],
        None => (0..log.header.agents.len() as u16).collect(),
    };
    let mut reports = Vec::new();
    for id in agents {
        match sil::replay::replay(&log, id, &key) {
            Ok(r) => reports.push(r),
            // An agent killed before its first decision has nothing to replay.
            Err(sil::replay::ReplayError::NoDecisions(_)) if a.agent.is_none() => {}
            Err(e) => return Err(e.to_string()),
        }
    }
    if a.json {
        println!("{}", serde_json::to_value(&reports).unwrap_or_default());
    } else {
        for r in &reports {
            println!(
                "agent {:2} ({}): {}/{} decisions identical over {} boot(s), {} peer frames applied, {} missing from the log{}",
                r.agent,
                r.strategy,
                r.matched,
                r.decisions,
                r.lives,
                r.frames_applied,
                r.missing_frames,
                r.first_mismatch
                    .map(|m| format!(
                        "; first difference #{} at {:.1} s at node {}: recorded {}, replayed {}",
                        m.index, m.time_s, m.node, m.recorded_goal, m.replayed_goal
                    ))
                    .unwrap_or_default()
            );
            if let Some(u) = r.first_unverifiable {
                println!("          from decision #{u} on it may have heard a frame the log lacks");
            }
        }
    }
    if reports.iter().all(|r| r.reproduced_as_far_as_logged()) {
        Ok(())
    } else {
        Err("the replay did not reproduce every decision whose inputs the log holds".into())
    }
}

fn generate(a: GenerateArgs) -> Result<(), String> {
    if !(a.spacing.is_finite() && a.spacing > 0.0) || a.nodes < 2 {
        return Err("--spacing must be positive metres and --nodes at least 2".into());
    }
    let m = firmware_agent::map::generate(a.family, a.nodes, a.spacing, a.seed)
        .map_err(|e| format!("cannot generate that graph: {e}"))?;
    std::fs::write(&a.out, firmware_agent::map::to_graph_format(&m))
        .map_err(|e| format!("{}: {e}", a.out.display()))?;
    eprintln!(
        "wrote {}: {} nodes, {} edges, {:.1} m of edges",
        a.out.display(),
        m.node_count(),
        m.edge_count(),
        m.total_edge_length()
    );
    Ok(())
}

fn maps(json: bool) {
    let rows: Vec<_> = SHIPPED_MAPS
        .iter()
        .chain(SYNTHETIC_MAPS)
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
