//! Replay: feed a recorded SIL run back to one agent's decision logic and
//! check that it makes the same decisions.
//!
//! Each decision an agent made is in the log as its `Decision` record: the
//! node, the node it came from, the goal it chose, the pose and sensing it
//! used, and how far it had heard each peer ([`proto::Heard`]: the peer's
//! latest boot, and the first and last sequence numbers of that boot it
//! accepted). The replay rebuilds the agent from its recorded configuration
//! ([`firmware_agent::agent::Agent`], the very code the binary runs) with
//! the boot of the recorded decisions, and before each decision gives it
//! every logged peer frame it had heard by then (through the same
//! receive-side loss, which decides per boot and sequence number, so the
//! same frames are lost), the recorded pose and sensing, and the liveliness
//! changes it knew of.
//!
//! **Restarts.** A restarted agent (a new boot in its decision records) is
//! replayed by a fresh agent of that boot, which is given only what the
//! new process heard: of each peer, the frames from the first one its
//! records name on. A restarted peer is followed into its new numbering:
//! the frames of its earlier boot come first, then those of the new boot
//! from the first one heard. (Frames of a peer's older boot heard by a
//! freshly restarted agent in the same instant that peer restarted too are
//! not given: the record cannot tell them apart.)
//!
//! Belief merges are order-free, so the order across senders does not
//! matter; a strategy whose message handling depends on the interleaving of
//! senders (DTAP's auctions, CBLS's learning) may replay differently, and
//! the report says where.

use std::collections::{BTreeMap, HashMap};

use firmware_agent::agent::Agent;
use firmware_agent::config::{AgentConfig, FleetKeyHex};
use firmware_agent::loss::ReceiveLoss;
use proto::keys::{AgentTopic, Key, RobotTopic};
use proto::{AgentId, Body, Envelope, FleetKey, Heard, NodeId};
use serde::Serialize;

use super::record::Log;

/// The outcome of a replay.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayReport {
    pub agent: AgentId,
    pub strategy: String,
    /// Recorded decisions replayed, and how many chose the recorded goal.
    pub decisions: usize,
    /// The agent's boots among them (1: it never restarted).
    pub lives: usize,
    pub matched: usize,
    /// The first decision that differed, if any.
    pub first_mismatch: Option<Mismatch>,
    /// Peer frames given to the agent.
    pub frames_applied: usize,
    /// Sequence numbers a peer used that are missing from the log (the
    /// recorder missed them, or the peer died before they went out).
    pub missing_frames: usize,
    /// The first decision whose records say the agent may have heard a
    /// frame the log lacks (a missing sequence number within the heard
    /// range of a peer's boot): from it on, a difference may come from that
    /// frame rather than from the decision logic.
    pub first_unverifiable: Option<usize>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Mismatch {
    pub index: usize,
    pub time_s: f64,
    pub node: NodeId,
    pub recorded_goal: NodeId,
    pub replayed_goal: NodeId,
}

impl ReplayReport {
    pub fn identical(&self) -> bool {
        self.decisions > 0 && self.matched == self.decisions
    }

    /// Every decision the log holds all the inputs of was made again: no
    /// difference before [`first_unverifiable`](Self::first_unverifiable).
    pub fn reproduced_as_far_as_logged(&self) -> bool {
        self.decisions > 0
            && self
                .first_mismatch
                .is_none_or(|m| self.first_unverifiable.is_some_and(|u| m.index >= u))
    }
}

/// Why a replay cannot run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("the log has no agent {0} (it has {1})")]
    NoAgent(AgentId, usize),
    #[error("agent {agent}'s recorded configuration: {source}")]
    Config {
        agent: AgentId,
        #[source]
        source: firmware_agent::config::ConfigError,
    },
    #[error("agent {agent}: {source}")]
    Setup {
        agent: AgentId,
        #[source]
        source: firmware_agent::agent::SetupError,
    },
    #[error("agent {0} made no recorded decision")]
    NoDecisions(AgentId),
}

/// A peer's logged frame: (boot, sequence number), topic, bytes.
type PeerFrame<'a> = ((u32, u32), AgentTopic, &'a [u8]);

/// One recorded decision of the replayed agent.
struct Recorded {
    /// The boot of the agent that made it.
    boot: u32,
    time_s: f64,
    node: NodeId,
    previous: NodeId,
    goal: NodeId,
    pose_seq: u32,
    sensed_seq: u32,
    heard: Vec<Heard>,
    gone: u32,
}

/// Where the replay stands in one peer's frames.
struct Cursor {
    /// The next frame to consider.
    next: usize,
    /// The current life of the replayed agent has heard nothing of the peer
    /// yet: frames of the peer's boots before the first one heard are not
    /// given.
    fresh: bool,
}

/// What the log holds of one agent's run, indexed for its replay.
struct Indexed<'a> {
    /// Every peer's frames in (boot, sequence) order: those to apply.
    peer_frames: BTreeMap<AgentId, Vec<PeerFrame<'a>>>,
    /// Every logged frame of each sender's boot: sequence number, send
    /// time (to find gaps).
    sent_seqs: BTreeMap<(AgentId, u32), Vec<(u32, f64)>>,
    /// The agent's own poses and sensings by sequence number.
    poses: HashMap<u32, &'a [u8]>,
    senses: HashMap<u32, &'a [u8]>,
    decisions: Vec<Recorded>,
}

/// Replays agent `agent` of `log`, whose frames are authenticated with
/// `key` (the log's configurations have it redacted).
pub fn replay(log: &Log, agent: AgentId, key: &FleetKeyHex) -> Result<ReplayReport, ReplayError> {
    let mut config = log
        .header
        .agents
        .get(usize::from(agent))
        .ok_or(ReplayError::NoAgent(agent, log.header.agents.len()))?
        .clone();
    config.fleet_key = key.clone();
    let fleet_key = key.key().map_err(|e| ReplayError::Config {
        agent,
        source: firmware_agent::config::ConfigError::Field {
            field: "fleet_key",
            problem: e.to_string(),
        },
    })?;
    let start = |boot: u32| {
        let setup = config
            .setup_with_boot(boot)
            .map_err(|source| ReplayError::Config { agent, source })?;
        Agent::new(setup).map_err(|source| ReplayError::Setup { agent, source })
    };
    let mut ix = index(log, agent, &fleet_key);
    if ix.decisions.is_empty() {
        return Err(ReplayError::NoDecisions(agent));
    }
    // When each boot of the agent started: the time of the first frame it
    // sent (`start` sends one at the first pose).
    let started: BTreeMap<u32, f64> = ix
        .sent_seqs
        .range((agent, 0)..=(agent, u32::MAX))
        .map(|(&(_, boot), s)| (boot, s.iter().map(|f| f.1).fold(f64::INFINITY, f64::min)))
        .collect();
    let (missing_frames, gaps) = gaps(&config, agent, &mut ix.sent_seqs);

    let mut first_unverifiable = None;
    let mut cursors: BTreeMap<AgentId, Cursor> = BTreeMap::new();
    let mut life: Option<(u32, Agent)> = None;
    let mut lives = 0;
    let mut frames_applied = 0;
    let mut matched = 0;
    let mut first_mismatch = None;
    for (index, d) in ix.decisions.iter().enumerate() {
        let live = match &mut life {
            Some((boot, live)) if *boot == d.boot => live,
            _ => {
                lives += 1;
                for c in cursors.values_mut() {
                    c.fresh = true;
                }
                let mut fresh = start(d.boot)?;
                fresh.start_for_replay(started.get(&d.boot).copied().unwrap_or(d.time_s));
                &mut life.insert((d.boot, fresh)).1
            }
        };
        live.set_sim_time(d.time_s);
        if first_unverifiable.is_none() && heard_a_gap(d, &ix.peer_frames, &gaps) {
            first_unverifiable = Some(index);
        }
        frames_applied += give_heard_frames(live, d, &ix.peer_frames, &mut cursors);
        for peer in 0..config.fleet_size as AgentId {
            let bit = 1u32 << peer;
            let now_gone = d.gone & bit != 0;
            let was_gone = live.gone_mask() & bit != 0;
            if now_gone && !was_gone {
                live.set_peer_lost_for_replay(peer);
            } else if !now_gone && was_gone {
                live.on_peer_up(peer);
            }
        }
        if let Some(pose) = ix.poses.get(&d.pose_seq) {
            live.set_pose_for_replay(pose);
        }
        if let Some(sense) = ix.senses.get(&d.sensed_seq) {
            live.on_sense_frame(sense);
        }
        let previous = (d.previous != d.node).then_some(d.previous);
        let goal = live.replay_decision(d.node, previous, d.time_s);
        while live.pop_outgoing().is_some() {}
        if goal == d.goal {
            matched += 1;
        } else if first_mismatch.is_none() {
            first_mismatch = Some(Mismatch {
                index,
                time_s: d.time_s,
                node: d.node,
                recorded_goal: d.goal,
                replayed_goal: goal,
            });
        }
    }
    let strategy = life.map_or_else(String::new, |(_, live)| live.strategy_name().to_string());
    Ok(ReplayReport {
        agent,
        strategy,
        decisions: ix.decisions.len(),
        lives,
        matched,
        first_mismatch,
        frames_applied,
        missing_frames,
        first_unverifiable,
    })
}

/// Sorts the log's frames for the replay of `agent`: every sender's frames
/// in sequence order (peer messages to apply, and everything it sent, to
/// find gaps), the agent's own poses, sensings and decisions. Frames that
/// do not decode under the key are left out.
fn index<'a>(log: &'a Log, agent: AgentId, fleet_key: &FleetKey) -> Indexed<'a> {
    let mut ix = Indexed {
        peer_frames: BTreeMap::new(),
        sent_seqs: BTreeMap::new(),
        poses: HashMap::new(),
        senses: HashMap::new(),
        decisions: Vec::new(),
    };
    for f in &log.frames {
        let Ok(msg) = proto::decode(&f.bytes, fleet_key) else {
            continue;
        };
        let (boot, seq, time_s) = (msg.envelope.boot, msg.envelope.seq, msg.envelope.time_s);
        let sent = match f.key {
            Key::Agent { id, .. } | Key::Decision { id, .. } => Some(id),
            Key::Robot {
                id,
                topic: RobotTopic::Goal,
                ..
            } => Some(id),
            _ => None,
        };
        if let Some(id) = sent {
            ix.sent_seqs
                .entry((id, boot))
                .or_default()
                .push((seq, time_s));
        }
        match f.key {
            Key::Decision { id, .. } if id == agent => {
                if let Body::Decision {
                    node,
                    previous,
                    goal,
                    pose_seq,
                    sensed_seq,
                    heard,
                    gone,
                } = msg.body
                {
                    ix.decisions.push(Recorded {
                        boot,
                        time_s,
                        node,
                        previous,
                        goal,
                        pose_seq,
                        sensed_seq,
                        heard: heard.to_vec(),
                        gone,
                    });
                }
            }
            Key::Agent { id, topic, .. } if id != agent => {
                ix.peer_frames
                    .entry(id)
                    .or_default()
                    .push(((boot, seq), topic, &f.bytes));
            }
            Key::Robot { id, topic, .. } if id == agent => match topic {
                RobotTopic::Pose => {
                    ix.poses.insert(seq, &f.bytes);
                }
                RobotTopic::Sense => {
                    ix.senses.insert(seq, &f.bytes);
                }
                _ => {}
            },
            _ => {}
        }
    }
    for frames in ix.peer_frames.values_mut() {
        frames.sort_by_key(|f| f.0);
    }
    ix
}

/// The sequence numbers missing from each sender boot's logged run (their
/// count), and of them those the agent may have heard: all of them, but
/// where its injected loss is memoryless (Bernoulli, the SIL's default),
/// those whose draw delivers them (judged at the time of the logged frame
/// before the gap, for the loss windows). Sorts and dedups `sent_seqs`.
fn gaps(
    config: &AgentConfig,
    agent: AgentId,
    sent_seqs: &mut BTreeMap<(AgentId, u32), Vec<(u32, f64)>>,
) -> (usize, BTreeMap<(AgentId, u32), Vec<u32>>) {
    let mut probe = config
        .fault_injection
        .as_ref()
        .filter(|f| matches!(f.loss, firmware_agent::loss::LossModel::Bernoulli { .. }))
        .map(|f| {
            ReceiveLoss::new(f.loss.clone(), f.seed, agent, config.fleet_size)
                .with_windows(f.windows.clone())
        });
    let mut missing_frames = 0;
    let mut gaps: BTreeMap<(AgentId, u32), Vec<u32>> = BTreeMap::new();
    for (&(sender, boot), s) in sent_seqs.iter_mut() {
        s.sort_unstable_by_key(|f| f.0);
        s.dedup_by_key(|f| f.0);
        for w in s.windows(2) {
            let ((before, time_s), (after, _)) = (w[0], w[1]);
            for seq in before.saturating_add(1)..after {
                missing_frames += 1;
                let env = Envelope {
                    fleet: config.fleet,
                    sender,
                    boot,
                    seq,
                    time_s,
                };
                if sender != agent && probe.as_mut().is_none_or(|p| p.delivers_message(&env)) {
                    gaps.entry((sender, boot)).or_default().push(seq);
                }
            }
        }
    }
    (missing_frames, gaps)
}

/// Whether decision `d` heard, of some peer with logged frames, a range
/// with a frame the log lacks and the agent may have received: the replay
/// cannot verify it.
fn heard_a_gap(
    d: &Recorded,
    peer_frames: &BTreeMap<AgentId, Vec<PeerFrame>>,
    gaps: &BTreeMap<(AgentId, u32), Vec<u32>>,
) -> bool {
    peer_frames.keys().any(|&sender| {
        let heard = d
            .heard
            .get(usize::from(sender))
            .copied()
            .unwrap_or_default();
        heard.last != 0
            && gaps.get(&(sender, heard.boot)).is_some_and(|g| {
                g.iter()
                    .any(|&seq| (heard.first..=heard.last).contains(&seq))
            })
    })
}

/// Gives `live` every peer frame decision `d` says it had heard by then
/// (each peer's cursor moves on); returns how many it was given.
fn give_heard_frames(
    live: &mut Agent,
    d: &Recorded,
    peer_frames: &BTreeMap<AgentId, Vec<PeerFrame>>,
    cursors: &mut BTreeMap<AgentId, Cursor>,
) -> usize {
    let mut applied = 0;
    for (&sender, frames) in peer_frames {
        let heard = d
            .heard
            .get(usize::from(sender))
            .copied()
            .unwrap_or_default();
        if heard.last == 0 {
            continue;
        }
        let cursor = cursors.entry(sender).or_insert(Cursor {
            next: 0,
            fresh: true,
        });
        while let Some(&((boot, seq), topic, bytes)) = frames.get(cursor.next) {
            if (boot, seq) > (heard.boot, heard.last) {
                break;
            }
            cursor.next += 1;
            let in_this_life = if boot == heard.boot {
                seq >= heard.first
            } else {
                !cursor.fresh
            };
            if in_this_life {
                live.on_peer_frame(sender, topic, bytes);
                applied += 1;
            }
        }
        cursor.fresh = false;
    }
    applied
}
