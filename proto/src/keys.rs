//! Zenoh key expressions of the fleet protocol, all under
//! `magec/<fleet>/` (the fleet id in decimal):
//!
//! | key | what | who publishes |
//! |---|---|---|
//! | `agent/<id>/state` | [`Body::State`], about 1 Hz, best effort | agent |
//! | `agent/<id>/visit` | [`Body::Visit`] | agent |
//! | `agent/<id>/intent` | [`Body::Intent`] | agent |
//! | `agent/<id>/belief` | [`Body::BeliefDigest`] | agent |
//! | `agent/<id>/coord` | the strategies' other messages (idleness vectors, auctions, notices) | agent |
//! | `alive/<id>` | Zenoh liveliness token (no payload) | agent |
//! | `robot/<id>/pose` | [`Body::Pose`] | robot base |
//! | `robot/<id>/sense` | [`Body::Sensed`] | robot sensors |
//! | `robot/<id>/goal` | [`Body::Goal`] | agent |
//! | `clock` | [`Body::Clock`] | simulator |
//! | `telemetry/<id>` | JSON for people and tools | agent |
//! | `decision/<id>` | [`Body::Decision`], the audit record a replay uses | agent |
//!
//! Decision records sit outside `agent/**` so that peers, which subscribe
//! to every agent's messages, never receive them: they are for recorders.
//!
//! Keys are written into fixed-size strings ([`KeyString`]) so that a
//! microcontroller peer needs no allocator either.

use core::fmt::Write;

use crate::{AgentId, Body, FleetId};

/// First chunk of every key.
pub const ROOT: &str = "magec";

/// Room for any key of this module (the longest, an agent's `state`,
/// `visit` or `intent` key... at most 40 bytes with the largest ids).
pub const KEY_MAX_LEN: usize = 48;

/// A key expression in a fixed buffer.
pub type KeyString = heapless::String<KEY_MAX_LEN>;

/// What an agent publishes under `agent/<id>/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum AgentTopic {
    State,
    Visit,
    Intent,
    Belief,
    Coord,
}

impl AgentTopic {
    pub const ALL: [AgentTopic; 5] = [
        AgentTopic::State,
        AgentTopic::Visit,
        AgentTopic::Intent,
        AgentTopic::Belief,
        AgentTopic::Coord,
    ];

    pub fn name(self) -> &'static str {
        match self {
            AgentTopic::State => "state",
            AgentTopic::Visit => "visit",
            AgentTopic::Intent => "intent",
            AgentTopic::Belief => "belief",
            AgentTopic::Coord => "coord",
        }
    }

    /// The topic a body travels on when an agent sends it to its peers;
    /// `None` for the robot interface's bodies and decision records, which
    /// never go to peers.
    pub fn of(body: &Body) -> Option<AgentTopic> {
        Some(match body {
            Body::State { .. } => AgentTopic::State,
            Body::Visit { .. } => AgentTopic::Visit,
            Body::Intent { .. } => AgentTopic::Intent,
            Body::BeliefDigest { .. } => AgentTopic::Belief,
            Body::Idleness { .. }
            | Body::TaskRequest { .. }
            | Body::Bid { .. }
            | Body::AttritionNotice { .. } => AgentTopic::Coord,
            Body::Pose { .. }
            | Body::Goal { .. }
            | Body::Clock { .. }
            | Body::Sensed { .. }
            | Body::Decision { .. } => {
                return None;
            }
        })
    }
}

/// What a robot base and an agent exchange under `robot/<id>/`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RobotTopic {
    Pose,
    Sense,
    Goal,
}

impl RobotTopic {
    pub fn name(self) -> &'static str {
        match self {
            RobotTopic::Pose => "pose",
            RobotTopic::Sense => "sense",
            RobotTopic::Goal => "goal",
        }
    }
}

/// One key of the fleet protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Key {
    Agent {
        fleet: FleetId,
        id: AgentId,
        topic: AgentTopic,
    },
    Alive {
        fleet: FleetId,
        id: AgentId,
    },
    Robot {
        fleet: FleetId,
        id: AgentId,
        topic: RobotTopic,
    },
    Clock {
        fleet: FleetId,
    },
    Telemetry {
        fleet: FleetId,
        id: AgentId,
    },
    Decision {
        fleet: FleetId,
        id: AgentId,
    },
}

/// Every key of a family, for a subscriber.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wildcard {
    /// Every agent's peer messages: `magec/<fleet>/agent/**`.
    AgentMessages,
    /// Every liveliness token: `magec/<fleet>/alive/*`.
    Alive,
    /// Every telemetry stream: `magec/<fleet>/telemetry/*`.
    Telemetry,
    /// Everything of the fleet: `magec/<fleet>/**`.
    All,
}

impl Key {
    /// `magec/<fleet>/agent/<id>/<topic>`.
    pub fn agent(fleet: FleetId, id: AgentId, topic: AgentTopic) -> Key {
        Key::Agent { fleet, id, topic }
    }

    /// The key as text.
    pub fn to_key_string(&self) -> KeyString {
        let mut s = KeyString::new();
        // Cannot fail: KEY_MAX_LEN holds the longest key (tested).
        let _ = match *self {
            Key::Agent { fleet, id, topic } => {
                write!(s, "{ROOT}/{fleet}/agent/{id}/{}", topic.name())
            }
            Key::Alive { fleet, id } => write!(s, "{ROOT}/{fleet}/alive/{id}"),
            Key::Robot { fleet, id, topic } => {
                write!(s, "{ROOT}/{fleet}/robot/{id}/{}", topic.name())
            }
            Key::Clock { fleet } => write!(s, "{ROOT}/{fleet}/clock"),
            Key::Telemetry { fleet, id } => write!(s, "{ROOT}/{fleet}/telemetry/{id}"),
            Key::Decision { fleet, id } => write!(s, "{ROOT}/{fleet}/decision/{id}"),
        };
        s
    }

    /// Reads a key back; `None` for anything that is not a key of this
    /// protocol (another prefix, a bad number, an unknown topic).
    pub fn parse(key: &str) -> Option<Key> {
        let mut parts = key.split('/');
        if parts.next()? != ROOT {
            return None;
        }
        let fleet: FleetId = number(parts.next()?)?;
        let family = parts.next()?;
        let key = match family {
            "clock" => Key::Clock { fleet },
            "alive" => Key::Alive {
                fleet,
                id: number(parts.next()?)?,
            },
            "telemetry" => Key::Telemetry {
                fleet,
                id: number(parts.next()?)?,
            },
            "decision" => Key::Decision {
                fleet,
                id: number(parts.next()?)?,
            },
            "agent" => {
                let id = number(parts.next()?)?;
                let name = parts.next()?;
                let topic = AgentTopic::ALL.into_iter().find(|t| t.name() == name)?;
                Key::Agent { fleet, id, topic }
            }
            "robot" => {
                let id = number(parts.next()?)?;
                let topic = match parts.next()? {
                    "pose" => RobotTopic::Pose,
                    "sense" => RobotTopic::Sense,
                    "goal" => RobotTopic::Goal,
                    _ => return None,
                };
                Key::Robot { fleet, id, topic }
            }
            _ => return None,
        };
        parts.next().is_none().then_some(key)
    }
}

impl Wildcard {
    /// The key expression of the family in fleet `fleet`.
    pub fn to_key_string(self, fleet: FleetId) -> KeyString {
        let mut s = KeyString::new();
        let tail = match self {
            Wildcard::AgentMessages => "agent/**",
            Wildcard::Alive => "alive/*",
            Wildcard::Telemetry => "telemetry/*",
            Wildcard::All => "**",
        };
        let _ = write!(s, "{ROOT}/{fleet}/{tail}");
        s
    }
}

/// A decimal number without sign, leading zeros or surrounding text, so each
/// id has exactly one key.
fn number<T: core::str::FromStr>(s: &str) -> Option<T> {
    let canonical =
        !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) && (s == "0" || !s.starts_with('0'));
    if canonical { s.parse().ok() } else { None }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_kind(fleet: FleetId, id: AgentId) -> impl Iterator<Item = Key> {
        AgentTopic::ALL
            .into_iter()
            .map(move |topic| Key::Agent { fleet, id, topic })
            .chain(
                [RobotTopic::Pose, RobotTopic::Sense, RobotTopic::Goal].map(|topic| Key::Robot {
                    fleet,
                    id,
                    topic,
                }),
            )
            .chain([
                Key::Alive { fleet, id },
                Key::Clock { fleet },
                Key::Telemetry { fleet, id },
                Key::Decision { fleet, id },
            ])
    }

    #[test]
    fn keys_round_trip_and_fit() {
        for (fleet, id) in [(0, 0), (7, 3), (FleetId::MAX, AgentId::MAX)] {
            for key in every_kind(fleet, id) {
                let s = key.to_key_string();
                assert!(s.starts_with("magec/"), "{s}");
                assert_eq!(Key::parse(&s), Some(key), "{s}");
            }
        }
        let longest = Key::Agent {
            fleet: FleetId::MAX,
            id: AgentId::MAX,
            topic: AgentTopic::Intent,
        };
        assert_eq!(
            longest.to_key_string(),
            "magec/4294967295/agent/65535/intent"
        );
    }

    #[test]
    fn foreign_and_malformed_keys_are_refused() {
        for bad in [
            "",
            "magec",
            "patrol/1/clock",
            "magec/x/clock",
            "magec/1/clock/extra",
            "magec/01/clock",
            "magec/1/agent/2",
            "magec/1/agent/2/gossip",
            "magec/1/agent/-2/state",
            "magec/1/agent/70000/state",
            "magec/1/robot/2/wheel",
            "magec/1/alive/",
        ] {
            assert_eq!(Key::parse(bad), None, "{bad:?}");
        }
    }

    #[test]
    fn wildcards() {
        assert_eq!(Wildcard::AgentMessages.to_key_string(9), "magec/9/agent/**");
        assert_eq!(Wildcard::Alive.to_key_string(9), "magec/9/alive/*");
        assert_eq!(Wildcard::All.to_key_string(9), "magec/9/**");
        assert_eq!(Wildcard::Telemetry.to_key_string(9), "magec/9/telemetry/*");
    }
}
