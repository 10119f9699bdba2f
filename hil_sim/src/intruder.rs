//! An intruder on the fleet's network, for testing that the agents refuse
//! what they should: `hil-sim intruder`.
//!
//! It joins the fleet's Zenoh network like any peer, but without the fleet
//! key. It listens to everything (frames are authenticated, not encrypted,
//! so it can read the clock and capture genuine frames), and from `from_s`
//! to `until_s` of fleet time, once every `period_s`, it attacks:
//!
//! - **forged** frames, tagged with a key of its own: a belief digest and
//!   visits that claim every node was just visited (which would blind a
//!   fleet that believed them), a clock tick far ahead, and a pose for a
//!   robot, all in a real agent's name and under the highest boot count;
//! - **replays** of genuine frames it captured, unchanged, on their own keys;
//! - **malformed** frames: random bytes of random length on peer, robot and
//!   clock keys.
//!
//! It counts what it published per target, so a test can check that every
//! agent refused every attack frame it received ([`IntruderReport::expected`]).
//!
//! It never holds the fleet key, and it must not judge the agents: it only
//! publishes and counts, and a test compares each agent's refusals with
//! `IntruderReport::expected`.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use firmware_agent::link::{LinkSettings, zenoh_config};
use proto::keys::{AgentTopic, Key, RobotTopic, Wildcard};
use proto::{
    AgentId, Body, Envelope, FleetId, FleetKey, LastVisitVec, MAX_ENCODED_LEN, MAX_IDLENESS_NODES,
    MONITOR_ID, Message, NodeId, TAG_LEN,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use zenoh::Wait;

/// What the intruder does and where.
#[derive(Clone, Debug)]
pub struct IntruderConfig {
    /// Zenoh endpoints to connect to (the harness and every agent: peers do
    /// not forward for each other).
    pub connect: Vec<String>,
    pub fleet: FleetId,
    /// Agents in the fleet (ids `0..agents`) and nodes of the map.
    pub agents: usize,
    pub nodes: usize,
    /// Fleet time window of the attack, and one round every `period_s`.
    pub from_s: f64,
    pub until_s: f64,
    pub period_s: f64,
    /// Malformed frames per round.
    pub flood: usize,
    /// Give up if the fleet clock is not heard for this long (wall time).
    pub silence_timeout: Duration,
    pub seed: u64,
}

/// What the intruder published, by kind and by target.
#[derive(Clone, Debug, Default, Serialize, serde::Deserialize, PartialEq)]
pub struct IntruderReport {
    pub rounds: u64,
    pub forged: u64,
    pub replayed: u64,
    pub malformed: u64,
    /// Genuine frames seen (the pool replays are drawn from).
    pub captured: u64,
    /// Attack frames published on each agent's peer keys (`agent/<i>/...`),
    /// on each robot's keys (`robot/<i>/...`), and on the clock.
    pub on_agent_keys: Vec<u64>,
    pub on_robot_keys: Vec<u64>,
    pub on_clock: u64,
}

impl IntruderReport {
    /// Attack frames agent `id` receives and must refuse: those on every
    /// other agent's peer keys (its own are dropped by its link as echoes),
    /// on its robot's keys and on the clock.
    pub fn expected(&self, id: usize) -> u64 {
        let peers: u64 = self
            .on_agent_keys
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != id)
            .map(|(_, n)| n)
            .sum();
        peers + self.on_robot_keys.get(id).copied().unwrap_or(0) + self.on_clock
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IntruderError {
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("the fleet clock was not heard for {0:?}")]
    Silence(Duration),
    #[error("{0}")]
    Config(String),
}

/// Most captured frames kept for replays.
const CAPTURE_POOL: usize = 256;

#[derive(Default)]
struct Heard {
    clock_s: Option<f64>,
    /// Genuine peer frames: key and bytes.
    pool: VecDeque<(String, Vec<u8>)>,
    captured: u64,
}

/// Reads a frame's message without checking its tag, as anyone on the
/// network can.
fn peek(frame: &[u8]) -> Option<Message> {
    let payload = frame.get(..frame.len().checked_sub(TAG_LEN)?)?;
    let (_, msg) = postcard::from_bytes::<(u8, Message)>(payload).ok()?;
    Some(msg)
}

/// Runs the attack and reports what was published.
pub fn run(cfg: &IntruderConfig) -> Result<IntruderReport, IntruderError> {
    if cfg.agents == 0 || cfg.nodes == 0 || !(cfg.period_s.is_finite() && cfg.period_s > 0.0) {
        return Err(IntruderError::Config(
            "agents, nodes and period_s must be positive".into(),
        ));
    }
    let settings = LinkSettings {
        listen: vec!["tcp/127.0.0.1:0".into()],
        connect: cfg.connect.clone(),
        lease_ms: 1000,
        ..LinkSettings::default()
    };
    let zerr = |e: zenoh::Error| IntruderError::Zenoh(e.to_string());
    let zconf = zenoh_config(&settings).map_err(|e| IntruderError::Zenoh(e.to_string()))?;
    let session = zenoh::open(zconf).wait().map_err(zerr)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut own_secret = [0u8; 32];
    rng.fill(&mut own_secret);
    let forger = FleetKey::new(&own_secret).map_err(|e| IntruderError::Config(e.to_string()))?;
    let heard = Arc::new(Mutex::new(Heard::default()));
    let (h, mine) = (heard.clone(), forger.clone());
    let _sub = session
        .declare_subscriber(Wildcard::All.to_key_string(cfg.fleet).as_str())
        .callback(move |sample| overhear(&h, &mine, &sample))
        .wait()
        .map_err(zerr)?;

    let mut attacker = Attacker {
        cfg,
        session: &session,
        forger,
        rng,
        buf: vec![0u8; MAX_ENCODED_LEN],
        report: IntruderReport {
            on_agent_keys: vec![0; cfg.agents],
            on_robot_keys: vec![0; cfg.agents],
            ..IntruderReport::default()
        },
    };
    let mut next_round = cfg.from_s;
    let mut last_tick = (f64::NEG_INFINITY, Instant::now());
    loop {
        let (now, captured, pool) = {
            let h = heard
                .lock()
                .map_err(|_| IntruderError::Config("poisoned".into()))?;
            (h.clock_s, h.captured, h.pool.clone())
        };
        attacker.report.captured = captured;
        match now {
            Some(t) if t > last_tick.0 => last_tick = (t, Instant::now()),
            _ if last_tick.1.elapsed() > cfg.silence_timeout => {
                return Err(IntruderError::Silence(cfg.silence_timeout));
            }
            _ => {}
        }
        let Some(now) = now else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        if now >= cfg.until_s {
            break;
        }
        if now < next_round {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        next_round = now + cfg.period_s;
        attacker.round(now, &pool);
    }
    let report = attacker.report;
    let _ = session.close().wait();
    Ok(report)
}

/// What the intruder does with a frame it overhears on the fleet's keys:
/// the clock's time, and a pool of reliably sent agent frames to replay.
fn overhear(heard: &Mutex<Heard>, mine: &FleetKey, sample: &zenoh::sample::Sample) {
    let key = sample.key_expr().as_str().to_string();
    let bytes = sample.payload().to_bytes().to_vec();
    // Zenoh hands a session its own publications too: skip the
    // intruder's forgeries (its far-ahead clock would end the attack).
    if let Some(split) = bytes.len().checked_sub(TAG_LEN)
        && mine.verify(&bytes[..split], &bytes[split..])
    {
        return;
    }
    let Ok(mut h) = heard.lock() else { return };
    match Key::parse(&key) {
        Some(Key::Clock { .. }) => {
            if let Some(Message {
                body: Body::Clock { time_s },
                ..
            }) = peek(&bytes)
            {
                h.clock_s = Some(h.clock_s.map_or(time_s, |t: f64| t.max(time_s)));
            }
        }
        // Only reliably sent topics: a best-effort state message the
        // network dropped would, replayed, be its first delivery —
        // accepted, rightly, as a late genuine frame.
        Some(Key::Agent { topic, .. }) if topic != AgentTopic::State && peek(&bytes).is_some() => {
            h.captured += 1;
            if h.pool.len() == CAPTURE_POOL {
                h.pool.pop_front();
            }
            h.pool.push_back((key, bytes));
        }
        _ => {}
    }
}

/// The attack's state: its session, its own key, its random stream and
/// what it has sent so far.
struct Attacker<'a> {
    cfg: &'a IntruderConfig,
    session: &'a zenoh::Session,
    forger: FleetKey,
    rng: ChaCha8Rng,
    buf: Vec<u8>,
    report: IntruderReport,
}

impl Attacker<'_> {
    /// One round at fleet time `now`: forgeries in a victim's name, replays
    /// of captured frames, and malformed bytes.
    fn round(&mut self, now: f64, pool: &VecDeque<(String, Vec<u8>)>) {
        self.report.rounds += 1;
        let victim = (self.report.rounds as usize) % self.cfg.agents;
        // The encoding buffer is taken out while a frame in it is published.
        let mut buf = std::mem::take(&mut self.buf);
        for (key, msg) in self.forgeries(victim as AgentId, now) {
            if let Ok(frame) = proto::encode(&msg, &self.forger, &mut buf) {
                self.put(key, frame);
                self.report.forged += 1;
            }
        }
        self.buf = buf;
        // Replays of genuine frames, as captured.
        for _ in 0..pool.len().min(self.cfg.agents) {
            let (key, bytes) = &pool[self.rng.random_range(0..pool.len())];
            if let Some(key) = Key::parse(key) {
                self.put(key, bytes);
                self.report.replayed += 1;
            }
        }
        // Malformed bytes on every kind of key an agent listens to.
        let fleet = self.cfg.fleet;
        for i in 0..self.cfg.flood {
            let len = self.rng.random_range(0..=120usize);
            let bytes: Vec<u8> = (0..len).map(|_| self.rng.random()).collect();
            let id = self.rng.random_range(0..self.cfg.agents) as AgentId;
            let key = match i % 3 {
                0 => Key::agent(fleet, id, AgentTopic::Visit),
                1 => Key::Robot {
                    fleet,
                    id,
                    topic: RobotTopic::Sense,
                },
                _ => Key::Clock { fleet },
            };
            self.put(key, &bytes);
            self.report.malformed += 1;
        }
    }

    /// Forged frames, in `victim`'s name: everything "just visited" (a
    /// digest and visits), a clock far ahead, and a pose.
    fn forgeries(&self, victim: AgentId, now: f64) -> Vec<(Key, Message)> {
        let (fleet, nodes, round) = (self.cfg.fleet, self.cfg.nodes, self.report.rounds);
        let envelope = Envelope {
            fleet,
            sender: victim,
            boot: u32::MAX,
            seq: round as u32,
            time_s: now,
        };
        let all_now: LastVisitVec = (0..nodes.min(MAX_IDLENESS_NODES)).map(|_| now).collect();
        let mut forged = vec![(
            Key::agent(fleet, victim, AgentTopic::Belief),
            Message {
                envelope,
                body: Body::BeliefDigest {
                    first: 0,
                    last_visit_s: all_now,
                },
            },
        )];
        for k in 0..4 {
            let node = ((round as usize * 4 + k) % nodes) as NodeId;
            forged.push((
                Key::agent(fleet, victim, AgentTopic::Visit),
                Message {
                    envelope,
                    body: Body::Visit { node, time_s: now },
                },
            ));
        }
        forged.push((
            Key::Clock { fleet },
            Message {
                envelope: Envelope {
                    sender: MONITOR_ID,
                    ..envelope
                },
                body: Body::Clock {
                    time_s: now + 10_000.0,
                },
            },
        ));
        forged.push((
            Key::Robot {
                fleet,
                id: victim,
                topic: RobotTopic::Pose,
            },
            Message {
                envelope,
                body: Body::Pose {
                    x_m: 0.0,
                    y_m: 0.0,
                    heading_rad: 0.0,
                },
            },
        ));
        forged
    }

    /// Publishes `bytes` on `key`, counted by the key's kind.
    fn put(&mut self, key: Key, bytes: &[u8]) {
        let r = &mut self.report;
        match key {
            Key::Agent { id, .. } => r.on_agent_keys[usize::from(id)] += 1,
            Key::Robot { id, .. } => r.on_robot_keys[usize::from(id)] += 1,
            Key::Clock { .. } => r.on_clock += 1,
            _ => {}
        }
        let _ = self
            .session
            .put(key.to_key_string().as_str(), bytes.to_vec())
            .wait();
    }
}
