//! `firmware-agent`: the patrol agent of one robot.
//!
//! It joins its fleet over Zenoh, drives its robot through its robot
//! interface (`robot.interface`: this project's robot topics, or a ROS 2
//! robot's Nav2 over a second Zenoh session, [`firmware_agent::robot`]) and
//! decides at every node with its strategy. The loop is single-threaded: Zenoh's callbacks copy frames into
//! fixed rings ([`firmware_agent::link`]) and wake it; it hands them to the
//! [`Agent`], publishes what the agent queued, and sleeps until the next
//! frame (at most [`IDLE_WAKE`]). SIGTERM or Ctrl-C stops it cleanly: the
//! liveliness token is withdrawn, so peers see it leave at once.
//!
//! It owns the command line, the logging and the loop; it must not read or act
//! on a frame itself: the agent does, and the link and the robot interface only
//! carry frames in and out.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use clap::{Parser, ValueEnum};
use firmware_agent::agent::{Agent, Notice};
use firmware_agent::config::{AgentConfig, ConfigError};
use firmware_agent::link::{Link, Source};
use serde_json::{Value, json};

/// Longest sleep between two looks at the clock and the stop flag.
const IDLE_WAKE: Duration = Duration::from_millis(20);

/// Frames the peer ring holds before the oldest is overwritten.
const PEER_RING: usize = 256;

#[derive(Parser)]
#[command(
    name = "firmware-agent",
    version,
    about = "One robot's patrol agent: talks to its fleet over Zenoh, drives its robot, decides where to go next.",
    long_about = "One robot's patrol agent. It reads a JSON configuration (--config) and/or flags \
                  (flags win), joins the fleet over Zenoh (key expressions magec/<fleet>/...), drives its \
                  robot and runs until SIGTERM or Ctrl-C. With robot.interface = \"magec\" (the default) it \
                  takes the robot's pose and sensing from magec/<fleet>/robot/<id>/{pose,sense} and publishes \
                  goals on magec/<fleet>/robot/<id>/goal; with \"ros2\" it drives a ROS 2 robot's Nav2 \
                  (navigate_to_pose, pose from TF) over a second Zenoh session to the robot's own router, \
                  rmw_zenoh or zenoh-bridge-ros2dds (docs/ros2.md)."
)]
struct Cli {
    /// JSON configuration file; every flag below overrides the field of the same name.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Fleet id: the <fleet> of the key expressions magec/<fleet>/...
    #[arg(long)]
    fleet: Option<u32>,
    /// This robot's id, 0..fleet-size.
    #[arg(long)]
    agent: Option<u16>,
    /// Robots in the fleet at the start (at most 32).
    #[arg(long)]
    fleet_size: Option<usize>,
    /// A shipped map's name (cumberland, ...) or a path to a .graph file.
    #[arg(long)]
    map: Option<String>,
    /// Decision rule: magec (the learned policy) or a classic one (cyclic, sebs, cbls, ahpa, ...).
    #[arg(long)]
    strategy: Option<String>,
    /// MAGEC's actor: a shipped model (magec-lean-int8, magec-lean) or a path to an ONNX file.
    #[arg(long, value_name = "NAME|PATH")]
    model: Option<String>,
    /// Start node of every robot, by id, comma-separated (dtag, dtap and ahpa need them).
    #[arg(long, value_delimiter = ',')]
    origins: Option<Vec<u16>>,
    /// Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable; replaces the config's list).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable; replaces the config's list).
    #[arg(long)]
    connect: Vec<String>,
    /// Liveliness lease in milliseconds: a frozen peer counts as lost after about this long.
    #[arg(long)]
    lease_ms: Option<u64>,
    /// Observation radius in metres ("inf" for unlimited): sensed nodes and robots beyond it are ignored.
    #[arg(long, value_parser = parse_radius)]
    obs_radius_m: Option<Option<f64>>,
    /// Telemetry documents per second of fleet time (JSON on magec/<fleet>/telemetry/<id>).
    #[arg(long)]
    telemetry_hz: Option<f64>,
    /// State messages (position, edge, next node) per second of fleet time.
    #[arg(long)]
    state_hz: Option<f64>,
    /// Seconds of fleet time between belief digests; 0: none.
    #[arg(long)]
    digest_period_s: Option<f64>,
    /// The fleet's nominal speed, m/s.
    #[arg(long)]
    speed_mps: Option<f64>,
    /// The robot has reached a node when its pose is this close, metres.
    #[arg(long)]
    goal_tolerance_m: Option<f32>,
    /// Time source: auto (the simulator's clock once heard, else the system clock), system or sim.
    #[arg(long)]
    clock: Option<String>,
    /// Seed of the strategy's tie-breaking.
    #[arg(long)]
    seed: Option<u64>,
    /// Log lines on stderr as text or as JSON (one object per line, for
    /// tools). Which lines: the environment variable MAGEC_LOG, `level` or
    /// `target=level` directives, comma-separated (default
    /// `info,zenoh=warn`).
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Print the resolved configuration as JSON and exit.
    #[arg(long)]
    print_config: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

fn parse_radius(s: &str) -> Result<Option<f64>, String> {
    if s.eq_ignore_ascii_case("inf") {
        return Ok(None);
    }
    s.parse::<f64>()
        .map(Some)
        .map_err(|_| format!("{s:?} is not a distance in metres or \"inf\""))
}

/// The configuration: the file's fields (if any), then the flags on top.
fn resolve(cli: &Cli) -> Result<AgentConfig, ConfigError> {
    let mut doc = match &cli.config {
        Some(path) => serde_json::to_value(AgentConfig::load(path)?).unwrap_or(Value::Null),
        None => json!({}),
    };
    let mut set = |key: &str, value: Value| doc[key] = value;
    macro_rules! flag {
        ($name:ident) => {
            if let Some(v) = &cli.$name {
                set(stringify!($name), json!(v));
            }
        };
    }
    flag!(fleet);
    flag!(agent);
    flag!(fleet_size);
    flag!(map);
    flag!(strategy);
    flag!(model);
    flag!(origins);
    flag!(obs_radius_m);
    flag!(telemetry_hz);
    flag!(state_hz);
    flag!(digest_period_s);
    flag!(speed_mps);
    flag!(goal_tolerance_m);
    flag!(clock);
    flag!(seed);
    if !doc["link"].is_object() {
        doc["link"] = serde_json::to_value(firmware_agent::link::LinkSettings::default())
            .unwrap_or(Value::Null);
    }
    if !cli.listen.is_empty() {
        doc["link"]["listen"] = json!(cli.listen);
    }
    if !cli.connect.is_empty() {
        doc["link"]["connect"] = json!(cli.connect);
    }
    if let Some(l) = cli.lease_ms {
        doc["link"]["lease_ms"] = json!(l);
    }
    let shown = cli
        .config
        .as_ref()
        .map_or("(flags)".to_string(), |p| p.display().to_string());
    serde_json::from_value(doc).map_err(|source| ConfigError::Json {
        path: shown,
        source,
    })
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = init_logging(cli.log_format) {
        eprintln!("firmware-agent: {e}");
        return ExitCode::from(2);
    }
    let config = match resolve(&cli).and_then(|c| c.check().map(|_| c)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("firmware-agent: {e}");
            return ExitCode::from(2);
        }
    };
    if cli.print_config {
        match serde_json::to_string_pretty(&config.redacted()) {
            Ok(text) => println!("{text}"),
            Err(e) => eprintln!("firmware-agent: {e}"),
        }
        return ExitCode::SUCCESS;
    }
    match run(&config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(event = "failed", error = %e);
            eprintln!("firmware-agent: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Logs to stderr, filtered by `MAGEC_LOG` (tracing's target directives:
/// `level` or `target=level`, comma-separated; default `info,zenoh=warn`).
/// A `Targets` filter, not an `EnvFilter`: the latter parses its directives
/// with a regex engine (and matches span fields with another), which made
/// 262 144 bytes of the onboard aarch64 binary (2026-12-24) for span and
/// field filters the agent's logs do not need.
fn init_logging(format: LogFormat) -> Result<(), String> {
    use tracing_subscriber::filter::Targets;
    use tracing_subscriber::prelude::*;
    let filter: Targets = match std::env::var("MAGEC_LOG") {
        Ok(text) => text.parse().map_err(|e| {
            format!("MAGEC_LOG={text:?}: {e} (expected level or target=level, comma-separated)")
        })?,
        Err(std::env::VarError::NotPresent) => Targets::new()
            .with_default(tracing::Level::INFO)
            .with_target("zenoh", tracing::Level::WARN),
        Err(std::env::VarError::NotUnicode(_)) => {
            return Err("MAGEC_LOG is not valid UTF-8".into());
        }
    };
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr);
    let registry = tracing_subscriber::registry().with(filter);
    match format {
        LogFormat::Text => registry.with(layer).init(),
        LogFormat::Json => registry.with(layer.json().flatten_event(true)).init(),
    }
    Ok(())
}

#[derive(Debug, thiserror::Error)]
enum RunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Setup(#[from] firmware_agent::agent::SetupError),
    #[error(transparent)]
    Link(#[from] firmware_agent::link::LinkError),
    #[error(transparent)]
    Robot(#[from] firmware_agent::robot::RobotError),
    #[error("cannot install the signal handlers: {0}")]
    Signals(std::io::Error),
}

fn run(config: &AgentConfig) -> Result<(), RunError> {
    let mut agent = Agent::new(config.setup()?)?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, stop.clone()).map_err(RunError::Signals)?;
    }
    let link = Link::open(
        &config.link,
        config.fleet,
        config.agent,
        std::thread::current(),
        PEER_RING,
    )?;
    let mut robot = firmware_agent::robot::open(
        &config.robot,
        config.agent,
        config.goal_tolerance_m,
        std::thread::current(),
    )?;
    tracing::info!(
        event = "started",
        agent = config.agent,
        fleet = config.fleet,
        strategy = agent.strategy_name(),
        map = %config.map,
        robot = robot.interface(),
        locators = ?link.locators(),
    );
    let mut overflow_seen = 0;
    let mut publish_errors = 0u64;
    while !stop.load(Ordering::Relaxed) {
        agent.set_wall_time(unix_now());
        while let Some(inbound) = link.try_recv() {
            let frame = inbound.frame();
            let notice = match inbound.source {
                Source::Peer { from, topic } => {
                    agent.on_peer_frame(from, topic, frame);
                    None
                }
                Source::Pose => agent.on_pose_frame(frame),
                Source::Sense => {
                    agent.on_sense_frame(frame);
                    None
                }
                Source::Clock => {
                    agent.on_clock_frame(frame);
                    None
                }
                Source::PeerUp(peer) => agent.on_peer_up(peer),
                Source::PeerDown(peer) => agent.on_peer_down(peer),
            };
            log(notice);
            publish_errors += flush(&mut agent, &link);
        }
        let overflow = link.stats().ring_overflow;
        agent.note_ring_overflow(overflow - overflow_seen);
        overflow_seen = overflow;
        log(robot.step(&mut agent, unix_now()));
        publish_errors += flush(&mut agent, &link);
        log(agent.tick());
        publish_errors += flush(&mut agent, &link);
        std::thread::park_timeout(IDLE_WAKE);
    }
    let c = agent.counters();
    tracing::info!(
        event = "stopping",
        decisions = c.decisions,
        msgs_in = c.msgs_in,
        msgs_out = c.msgs_out,
        msgs_dropped = c.msgs_dropped,
        msgs_rejected = c.msgs_rejected,
        rejected_tag = c.rejected_tag,
        rejected_replay = c.rejected_replay,
        rejected_sender = c.rejected_sender,
        publish_errors,
    );
    let robot_closed = robot.close();
    link.close()?;
    robot_closed?;
    Ok(())
}

/// Publishes what the agent queued; returns how many failed.
fn flush(agent: &mut Agent, link: &Link) -> u64 {
    let mut failed = 0;
    while let Some(out) = agent.pop_outgoing() {
        if link.publish(&out.key, out.frame()).is_err() {
            failed += 1;
        }
    }
    failed
}

fn log(notice: Option<Notice>) {
    match notice {
        Some(Notice::Started { node, now }) => {
            tracing::info!(event = "patrol_started", node, fleet_time_s = now)
        }
        Some(Notice::PeerLost { peer, now, told }) => tracing::warn!(
            event = "peer_lost",
            peer,
            told,
            fleet_time_s = now,
            wall_unix_s = unix_now()
        ),
        Some(Notice::PeerBack { peer, now }) => tracing::info!(
            event = "peer_back",
            peer,
            fleet_time_s = now,
            wall_unix_s = unix_now()
        ),
        Some(Notice::Decided {
            node,
            goal,
            next,
            now,
        }) => tracing::debug!(event = "decided", node, goal, next, fleet_time_s = now),
        None => {}
    }
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}
