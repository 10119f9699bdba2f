//! The agent's Zenoh transport: one session per agent (a peer, or a
//! router's client: [`LinkMode`]), the fleet's key expressions (see
//! [`proto::keys`]), and a hand-off to the control loop that can never stall
//! either side.
//!
//! # Why ring buffers between Zenoh and the loop
//!
//! Zenoh delivers samples on its own runtime threads. If a subscriber's
//! handler blocks (the default FIFO channel does when full), the whole
//! session's receive path stops, every other subscriber included: measured
//! here, see `reference/rust_deps.md`. The agent's loop, for its part, must
//! never wait on the network and must not allocate after start-up. So every
//! subscriber here is a *callback* that copies the payload into a fixed-size
//! [`Inbound`] and pushes it into a preallocated
//! [`crossbeam_queue::ArrayQueue`] with `force_push`: when the loop falls
//! behind, the oldest frame is evicted (and counted) rather than the session
//! held up. Old peer messages are the ones worth losing: the belief merge is
//! idempotent and the belief digest lets a peer catch up. The callback then
//! unparks the owner thread so a loop that sleeps with
//! [`std::thread::park_timeout`] wakes at once.
//!
//! Three rings, drained in this order by [`Link::try_recv`]:
//! - liveliness (peer up/down), so a flood of clock ticks can never evict
//!   the one `PeerDown` that tells the agent a robot is gone;
//! - control (the robot base's pose and sensing, the simulation clock);
//! - peers (other agents' messages, capacity chosen by the caller).
//!
//! # Why explicit endpoints
//!
//! Zenoh's defaults listen on every interface (`tcp/[::]:0`) and scout by
//! UDP multicast. On a test machine that joins unrelated runs together and
//! opens ports to the outside; on a robot it makes the radio topology depend
//! on whatever else is on the network. [`zenoh_config`] therefore turns
//! multicast scouting off and uses the listen and connect endpoints exactly
//! as given. Gossip scouting stays on: it only speaks over sessions already
//! established, and lets peers that share one listener find each other.
//!
//! # TLS
//!
//! With the `tls` cargo feature, endpoints may be `tls/HOST:PORT` and
//! [`LinkSettings::tls`] names the fleet CA, this robot's certificate and
//! its private key (PEM files; `docs/deployment.md` says how to make them).
//! By default the TLS is mutual: a listener accepts only peers whose
//! certificate chains to the fleet CA, and a connecting agent checks that
//! the peer's certificate is for the host it dialled. Zenoh reads the files
//! itself; the settings carry paths only, so no key material ever sits in a
//! configuration, a log line or an error message. Once `tls` is set every
//! endpoint must be `tls/` except plaintext ones on a loopback address (a
//! robot base's bridge on the same computer), and Zenoh is told to open and
//! accept no other protocol, so a peer that gossips a plaintext locator is
//! not dialled.
//!
//! `settings` holds what a link is configured with and its translation to
//! Zenoh's configuration (every check on it); this module the session, its
//! declarations and the rings.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::Thread;

use crossbeam_queue::ArrayQueue;
use proto::keys::{AgentTopic, Key, RobotTopic, Wildcard};
use proto::{AgentId, FleetId, MAX_ENCODED_LEN};
use zenoh::Wait;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Reliability};
use zenoh::sample::{Sample, SampleKind};

mod settings;

use settings::config_error;

pub use settings::{
    LinkError, LinkMode, LinkSettings, MIN_LEASE_MS, TLS_COMPILED, TlsSettings, zenoh_config,
};

/// Capacity of the control ring (pose, sense, clock). Only the newest few
/// matter: a pose or a clock tick supersedes the previous one.
pub const CONTROL_RING: usize = 64;

/// Capacity of the liveliness ring. Each event is one peer appearing or
/// vanishing, so this covers a whole fleet restarting at once.
pub const LIVELINESS_RING: usize = 64;

/// Where an inbound frame came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Another agent's message on `agent/<from>/<topic>`.
    Peer { from: AgentId, topic: AgentTopic },
    /// This agent's robot base: `robot/<me>/pose`.
    Pose,
    /// This agent's robot sensors: `robot/<me>/sense`.
    Sense,
    /// The fleet clock (the simulator's): `clock`.
    Clock,
    /// A peer's liveliness token appeared (no payload). May repeat for a
    /// peer already known (history and live declarations can overlap), so
    /// treat it as idempotent.
    PeerUp(AgentId),
    /// A peer's liveliness token went away: closed, killed, or silent for
    /// about a lease (no payload).
    PeerDown(AgentId),
}

/// One inbound frame, copied into a fixed buffer so the rings allocate once
/// at [`Link::open`] and never again.
#[derive(Clone, Debug)]
pub struct Inbound {
    pub source: Source,
    /// Bytes used in `bytes`.
    pub len: usize,
    pub bytes: [u8; MAX_ENCODED_LEN],
    /// The sender's Zenoh (HLC) timestamp in nanoseconds since the Unix
    /// epoch, if the sample carried one. A latency measure only between
    /// clocks that agree (one machine, or NTP/PTP-synchronised robots), and
    /// with two caveats from Zenoh's routing: a sample that arrives
    /// *unstamped* (a sender with timestamping off) is stamped by our own
    /// session on arrival, and one stamped more than 500 ms (the HLC's
    /// maximum drift) ahead of our clock is re-stamped with our time; both
    /// then read as zero latency. Conversely an HLC that has seen a peer's
    /// clock a little ahead runs ahead too, so `now - sent` can come out
    /// negative: saturate, do not trust a single sample.
    pub sent_unix_ns: Option<u64>,
}

impl Inbound {
    /// The frame as received (empty for liveliness events).
    pub fn frame(&self) -> &[u8] {
        &self.bytes[..self.len.min(MAX_ENCODED_LEN)]
    }
}

/// What the link dropped, counted since [`Link::open`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Frames evicted from a full ring before the loop read them.
    pub ring_overflow: u64,
    /// Payloads longer than [`proto::MAX_ENCODED_LEN`], dropped.
    pub oversized: u64,
    /// Samples whose key is not a key of this fleet's protocol, dropped.
    pub foreign_keys: u64,
    /// Peer messages sent under this agent's own id (our own publications
    /// coming back, or another process using our id), dropped.
    pub own_echo: u64,
}

/// What the Zenoh callbacks and the loop share.
struct Shared {
    fleet: FleetId,
    me: AgentId,
    owner: Thread,
    liveliness: ArrayQueue<Inbound>,
    control: ArrayQueue<Inbound>,
    peers: ArrayQueue<Inbound>,
    ring_overflow: AtomicU64,
    oversized: AtomicU64,
    foreign_keys: AtomicU64,
    own_echo: AtomicU64,
}

#[derive(Clone, Copy)]
enum Ring {
    Liveliness,
    Control,
    Peers,
}

impl Shared {
    fn count(counter: &AtomicU64) {
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// Copies the sample into an [`Inbound`], pushes it, wakes the owner.
    /// Runs on a Zenoh thread: must not block, panic or allocate.
    fn deliver(&self, ring: Ring, source: Source, sample: &Sample) {
        let payload = sample.payload();
        if payload.len() > MAX_ENCODED_LEN {
            Self::count(&self.oversized);
            return;
        }
        let mut inbound = Inbound {
            source,
            len: 0,
            bytes: [0; MAX_ENCODED_LEN],
            sent_unix_ns: sample.timestamp().map(|t| t.get_time().as_nanos()),
        };
        // Copy slice by slice: `to_bytes` would allocate for a payload that
        // arrived in fragments.
        for slice in payload.slices() {
            let end = inbound.len + slice.len();
            let Some(dst) = inbound.bytes.get_mut(inbound.len..end) else {
                Self::count(&self.oversized);
                return;
            };
            dst.copy_from_slice(slice);
            inbound.len = end;
        }
        let queue = match ring {
            Ring::Liveliness => &self.liveliness,
            Ring::Control => &self.control,
            Ring::Peers => &self.peers,
        };
        if queue.force_push(inbound).is_some() {
            Self::count(&self.ring_overflow);
        }
        self.owner.unpark();
    }

    fn on_peer_message(&self, sample: &Sample) {
        match Key::parse(sample.key_expr().as_str()) {
            Some(Key::Agent { fleet, id, topic }) if fleet == self.fleet => {
                if id == self.me {
                    Self::count(&self.own_echo);
                } else {
                    self.deliver(Ring::Peers, Source::Peer { from: id, topic }, sample);
                }
            }
            _ => Self::count(&self.foreign_keys),
        }
    }

    fn on_liveliness(&self, sample: &Sample) {
        match Key::parse(sample.key_expr().as_str()) {
            Some(Key::Alive { fleet, id }) if fleet == self.fleet => {
                if id == self.me {
                    return;
                }
                let source = match sample.kind() {
                    SampleKind::Put => Source::PeerUp(id),
                    SampleKind::Delete => Source::PeerDown(id),
                };
                self.deliver(Ring::Liveliness, source, sample);
            }
            _ => Self::count(&self.foreign_keys),
        }
    }
}

/// An agent's connection to its fleet: one Zenoh session, its liveliness
/// token, subscribers feeding the rings, and publishers for its own keys.
pub struct Link {
    shared: Arc<Shared>,
    /// Indexed by [`topic_index`].
    agent_publishers: Vec<Publisher<'static>>,
    goal: Publisher<'static>,
    telemetry: Publisher<'static>,
    decision: Publisher<'static>,
    /// Held so they stay declared (dropping one undeclares it).
    _subscribers: Vec<Subscriber<()>>,
    token: Option<LivelinessToken>,
    session: zenoh::Session,
    closed: bool,
}

/// What [`Link::open`] declares on the session.
struct Declared {
    agent_publishers: Vec<Publisher<'static>>,
    goal: Publisher<'static>,
    telemetry: Publisher<'static>,
    decision: Publisher<'static>,
    subscribers: Vec<Subscriber<()>>,
    token: LivelinessToken,
}

fn topic_index(topic: AgentTopic) -> usize {
    match topic {
        AgentTopic::State => 0,
        AgentTopic::Visit => 1,
        AgentTopic::Intent => 2,
        AgentTopic::Belief => 3,
        AgentTopic::Coord => 4,
    }
}

fn zenoh_error(what: &str, key: &str, e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(format!("{what} {key}: {e}"))
}

fn owned_key(key: &str) -> Result<KeyExpr<'static>, LinkError> {
    KeyExpr::try_from(key.to_owned()).map_err(|e| zenoh_error("key expression", key, e))
}

impl Link {
    /// Opens a session for agent `me` of fleet `fleet` and declares
    /// everything the agent needs (all of it allocated here, once):
    ///
    /// - the liveliness token `magec/<fleet>/alive/<me>`;
    /// - a liveliness subscriber on `magec/<fleet>/alive/*` with history, so
    ///   peers already up are reported too ([`Source::PeerUp`] /
    ///   [`Source::PeerDown`]; our own token is ignored);
    /// - subscribers on every agent's messages (`agent/**`; frames under our
    ///   own id are counted as [`LinkStats::own_echo`] and dropped), on
    ///   `robot/<me>/pose`, `robot/<me>/sense` and `clock`;
    /// - publishers for `agent/<me>/*`, `robot/<me>/goal` and
    ///   `telemetry/<me>`, all dropping under congestion rather than
    ///   blocking; `state` and telemetry best effort (the next one
    ///   supersedes a lost one), the others reliable.
    ///
    /// `owner` is the thread to unpark when a frame arrives (the loop's);
    /// `peer_ring` the capacity of the peer-message ring (at least 1).
    ///
    /// Returns once listeners are bound; connections to the `connect`
    /// endpoints are made (and retried) in the background, and announce
    /// themselves as [`Source::PeerUp`].
    pub fn open(
        settings: &LinkSettings,
        fleet: FleetId,
        me: AgentId,
        owner: Thread,
        peer_ring: usize,
    ) -> Result<Link, LinkError> {
        if peer_ring == 0 {
            return Err(config_error("peer_ring", "capacity must be at least 1"));
        }
        let config = zenoh_config(settings)?;
        let shared = Arc::new(Shared {
            fleet,
            me,
            owner,
            liveliness: ArrayQueue::new(LIVELINESS_RING),
            control: ArrayQueue::new(CONTROL_RING),
            peers: ArrayQueue::new(peer_ring),
            ring_overflow: AtomicU64::new(0),
            oversized: AtomicU64::new(0),
            foreign_keys: AtomicU64::new(0),
            own_echo: AtomicU64::new(0),
        });
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| LinkError::Zenoh(format!("opening the session: {e}")))?;

        // From here on, a failure must close the session again.
        let declared = Self::declare(&session, &shared, fleet, me);
        match declared {
            Ok(d) => Ok(Link {
                shared,
                agent_publishers: d.agent_publishers,
                goal: d.goal,
                telemetry: d.telemetry,
                decision: d.decision,
                _subscribers: d.subscribers,
                token: Some(d.token),
                session,
                closed: false,
            }),
            Err(e) => {
                let _ = session.close().wait();
                Err(e)
            }
        }
    }

    fn declare(
        session: &zenoh::Session,
        shared: &Arc<Shared>,
        fleet: FleetId,
        me: AgentId,
    ) -> Result<Declared, LinkError> {
        let mut subscribers = Vec::with_capacity(5);

        // Liveliness first, so the history query sees peers already up.
        let alive = Wildcard::Alive.to_key_string(fleet);
        let s = Arc::clone(shared);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(owned_key(&alive)?)
                .history(true)
                .callback(move |sample| s.on_liveliness(&sample))
                .wait()
                .map_err(|e| zenoh_error("liveliness subscriber on", &alive, e))?,
        );

        let agents = Wildcard::AgentMessages.to_key_string(fleet);
        let s = Arc::clone(shared);
        subscribers.push(
            session
                .declare_subscriber(owned_key(&agents)?)
                .callback(move |sample| s.on_peer_message(&sample))
                .wait()
                .map_err(|e| zenoh_error("subscriber on", &agents, e))?,
        );

        for (key, source) in [
            (
                Key::Robot {
                    fleet,
                    id: me,
                    topic: RobotTopic::Pose,
                },
                Source::Pose,
            ),
            (
                Key::Robot {
                    fleet,
                    id: me,
                    topic: RobotTopic::Sense,
                },
                Source::Sense,
            ),
            (Key::Clock { fleet }, Source::Clock),
        ] {
            // An exact key: every sample is ours, no parsing needed.
            let key = key.to_key_string();
            let s = Arc::clone(shared);
            subscribers.push(
                session
                    .declare_subscriber(owned_key(&key)?)
                    .callback(move |sample| s.deliver(Ring::Control, source, &sample))
                    .wait()
                    .map_err(|e| zenoh_error("subscriber on", &key, e))?,
            );
        }

        // Not `express`: an express message takes a batch of its own, Zenoh
        // queues two batches per priority, and a publisher that finds no free
        // batch within `wait_before_drop` (1 ms) drops. On a loaded machine
        // (measured: two busy loops on two cores) express lost 1-13 % of
        // 2000 reliable frames, batching none. Batching only holds messages
        // back under back-pressure, so on a quiet link latency is the same.
        let publisher = |key: Key, reliability: Reliability| {
            let text = key.to_key_string();
            session
                .declare_publisher(owned_key(&text)?)
                .congestion_control(CongestionControl::Drop)
                .reliability(reliability)
                .wait()
                .map_err(|e| zenoh_error("publisher on", &text, e))
        };
        let mut agent_publishers = Vec::with_capacity(AgentTopic::ALL.len());
        for topic in AgentTopic::ALL {
            debug_assert_eq!(topic_index(topic), agent_publishers.len());
            // State is sent about once a second and the next one supersedes
            // a lost one; visits, intents, digests and coordination are not.
            let reliability = match topic {
                AgentTopic::State => Reliability::BestEffort,
                _ => Reliability::Reliable,
            };
            agent_publishers.push(publisher(
                Key::Agent {
                    fleet,
                    id: me,
                    topic,
                },
                reliability,
            )?);
        }
        let goal = publisher(
            Key::Robot {
                fleet,
                id: me,
                topic: RobotTopic::Goal,
            },
            Reliability::Reliable,
        )?;
        let telemetry = publisher(Key::Telemetry { fleet, id: me }, Reliability::BestEffort)?;
        let decision = publisher(Key::Decision { fleet, id: me }, Reliability::Reliable)?;

        // Last: once peers see us alive, everything we serve is declared.
        let alive_me = Key::Alive { fleet, id: me }.to_key_string();
        let token = session
            .liveliness()
            .declare_token(owned_key(&alive_me)?)
            .wait()
            .map_err(|e| zenoh_error("liveliness token", &alive_me, e))?;

        Ok(Declared {
            agent_publishers,
            goal,
            telemetry,
            decision,
            subscribers,
            token,
        })
    }

    /// Next inbound frame, peer up/down events first, then the robot and
    /// clock, then peer messages; `None` when all rings are empty. Never
    /// blocks. (Returned by value: about 2.4 KB, a copy, no allocation.)
    pub fn try_recv(&self) -> Option<Inbound> {
        let s = &self.shared;
        s.liveliness
            .pop()
            .or_else(|| s.control.pop())
            .or_else(|| s.peers.pop())
    }

    /// Publishes `bytes` on one of this agent's own keys: an
    /// `agent/<me>/<topic>`, `robot/<me>/goal` or `telemetry/<me>`. Any other
    /// key is [`LinkError::NotOwnKey`]; a protocol frame longer than
    /// [`proto::MAX_ENCODED_LEN`] (which every peer would drop) is
    /// [`LinkError::Oversized`]. Does not block on the network: publishers
    /// drop under congestion (after at most Zenoh's `wait_before_drop`,
    /// 1 ms by default). Zenoh copies the bytes into a buffer of its own.
    pub fn publish(&self, key: &Key, bytes: &[u8]) -> Result<(), LinkError> {
        let (fleet, me) = (self.shared.fleet, self.shared.me);
        let (publisher, frame) = match *key {
            Key::Agent {
                fleet: f,
                id,
                topic,
            } if f == fleet && id == me => (&self.agent_publishers[topic_index(topic)], true),
            Key::Robot {
                fleet: f,
                id,
                topic: RobotTopic::Goal,
            } if f == fleet && id == me => (&self.goal, true),
            Key::Telemetry { fleet: f, id } if f == fleet && id == me => (&self.telemetry, false),
            Key::Decision { fleet: f, id } if f == fleet && id == me => (&self.decision, true),
            _ => {
                return Err(LinkError::NotOwnKey(
                    key.to_key_string().as_str().to_owned(),
                ));
            }
        };
        if frame && bytes.len() > MAX_ENCODED_LEN {
            return Err(LinkError::Oversized {
                len: bytes.len(),
                max: MAX_ENCODED_LEN,
            });
        }
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| zenoh_error("publishing on", publisher.key_expr().as_str(), e))
    }

    /// The drop counters so far.
    pub fn stats(&self) -> LinkStats {
        let s = &self.shared;
        LinkStats {
            ring_overflow: s.ring_overflow.load(Ordering::Relaxed),
            oversized: s.oversized.load(Ordering::Relaxed),
            foreign_keys: s.foreign_keys.load(Ordering::Relaxed),
            own_echo: s.own_echo.load(Ordering::Relaxed),
        }
    }

    /// Locators this session listens on, e.g. `tcp/127.0.0.1:40123` (the
    /// real port when the settings asked for port 0), for logs, for peers to
    /// connect to, and for tests. Allocates: not for the control loop.
    pub fn locators(&self) -> Vec<String> {
        self.session
            .info()
            .locators()
            .wait()
            .iter()
            .map(|l| l.to_string())
            .collect()
    }

    /// How many Zenoh peers this session has a direct transport to (those
    /// configured plus those found by gossip; always 0 for a
    /// [`LinkMode::Client`], whose router is not a peer). A diagnostic:
    /// liveliness is what says which agents are alive. Allocates: not for
    /// the control loop.
    pub fn direct_peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// Withdraws the liveliness token and closes the session: peers see
    /// [`Source::PeerDown`] within milliseconds. Also done on drop (ignoring
    /// errors there).
    pub fn close(mut self) -> Result<(), LinkError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), LinkError> {
        if self.closed {
            return Ok(());
        }
        self.closed = true;
        let token = self.token.take().map(|t| t.undeclare().wait());
        let session = self.session.close().wait();
        if let Some(Err(e)) = token {
            return Err(LinkError::Zenoh(format!(
                "withdrawing liveliness token: {e}"
            )));
        }
        session.map_err(|e| LinkError::Zenoh(format!("closing the session: {e}")))
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            tracing::warn!("closing the fleet link: {e}");
        }
    }
}
