//! `hil-sim monitor`: joins a live fleet's Zenoh network read-only and
//! serves the fleet view to Foxglove (or Lichtblick).
//!
//! Owns the monitor's Zenoh session (subscribers only: it declares no
//! publisher, no queryable and no liveliness token, so no agent ever counts
//! it as a peer) and its pacing. It takes an agent's configuration file for
//! everything the fleet is (fleet id and size, map, key, endpoints, TLS,
//! lease) so that it joins exactly as an agent does; it never listens, it
//! only connects.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use firmware_agent::config::AgentConfig;
use firmware_agent::link::{LinkSettings, zenoh_config};
use proto::keys::{Key, Wildcard};
use zenoh::Wait;

use super::channels::Viewer;
use super::feed::Feed;
use super::frames::Refusals;
use super::scale::IdlenessScale;
use super::sinks;
use super::state::FleetView;

/// How to watch.
#[derive(Clone, Debug)]
pub struct MonitorConfig {
    /// The configuration of any agent of the fleet.
    pub agent: AgentConfig,
    /// Endpoints to connect to besides the agent's own `connect` list.
    pub connect: Vec<String>,
    /// Where the Foxglove WebSocket server listens (`HOST:PORT`).
    pub address: String,
    /// Scene, idleness and robots publications per second (wall).
    pub rate_hz: f64,
    pub scale: IdlenessScale,
    /// Stop after this long (`None`: until SIGINT or SIGTERM).
    pub duration: Option<Duration>,
    /// Also record what is served to this MCAP file.
    pub record: Option<std::path::PathBuf>,
}

/// What the monitor saw, printed when it stops.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MonitorReport {
    pub frames: u64,
    pub refused_frames: u64,
    pub refused_telemetry: u64,
    pub publications: u64,
    pub port: u16,
}

/// Why the monitor could not run.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error("rate must be a positive number of publications per second, got {0}")]
    Rate(f64),
    #[error("the agent configuration: {0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Sink(#[from] sinks::SinkError),
}

/// The current UNIX time in nanoseconds (the live view's log times).
pub fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Subscribes `feed` to every frame and liveliness token of its fleet on
/// `session`; the returned handles keep the subscriptions.
pub fn subscribe(
    session: &zenoh::Session,
    feed: &Feed,
    fleet: proto::FleetId,
    seen: Arc<std::sync::atomic::AtomicU64>,
) -> Result<(impl Drop + use<>, impl Drop + use<>), zenoh::Error> {
    let v = feed.sender();
    let frames = session
        .declare_subscriber(Wildcard::All.to_key_string(fleet).as_str())
        .callback(move |sample| {
            seen.fetch_add(1, Ordering::Relaxed);
            let bytes = sample.payload().to_bytes().to_vec();
            v.frame(sample.key_expr().as_str(), bytes, unix_ns());
        })
        .wait()?;
    let v = feed.sender();
    let tokens = session
        .liveliness()
        .declare_subscriber(Wildcard::Alive.to_key_string(fleet).as_str())
        .history(true)
        .callback(move |sample| {
            if let Some(Key::Alive { id, .. }) = Key::parse(sample.key_expr().as_str()) {
                let up = sample.kind() == zenoh::sample::SampleKind::Put;
                v.token(id, up, unix_ns());
            }
        })
        .wait()?;
    Ok((frames, tokens))
}

/// Runs the monitor until stopped.
pub fn run(cfg: &MonitorConfig) -> Result<MonitorReport, MonitorError> {
    if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
        return Err(MonitorError::Rate(cfg.rate_hz));
    }
    let a = &cfg.agent;
    let key = a
        .fleet_key
        .key()
        .map_err(|e| MonitorError::Config(format!("fleet_key: {e}")))?;
    let map = a
        .load_map()
        .map_err(|e| MonitorError::Config(e.to_string()))?;
    let settings = LinkSettings {
        listen: Vec::new(),
        connect: a.link.connect.iter().chain(&cfg.connect).cloned().collect(),
        ..a.link.clone()
    };
    let zconf = zenoh_config(&settings).map_err(|e| MonitorError::Config(e.to_string()))?;
    let viewer = Arc::new(Viewer::new(
        FleetView::new(map.clone(), a.fleet_size),
        a.fleet,
        key,
        cfg.scale,
    ));
    let server = sinks::serve(
        viewer.context(),
        &cfg.address,
        &format!("magec fleet {}", a.fleet),
    )?;
    let recording = match &cfg.record {
        None => None,
        Some(path) => {
            let mcap = sinks::record(viewer.context(), path)?;
            let run = std::collections::BTreeMap::from([
                ("harness".to_string(), "hil-sim monitor".to_string()),
                (
                    "agent_config".to_string(),
                    serde_json::to_string(&a.redacted()).unwrap_or_default(),
                ),
            ]);
            sinks::run_metadata(&mcap, path, run, &map)?;
            Some((mcap, path))
        }
    };
    let session = zenoh::open(zconf)
        .wait()
        .map_err(|e| MonitorError::Zenoh(e.to_string()))?;
    let seen = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let feed = Feed::start(viewer.clone());
    let publisher = feed.sender();
    let subs = subscribe(&session, &feed, a.fleet, seen.clone())
        .map_err(|e| MonitorError::Zenoh(e.to_string()))?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())
            .map_err(|e| MonitorError::Config(format!("signal handler: {e}")))?;
    }
    let port = server.port();
    eprintln!(
        "hil-sim monitor: fleet {} ({} robots, map {}): Foxglove WebSocket on ws://{}:{port}",
        a.fleet,
        a.fleet_size,
        a.map,
        sinks::parse_address(&cfg.address)?.0
    );
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let started = Instant::now();
    let mut publications = 0;
    while !stop.load(Ordering::Relaxed) && cfg.duration.is_none_or(|d| started.elapsed() < d) {
        publisher.publish(unix_ns());
        publications += 1;
        std::thread::sleep(period);
    }
    drop(subs);
    let _ = session.close().wait();
    drop(publisher);
    feed.finish();
    sinks::stop(server);
    if let Some((mcap, path)) = recording {
        sinks::close(mcap, path)?;
    }
    let Refusals { frames, telemetry } = viewer.refusals();
    Ok(MonitorReport {
        frames: seen.load(Ordering::Relaxed),
        refused_frames: frames,
        refused_telemetry: telemetry,
        publications,
        port,
    })
}
