//! Fleet frames into the view: verifies each frame with the fleet key,
//! applies what it says to a [`FleetView`], and reports what a person
//! watching should be told ([`FleetEvent`]).
//!
//! Owns the reading of the fleet protocol for watchers (which bodies move
//! which robot or node) and the fleet-event rules. A frame that does not
//! verify — its tag, its fleet, its sender against its key, its topic, or
//! a replay (a replay window per key, as the agents keep per sender) — is
//! counted and reported with its reason and never reaches the view. It
//! publishes nothing itself.

use proto::keys::{AgentTopic, Key, RobotTopic};
use std::collections::HashMap;

use proto::{AgentId, FleetId, FleetKey, ReplayWindow};
use proto::{Body, Message};

use super::state::FleetView;

/// Fleet seconds between two events telling refusals of one key and kind.
pub const REFUSAL_EVENT_PERIOD_S: f64 = 1.0;

/// Severity of a fleet event (Foxglove's `Log` levels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warning,
    Error,
}

/// Something a person watching the fleet should be told.
#[derive(Clone, Debug, PartialEq)]
pub struct FleetEvent {
    /// Fleet seconds.
    pub time_s: f64,
    pub level: Level,
    /// Which part of the fleet it concerns (`agent-2`, `monitor`).
    pub source: String,
    pub text: String,
}

/// The rejection counters of one watcher.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Refusals {
    /// Frames whose tag, body or sender did not verify.
    pub frames: u64,
    /// Telemetry documents that are not JSON objects with the right id.
    pub telemetry: u64,
}

/// Reads one fleet's frames for a [`FleetView`].
pub struct FrameReader {
    fleet: FleetId,
    key: FleetKey,
    refusals: Refusals,
    /// One window per key: each key carries one sender's stream.
    windows: HashMap<Key, ReplayWindow>,
    /// Per key and kind of fault: when a refusal was last told, and how
    /// many since were not.
    told: HashMap<(String, &'static str), (f64, u64)>,
    /// Each agent's last navigation counters (ROS 2 robots), to report a
    /// rejected or aborted goal once.
    nav: Vec<[u64; 2]>,
}

impl FrameReader {
    pub fn new(fleet: FleetId, key: FleetKey, robots: usize) -> FrameReader {
        FrameReader {
            fleet,
            key,
            refusals: Refusals::default(),
            windows: HashMap::new(),
            told: HashMap::new(),
            nav: vec![[0; 2]; robots],
        }
    }

    pub fn refusals(&self) -> Refusals {
        self.refusals
    }

    /// One frame published on `key` (`key_text`, as parsed by the caller):
    /// applied to `view` if it verifies, refused (counted, and an event) if
    /// not. Keys outside the fleet's protocol never get here (another
    /// program's traffic under the prefix: the caller's parse fails).
    pub fn frame(
        &mut self,
        view: &mut FleetView,
        key: Key,
        key_text: &str,
        bytes: &[u8],
        events: &mut Vec<FleetEvent>,
    ) {
        if key_fleet(&key) != self.fleet {
            return;
        }
        match key {
            Key::Telemetry { id, .. } => self.telemetry(view, id, bytes, events),
            Key::Alive { .. } => {}
            _ => match proto::decode(bytes, &self.key) {
                Err(e) => self.refuse(view, key_text, "decode", &e.to_string(), events),
                Ok(msg) => self.message(view, key, key_text, &msg, events),
            },
        }
    }

    /// Agent `id`'s liveliness token appeared (`up`) or went away.
    pub fn token(
        &mut self,
        view: &mut FleetView,
        id: AgentId,
        up: bool,
        events: &mut Vec<FleetEvent>,
    ) {
        if view.set_lost(id, !up) {
            let text = if up {
                "back: its liveliness token is up again"
            } else {
                "lost: its liveliness token went away"
            };
            events.push(event(
                view,
                id,
                if up { Level::Info } else { Level::Warning },
                text,
            ));
        }
    }

    /// Counts a refused frame and tells it, at most once per
    /// [`REFUSAL_EVENT_PERIOD_S`] of fleet time for each key and kind of
    /// fault (a flood of forged frames must not bury the log): the next
    /// event of that key and kind says how many went untold since.
    fn refuse(
        &mut self,
        view: &FleetView,
        key_text: &str,
        kind: &'static str,
        reason: &str,
        events: &mut Vec<FleetEvent>,
    ) {
        self.refusals.frames += 1;
        let now = view.now_s();
        let told = self
            .told
            .entry((key_text.to_string(), kind))
            .or_insert((f64::NEG_INFINITY, 0));
        if (0.0..REFUSAL_EVENT_PERIOD_S).contains(&(now - told.0)) {
            told.1 += 1;
            return;
        }
        let untold = std::mem::take(&mut told.1);
        told.0 = now;
        let more = if untold > 0 {
            format!(" ({untold} more refused for this since the last report)")
        } else {
            String::new()
        };
        events.push(FleetEvent {
            time_s: now,
            level: Level::Error,
            source: "monitor".into(),
            text: format!("frame on {key_text} refused: {reason}{more}"),
        });
    }

    fn message(
        &mut self,
        view: &mut FleetView,
        key: Key,
        key_text: &str,
        msg: &Message,
        events: &mut Vec<FleetEvent>,
    ) {
        let env = &msg.envelope;
        // The agents' own rule: a frame on an agent's key is that agent's.
        let named = match key {
            Key::Agent { id, .. } | Key::Decision { id, .. } => Some(id),
            Key::Robot {
                id,
                topic: RobotTopic::Goal,
                ..
            } => Some(id),
            _ => None,
        };
        if env.fleet != self.fleet || named.is_some_and(|id| id != env.sender) {
            let reason = format!("sent by agent {} of fleet {}", env.sender, env.fleet);
            return self.refuse(view, key_text, "sender", &reason, events);
        }
        if let Key::Agent { topic, .. } = key
            && AgentTopic::of(&msg.body) != Some(topic)
        {
            return self.refuse(
                view,
                key_text,
                "topic",
                "a message of another topic on this key",
                events,
            );
        }
        if let Err(r) = self
            .windows
            .entry(key)
            .or_default()
            .accept(env.boot, env.seq)
        {
            let reason = format!("a replay ({r:?}) of boot {} number {}", env.boot, env.seq);
            return self.refuse(view, key_text, "replay", &reason, events);
        }
        view.advance(env.time_s);
        if let Some(id) = named
            && let Some(before) = view.boot(id, env.boot)
        {
            let text = format!("restarted: boot {before} → {}", env.boot);
            events.push(event(view, id, Level::Warning, &text));
        }
        let sender = env.sender;
        match (&msg.body, key) {
            (Body::Visit { node, time_s }, _) | (Body::Intent { node, time_s, .. }, _) => {
                view.visit(*node, *time_s);
            }
            (
                Body::BeliefDigest {
                    first,
                    last_visit_s,
                },
                _,
            ) => {
                for (k, &t) in last_visit_s.iter().enumerate() {
                    view.visit(first.saturating_add(k as u16), t);
                }
            }
            (Body::Sensed { nodes, .. }, _) => {
                for n in nodes {
                    view.visit(n.node, n.last_visit_s);
                }
            }
            (
                Body::Pose {
                    x_m,
                    y_m,
                    heading_rad,
                },
                Key::Robot { id, .. },
            ) => {
                view.pose(id, *x_m, *y_m, *heading_rad, env.time_s);
            }
            (Body::State { x_m, y_m, .. }, _) => {
                // A robot without pose frames (ROS 2): its agent's state.
                let heading = view
                    .robots()
                    .get(usize::from(sender))
                    .map_or(0.0, |r| r.heading_rad);
                view.pose(sender, *x_m, *y_m, heading, env.time_s);
            }
            (Body::Goal { node, .. }, Key::Robot { id, .. }) => {
                view.goal(id, *node);
            }
            (Body::AttritionNotice { lost }, _) if view.set_lost(*lost, true) => {
                let text = format!("lost: announced by agent {sender}");
                events.push(event(view, *lost, Level::Warning, &text));
            }
            _ => {}
        }
    }

    fn telemetry(
        &mut self,
        view: &FleetView,
        id: AgentId,
        bytes: &[u8],
        events: &mut Vec<FleetEvent>,
    ) {
        let doc: Option<serde_json::Value> = serde_json::from_slice(bytes).ok();
        let Some(doc) = doc.filter(|d| d.get("id").and_then(|v| v.as_u64()) == Some(u64::from(id)))
        else {
            self.refusals.telemetry += 1;
            return;
        };
        let Some(robot) = doc.get("robot") else {
            return;
        };
        let count = |name: &str| robot.get(name).and_then(|v| v.as_u64()).unwrap_or(0);
        let now = [count("goals_rejected"), count("goals_aborted")];
        let Some(before) = self.nav.get_mut(usize::from(id)) else {
            return;
        };
        for (k, what) in ["rejected", "aborted"].iter().enumerate() {
            if now[k] > before[k] {
                let goal = robot.get("goal_node").and_then(|v| v.as_u64());
                let text = format!(
                    "goal {what} by Nav2 ({} so far; goal node {})",
                    now[k],
                    goal.map_or("unknown".to_string(), |g| g.to_string())
                );
                events.push(event(view, id, Level::Warning, &text));
            }
        }
        *before = now;
    }
}

fn event(view: &FleetView, id: AgentId, level: Level, text: &str) -> FleetEvent {
    FleetEvent {
        time_s: view.now_s(),
        level,
        source: format!("agent-{id}"),
        text: format!("agent {id} {text}"),
    }
}

fn key_fleet(key: &Key) -> FleetId {
    match *key {
        Key::Agent { fleet, .. }
        | Key::Alive { fleet, .. }
        | Key::Robot { fleet, .. }
        | Key::Clock { fleet }
        | Key::Telemetry { fleet, .. }
        | Key::Decision { fleet, .. } => fleet,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::map::Map;
    use proto::Envelope;

    fn map() -> Map {
        let pos = (0..3)
            .map(|i| nalgebra::Point2::new(10.0 * i as f32, 0.0))
            .collect();
        Map::new("line", pos, &[vec![1], vec![0, 2], vec![1]]).unwrap()
    }

    fn frame(
        key: &FleetKey,
        fleet: FleetId,
        sender: AgentId,
        boot: u32,
        time_s: f64,
        body: Body,
    ) -> Vec<u8> {
        let msg = Message {
            envelope: Envelope {
                fleet,
                sender,
                boot,
                seq: 1,
                time_s,
            },
            body,
        };
        let mut buf = [0u8; proto::MAX_ENCODED_LEN];
        proto::encode(&msg, key, &mut buf).unwrap().to_vec()
    }

    /// A frame on `key_text`, parsed as the viewer does.
    fn apply(
        reader: &mut FrameReader,
        view: &mut FleetView,
        key_text: &str,
        bytes: &[u8],
        events: &mut Vec<FleetEvent>,
    ) {
        reader.frame(view, Key::parse(key_text).unwrap(), key_text, bytes, events);
    }

    const POSE: &str = "magec/3/robot/1/pose";

    #[test]
    fn a_forged_frame_is_counted_told_and_never_shown() {
        let key = FleetKey::new(&[7; 32]).unwrap();
        let forger = FleetKey::new(&[8; 32]).unwrap();
        let mut view = FleetView::new(map(), 2);
        let mut reader = FrameReader::new(3, key.clone(), 2);
        let mut events = Vec::new();
        let pose = |x_m| Body::Pose {
            x_m,
            y_m: 0.0,
            heading_rad: 0.0,
        };
        apply(
            &mut reader,
            &mut view,
            POSE,
            &frame(&key, 3, 1, 1, 4.0, pose(10.0)),
            &mut events,
        );
        assert_eq!(view.robots()[1].x_m, Some(10.0));
        assert!(events.is_empty());
        // Another key's frame, a corrupted one, another fleet's, and one
        // on robot 0's goal key sent by agent 1.
        let mut corrupt = frame(&key, 3, 1, 1, 6.0, pose(19.0));
        corrupt[3] ^= 1;
        let goal = Body::Goal {
            node: 2,
            x_m: 20.0,
            y_m: 0.0,
        };
        for (k, bytes) in [
            (POSE, frame(&forger, 3, 1, 1, 5.0, pose(20.0))),
            (POSE, corrupt),
            (POSE, frame(&key, 4, 1, 1, 5.0, pose(20.0))),
            ("magec/3/robot/0/goal", frame(&key, 3, 1, 1, 5.0, goal)),
        ] {
            apply(&mut reader, &mut view, k, &bytes, &mut events);
        }
        // The first, good frame again: a replay.
        apply(
            &mut reader,
            &mut view,
            POSE,
            &frame(&key, 3, 1, 1, 4.0, pose(10.0)),
            &mut events,
        );
        assert_eq!(reader.refusals().frames, 5);
        // Told once per key and kind of fault within a second: the corrupt
        // frame (a bad tag on the pose key again) went untold.
        assert_eq!(events.len(), 4, "{events:?}");
        assert!(
            events[3].text.contains("a replay (Duplicate)"),
            "{:?}",
            events[3]
        );
        assert!(
            events
                .iter()
                .all(|e| e.level == Level::Error && e.text.contains("refused")),
            "{events:?}"
        );
        assert_eq!(
            view.robots()[1].x_m,
            Some(10.0),
            "nothing refused moved the robot"
        );
        assert_eq!(view.robots()[0].goal, None);
        assert_eq!(view.now_s(), 4.0, "nor the clock");
        // A flood: each one counted, told once per key, kind and second.
        for _ in 0..100 {
            apply(
                &mut reader,
                &mut view,
                POSE,
                &frame(&forger, 3, 1, 1, 5.0, pose(20.0)),
                &mut events,
            );
        }
        assert_eq!(reader.refusals().frames, 105);
        assert_eq!(events.len(), 4, "{:?}", &events[4..]);
        apply(
            &mut reader,
            &mut view,
            POSE,
            &frame(&key, 3, 1, 2, 5.5, pose(11.0)),
            &mut events,
        );
        apply(
            &mut reader,
            &mut view,
            POSE,
            &frame(&forger, 3, 1, 1, 5.0, pose(20.0)),
            &mut events,
        );
        assert_eq!(events.len(), 5);
        assert!(
            events[4]
                .text
                .ends_with("(101 more refused for this since the last report)"),
            "{:?}",
            events[4]
        );
    }

    #[test]
    fn losses_restarts_and_visits_from_verified_frames() {
        let key = FleetKey::new(&[7; 32]).unwrap();
        let mut view = FleetView::new(map(), 3);
        let mut reader = FrameReader::new(3, key.clone(), 3);
        let mut ev = Vec::new();
        let visit = Body::Visit {
            node: 2,
            time_s: 9.0,
        };
        apply(
            &mut reader,
            &mut view,
            "magec/3/agent/0/visit",
            &frame(&key, 3, 0, 5, 10.0, visit.clone()),
            &mut ev,
        );
        assert_eq!(view.idleness_doc().nodes[2], 1.0);
        apply(
            &mut reader,
            &mut view,
            "magec/3/agent/0/visit",
            &frame(&key, 3, 0, 6, 11.0, visit),
            &mut ev,
        );
        assert_eq!(ev.len(), 1);
        assert!(
            ev[0].text.contains("agent 0 restarted: boot 5 → 6"),
            "{ev:?}"
        );
        reader.token(&mut view, 1, false, &mut ev);
        let notice = Body::AttritionNotice { lost: 2 };
        apply(
            &mut reader,
            &mut view,
            "magec/3/agent/0/coord",
            &frame(&key, 3, 0, 6, 12.0, notice),
            &mut ev,
        );
        reader.token(&mut view, 1, true, &mut ev);
        let texts: Vec<&str> = ev.iter().map(|e| e.text.as_str()).collect();
        assert_eq!(
            texts[1..],
            [
                "agent 1 lost: its liveliness token went away",
                "agent 2 lost: announced by agent 0",
                "agent 1 back: its liveliness token is up again",
            ]
        );
        assert!(view.robots()[2].lost && !view.robots()[1].lost);
        // Telemetry of the wrong id is refused; a rejected goal is told once.
        let doc = |id: u16, rejected: u64| {
            serde_json::json!({"id": id, "robot": {"goals_rejected": rejected, "goal_node": 2}})
                .to_string()
        };
        apply(
            &mut reader,
            &mut view,
            "magec/3/telemetry/1",
            doc(2, 0).as_bytes(),
            &mut ev,
        );
        assert_eq!(reader.refusals().telemetry, 1);
        let before = ev.len();
        apply(
            &mut reader,
            &mut view,
            "magec/3/telemetry/1",
            doc(1, 1).as_bytes(),
            &mut ev,
        );
        apply(
            &mut reader,
            &mut view,
            "magec/3/telemetry/1",
            doc(1, 1).as_bytes(),
            &mut ev,
        );
        assert_eq!(ev.len(), before + 1);
        assert!(
            ev[before].text.contains("agent 1 goal rejected by Nav2"),
            "{:?}",
            ev[before]
        );
    }
}
