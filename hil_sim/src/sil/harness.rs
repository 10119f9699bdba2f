//! The harness's own place on the fleet: its Zenoh peer, the subscribers
//! that record every frame and liveliness change (and keep what the world
//! needs: goals, telemetry, latencies, counts), the recorder, the view's
//! feed with its MCAP file and live server, and publishing the clock and
//! the robots' frames under the harness's boot. It owns those resources and
//! closes them in order; it must not move robots nor decide faults.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};

use firmware_agent::config::AgentConfig;
use firmware_agent::link::{LinkSettings, zenoh_config};
use firmware_agent::map::Map;
use foxglove::WebSocketServerHandle;
use nalgebra::Point2;
use proto::keys::{Key, RobotTopic, Wildcard};
use proto::{
    AgentId, Body, Envelope, FleetId, FleetKey, MAX_ENCODED_LEN, MONITOR_ID, Message, NodeId,
};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use super::clock::unix_ns;
use super::config::io;
use super::output::{FrameCounts, Latency};
use super::record::{Header, LOG_VERSION, Record, Recorder};
use super::{SilConfig, SilError};
use crate::view::{self, channels::HarnessEvent, channels::Viewer, state::FleetView};

/// A robot's latest goal: the node and where it is.
pub(super) type Goal = (NodeId, Point2<f32>);

/// State shared with Zenoh's callbacks.
pub(super) struct Shared {
    key: FleetKey,
    sim_bits: AtomicU64,
    goals: Mutex<Vec<Option<Goal>>>,
    telemetry: Mutex<Vec<Option<serde_json::Value>>>,
    alive_tokens: Mutex<Vec<bool>>,
    latencies_ns: Mutex<Vec<u64>>,
    /// Liveliness tokens seen: (agent, up, fleet time).
    tokens: Mutex<Vec<(AgentId, bool, f64)>>,
    counts: Mutex<FrameCounts>,
    /// Live agents right now, to count message copies (as the world does).
    live: AtomicU64,
    copies: AtomicU64,
}

impl Shared {
    fn sim_s(&self) -> f64 {
        f64::from_bits(self.sim_bits.load(Ordering::Relaxed))
    }

    /// Every robot's latest goal frame.
    pub fn goals(&self) -> Vec<Option<Goal>> {
        self.goals.lock().map(|g| g.clone()).unwrap_or_default()
    }

    /// Forgets robot `i`'s goal (its agent is gone or starts again).
    pub fn clear_goal(&self, i: usize) {
        if let Ok(mut g) = self.goals.lock()
            && let Some(slot) = g.get_mut(i)
        {
            *slot = None;
        }
    }

    /// Takes agent `i`'s latest telemetry document.
    pub fn take_telemetry(&self, i: usize) -> Option<serde_json::Value> {
        self.telemetry
            .lock()
            .ok()
            .and_then(|mut t| t.get_mut(i).and_then(Option::take))
    }

    /// Every agent's latest telemetry document.
    pub fn telemetry(&self) -> Vec<Option<serde_json::Value>> {
        self.telemetry.lock().map(|t| t.clone()).unwrap_or_default()
    }

    /// Whether agent `i`'s liveliness token is up.
    pub fn token_up(&self, i: usize) -> bool {
        self.alive_tokens
            .lock()
            .map(|a| a.get(i).copied().unwrap_or(false))
            .unwrap_or(false)
    }

    /// Every liveliness change seen: (agent, up, fleet time).
    pub fn tokens(&self) -> Vec<(AgentId, bool, f64)> {
        self.tokens.lock().map(|t| t.clone()).unwrap_or_default()
    }

    /// How many agents are live now (each peer message counts a copy for
    /// every other live agent, as the world counts them).
    pub fn set_live(&self, count: usize) {
        self.live.store(count as u64, Ordering::Relaxed);
    }

    /// Message copies counted so far.
    pub fn copies(&self) -> u64 {
        self.copies.load(Ordering::Relaxed)
    }

    pub fn frame_counts(&self) -> FrameCounts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }

    /// The peer messages' delivery latency (sender's Zenoh timestamp to the
    /// harness's reception).
    pub fn latency(&self) -> Option<Latency> {
        let mut l = self.latencies_ns.lock().ok()?.clone();
        if l.is_empty() {
            return None;
        }
        l.sort_unstable();
        let at = |q: f64| l[((l.len() - 1) as f64 * q).round() as usize] as f64 / 1e3;
        Some(Latency {
            samples: l.len(),
            median_us: at(0.5),
            p99_us: at(0.99),
            max_us: at(1.0),
        })
    }
}

pub(super) struct Harness {
    shared: Arc<Shared>,
    session: zenoh::Session,
    subscribers: [Subscriber<()>; 2],
    recorder: Recorder,
    events: mpsc::Sender<Record>,
    feed: view::feed::Feed,
    view: view::feed::FeedSender,
    viewer: Arc<Viewer>,
    mcap: view::sinks::Mcap,
    live: Option<WebSocketServerHandle>,
    key: FleetKey,
    fleet: FleetId,
    /// The harness's own boot count: a second harness on the same fleet (a
    /// rerun) starts above this one's, so its frames are not taken as
    /// replays.
    boot: u32,
    /// The step's sequence number (every frame of a step carries it).
    seq: u32,
    buf: Vec<u8>,
    pub log_path: PathBuf,
    pub mcap_path: PathBuf,
}

/// What closing the harness leaves: the frames the view refused.
pub(super) struct Closed {
    pub view_refused_frames: u64,
}

impl Harness {
    /// Opens the run log, the recording (and the live view, if asked), and
    /// the harness's Zenoh peer on `cfg.base_port` with its subscribers.
    pub fn open(
        cfg: &SilConfig,
        map: &Map,
        configs: &[AgentConfig],
        key: FleetKey,
    ) -> Result<Harness, SilError> {
        let sc = &cfg.scenario;
        let log_path = cfg.out_dir.join("run.log");
        let recorder = Recorder::create(
            &log_path,
            Header {
                version: LOG_VERSION,
                fleet: cfg.fleet,
                scenario: serde_json::to_value(sc).unwrap_or_default(),
                agents: configs.iter().map(AgentConfig::redacted).collect(),
            },
        )
        .map_err(io(format!("create {}", log_path.display())))?;
        let mcap_path = cfg.out_dir.join("run.mcap");
        let viewer = Arc::new(Viewer::new(
            FleetView::new(map.clone(), sc.agents),
            cfg.fleet,
            key.clone(),
            cfg.scale,
        ));
        let view_error = |e: view::sinks::SinkError| SilError::View(e.to_string());
        let mcap = view::sinks::record(viewer.context(), &mcap_path).map_err(view_error)?;
        run_metadata(&mcap, &mcap_path, cfg, map, configs).map_err(view_error)?;
        let live = match &cfg.monitor {
            Some(address) => Some(
                view::sinks::serve(
                    viewer.context(),
                    address,
                    &format!("hil-sim sil, fleet {}", cfg.fleet),
                )
                .map_err(view_error)?,
            ),
            None => None,
        };

        let n = sc.agents;
        let shared = Arc::new(Shared {
            key: key.clone(),
            sim_bits: AtomicU64::new(0f64.to_bits()),
            goals: Mutex::new(vec![None; n]),
            telemetry: Mutex::new(vec![None; n]),
            alive_tokens: Mutex::new(vec![false; n]),
            latencies_ns: Mutex::new(Vec::new()),
            tokens: Mutex::new(Vec::new()),
            counts: Mutex::new(FrameCounts::default()),
            live: AtomicU64::new(n as u64),
            copies: AtomicU64::new(0),
        });

        let settings = LinkSettings {
            listen: vec![format!("tcp/127.0.0.1:{}", cfg.base_port)],
            connect: Vec::new(),
            lease_ms: cfg.lease_ms,
            ..LinkSettings::default()
        };
        let zerr = |e: zenoh::Error| SilError::Zenoh(e.to_string());
        let zconf = zenoh_config(&settings).map_err(|e| SilError::Zenoh(e.to_string()))?;
        let session = zenoh::open(zconf).wait().map_err(zerr)?;

        let feed = view::feed::Feed::start(viewer.clone());
        let (sh, tx, v) = (shared.clone(), recorder.sender(), feed.sender());
        let all = session
            .declare_subscriber(Wildcard::All.to_key_string(cfg.fleet).as_str())
            .callback(move |sample| on_frame(&sh, &tx, &v, &sample))
            .wait()
            .map_err(zerr)?;
        let (sh, tx, v) = (shared.clone(), recorder.sender(), feed.sender());
        let alive = session
            .liveliness()
            .declare_subscriber(Wildcard::Alive.to_key_string(cfg.fleet).as_str())
            .history(true)
            .callback(move |sample| on_token(&sh, &tx, &v, &sample))
            .wait()
            .map_err(zerr)?;
        Ok(Harness {
            events: recorder.sender(),
            view: feed.sender(),
            shared,
            session,
            subscribers: [all, alive],
            recorder,
            feed,
            viewer,
            mcap,
            live,
            key,
            fleet: cfg.fleet,
            boot: firmware_agent::boot::from_clock(),
            seq: 0,
            buf: vec![0u8; MAX_ENCODED_LEN],
            log_path,
            mcap_path,
        })
    }

    /// Logs a harness event (a spawn, a kill, ...) at fleet time `sim_s`,
    /// for the run log and the view.
    pub fn event(&self, event: &str, agent: Option<AgentId>, sim_s: f64) {
        let now = unix_ns();
        self.view.harness_event(
            HarnessEvent {
                sim_s,
                event: event.into(),
                agent,
            },
            now,
        );
        let _ = self.events.send(Record::Event {
            wall_ns: now,
            sim_s,
            event: event.into(),
            agent,
        });
    }

    /// The fleet time frames seen from now on are recorded at.
    pub fn set_time(&self, t: f64) {
        self.shared.sim_bits.store(t.to_bits(), Ordering::Relaxed);
    }

    /// The step's clock: the view's, and the clock frame
    /// (`magec/<fleet>/clock`), under the step's new sequence number.
    pub fn clock(&mut self, t: f64) {
        self.seq = self.seq.wrapping_add(1);
        self.view.harness_clock(t, unix_ns());
        self.publish(
            Key::Clock { fleet: self.fleet },
            Body::Clock { time_s: t },
            MONITOR_ID,
            t,
        );
    }

    /// Publishes `body` on `to` as `sender`, with the step's sequence number.
    pub fn publish(&mut self, to: Key, body: Body, sender: AgentId, t: f64) {
        let msg = Message {
            envelope: Envelope {
                fleet: self.fleet,
                sender,
                boot: self.boot,
                seq: self.seq,
                time_s: t,
            },
            body,
        };
        if let Ok(frame) = proto::encode(&msg, &self.key, &mut self.buf) {
            let _ = self
                .session
                .put(to.to_key_string().as_str(), frame.to_vec())
                .wait();
        }
    }

    /// Robot `id`'s frame on `topic`.
    pub fn publish_robot(&mut self, id: AgentId, topic: RobotTopic, body: Body, t: f64) {
        let key = Key::Robot {
            fleet: self.fleet,
            id,
            topic,
        };
        self.publish(key, body, id, t);
    }

    /// Sends the view's scene.
    pub fn publish_view(&self) {
        self.view.publish(unix_ns());
    }

    /// What the callbacks keep.
    pub fn shared(&self) -> &Shared {
        &self.shared
    }

    /// Closes the subscribers and the session, then writes out the run log
    /// and the recording (and stops the live view); the callbacks' state
    /// is returned for the report.
    pub fn close(self) -> Result<(Closed, Arc<Shared>), SilError> {
        let Harness {
            shared,
            session,
            subscribers,
            recorder,
            events,
            feed,
            view,
            viewer,
            mcap,
            live,
            log_path,
            mcap_path,
            ..
        } = self;
        drop(subscribers);
        let _ = session.close().wait();
        drop(view);
        feed.finish();
        drop(events);
        let _ = recorder
            .finish()
            .map_err(io(format!("write {}", log_path.display())))?;
        if let Some(server) = live {
            view::sinks::stop(server);
        }
        let view_refused_frames = viewer.refusals().frames;
        view::sinks::close(mcap, &mcap_path).map_err(|e| SilError::View(e.to_string()))?;
        Ok((
            Closed {
                view_refused_frames,
            },
            shared,
        ))
    }
}

/// The recording's metadata: the run (scenario, agents' configurations with
/// the key redacted, as the JSON-lines log's header), the map (so that a
/// recording needs nothing beside it) and the versions.
fn run_metadata(
    mcap: &view::sinks::Mcap,
    path: &std::path::Path,
    cfg: &SilConfig,
    map: &Map,
    configs: &[AgentConfig],
) -> Result<(), view::sinks::SinkError> {
    let header = Header {
        version: LOG_VERSION,
        fleet: cfg.fleet,
        scenario: serde_json::to_value(&cfg.scenario).unwrap_or_default(),
        agents: configs.iter().map(AgentConfig::redacted).collect(),
    };
    let run = std::collections::BTreeMap::from([
        (
            "header".to_string(),
            serde_json::to_string(&header).unwrap_or_default(),
        ),
        ("harness".to_string(), "hil-sim sil".to_string()),
        ("speedup".to_string(), cfg.speedup.to_string()),
    ]);
    view::sinks::run_metadata(mcap, path, run, map)
}

/// A liveliness change of an agent's token: kept, recorded, shown.
fn on_token(
    sh: &Shared,
    tx: &mpsc::Sender<Record>,
    view: &view::feed::FeedSender,
    sample: &zenoh::sample::Sample,
) {
    let Some(Key::Alive { id, .. }) = Key::parse(sample.key_expr().as_str()) else {
        return;
    };
    let up = sample.kind() == zenoh::sample::SampleKind::Put;
    if let Ok(mut a) = sh.alive_tokens.lock()
        && let Some(slot) = a.get_mut(usize::from(id))
    {
        *slot = up;
    }
    if let Ok(mut t) = sh.tokens.lock() {
        t.push((id, up, sh.sim_s()));
    }
    let now = unix_ns();
    let event = if up { "token_up" } else { "token_down" };
    view.token(id, up, now);
    view.harness_event(
        HarnessEvent {
            sim_s: sh.sim_s(),
            event: event.into(),
            agent: Some(id),
        },
        now,
    );
    let _ = tx.send(Record::Event {
        wall_ns: now,
        sim_s: sh.sim_s(),
        event: event.into(),
        agent: Some(id),
    });
}

/// Handles one frame seen on the fleet's keys: record it, and keep what the
/// harness needs (goals, telemetry, latency, counts).
fn on_frame(
    sh: &Shared,
    tx: &mpsc::Sender<Record>,
    view: &view::feed::FeedSender,
    sample: &zenoh::sample::Sample,
) {
    let now = unix_ns();
    let key_text = sample.key_expr().as_str();
    let bytes = sample.payload().to_bytes();
    view.frame(key_text, bytes.to_vec(), now);
    let _ = tx.send(Record::Frame {
        wall_ns: now,
        sim_s: sh.sim_s(),
        key: key_text.to_string(),
        hex: hex::encode(&bytes),
    });
    let key = Key::parse(key_text);
    let Ok(mut counts) = sh.counts.lock() else {
        return;
    };
    counts.total += 1;
    match key {
        Some(Key::Decision { .. }) => counts.decisions += 1,
        Some(Key::Agent { .. }) => {
            counts.peer_messages += 1;
            let live = sh.live.load(Ordering::Relaxed);
            sh.copies
                .fetch_add(live.saturating_sub(1), Ordering::Relaxed);
            if let Some(ts) = sample.timestamp() {
                let sent = ts.get_time().as_nanos();
                if let Ok(mut l) = sh.latencies_ns.lock() {
                    l.push(now.saturating_sub(sent));
                }
            }
        }
        Some(Key::Robot {
            id,
            topic: RobotTopic::Goal,
            ..
        }) => {
            counts.goals += 1;
            if let Ok(Message {
                body: Body::Goal { node, x_m, y_m },
                ..
            }) = proto::decode(&bytes, &sh.key)
                && let Ok(mut g) = sh.goals.lock()
                && let Some(slot) = g.get_mut(usize::from(id))
            {
                *slot = Some((node, Point2::new(x_m, y_m)));
            }
        }
        Some(Key::Telemetry { id, .. }) => {
            counts.telemetry += 1;
            if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes)
                && let Ok(mut t) = sh.telemetry.lock()
                && let Some(slot) = t.get_mut(usize::from(id))
            {
                *slot = Some(v);
            }
        }
        _ => counts.harness += 1,
    }
}
