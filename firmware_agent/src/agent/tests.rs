use super::*;
use crate::config::AgentConfig;
use proto::{FleetKey, MAX_ENCODED_LEN, MAX_IDLENESS_NODES, Message, SeenNode};

const KEY_HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

fn key() -> FleetKey {
    FleetKey::from_hex(KEY_HEX).unwrap()
}

fn agent(strategy: &str, delivery: f64) -> Agent {
    let config: AgentConfig = serde_json::from_str(&format!(
        r#"{{"fleet": 1, "agent": 0, "fleet_size": 6, "map": "cumberland", "fleet_key": "{KEY_HEX}",
            "strategy": "{strategy}", "clock": "sim", "obs_radius_m": 40.0,
            "fault_injection": {{"loss": {{"model": "bernoulli", "delivery": {delivery}}}, "seed": 1}}}}"#
    ))
    .unwrap();
    Agent::new(config.setup().unwrap()).unwrap()
}

fn frame(sender: AgentId, seq: u32, t: f64, body: Body) -> Vec<u8> {
    frame_of_boot(sender, 1, seq, t, body)
}

fn frame_of_boot(sender: AgentId, boot: u32, seq: u32, t: f64, body: Body) -> Vec<u8> {
    let msg = Message {
        envelope: Envelope {
            fleet: 1,
            sender,
            boot,
            seq,
            time_s: t,
        },
        body,
    };
    let mut buf = vec![0u8; MAX_ENCODED_LEN];
    let len = proto::encode(&msg, &key(), &mut buf).unwrap().len();
    buf.truncate(len);
    buf
}

/// Drives the agent's robot by teleporting it to each goal, with its
/// sensors reporting the nodes within 40 m and when this robot (the only
/// one) last stood on them; returns the nodes it visited.
fn patrol(a: &mut Agent, cycles: u32) -> Vec<NodeId> {
    let map = a.map.clone();
    let mut at = 0;
    let mut truth = vec![0.0; map.node_count()];
    let mut visited = Vec::new();
    for k in 1..=cycles {
        let t = f64::from(k) * 20.0;
        a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
        truth[usize::from(at)] = t;
        let p = map.position(at);
        let nodes = (0..map.node_count())
            .filter(|&u| nalgebra::distance(&map.position(u as NodeId), &p) <= 40.0)
            .map(|u| SeenNode {
                node: u as NodeId,
                last_visit_s: truth[u],
            })
            .collect();
        let sensed = Body::Sensed {
            nodes,
            peers: heapless::Vec::new(),
        };
        a.on_sense_frame(&frame(0, k, t, sensed));
        let pose = Body::Pose {
            x_m: p.x,
            y_m: p.y,
            heading_rad: 0.0,
        };
        if let Some(Notice::Decided { node, .. }) = a.on_pose_frame(&frame(0, k, t, pose)) {
            visited.push(node);
        }
        a.tick();
        while let Some(out) = a.pop_outgoing() {
            if let Ok(Message {
                body: Body::Goal { node, .. },
                ..
            }) = proto::decode(out.frame(), &key())
            {
                at = node;
            }
        }
    }
    visited
}

#[test]
fn a_ros2_robot_arrives_once_nav2_confirms_and_decides_again_after_giving_up() {
    let config: AgentConfig = serde_json::from_str(&format!(
        r#"{{"fleet": 1, "agent": 0, "fleet_size": 2, "map": "cumberland", "fleet_key": "{KEY_HEX}",
            "strategy": "cyclic", "clock": "sim", "obs_radius_m": 40.0,
            "robot": {{"interface": "ros2", "namespace": "/robot1"}}}}"#
    ))
    .unwrap();
    let mut a = Agent::new(config.setup().unwrap()).unwrap();
    let target = |a: &Agent| a.robot_target().map(|t| t.node);
    let clock = |a: &mut Agent, k: u32| {
        let t = f64::from(k);
        a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
    };
    clock(&mut a, 1);
    // Started on node 0: it decides there at once, and heads on.
    let p0 = a.map.position(0);
    assert!(matches!(
        a.on_robot_pose(p0.x, p0.y),
        Some(Notice::Started { node: 0, .. })
    ));
    assert_eq!(a.counters().decisions, 1);
    let t1 = target(&a).unwrap();
    assert_ne!(t1, 0);
    // At the node, but Nav2 has not said SUCCEEDED: no arrival.
    clock(&mut a, 20);
    let p1 = a.map.position(t1);
    assert_eq!(a.on_robot_pose(p1.x, p1.y), None);
    assert_eq!(a.counters().decisions, 1);
    // SUCCEEDED for another node changes nothing; for this one, with the
    // pose there, it arrives.
    assert_eq!(a.confirm_arrival(t1.wrapping_add(1)), None);
    assert!(matches!(a.confirm_arrival(t1), Some(Notice::Decided { node, .. }) if node == t1));
    assert_eq!(a.counters().decisions, 2);
    // SUCCEEDED while the pose is still away: the pose completes it.
    let t2 = target(&a).unwrap();
    clock(&mut a, 40);
    assert_eq!(a.confirm_arrival(t2), None);
    let p2 = a.map.position(t2);
    assert!(
        matches!(a.on_robot_pose(p2.x, p2.y), Some(Notice::Decided { node, .. }) if node == t2)
    );
    // Nav2 gave up on the next one: the strategy decides again where
    // the robot last arrived, without a visit.
    assert!(target(&a).is_some());
    let seen = a.belief.last_visit(t2);
    clock(&mut a, 60);
    assert!(matches!(a.on_goal_given_up(), Some(Notice::Decided { node, .. }) if node == t2));
    assert_eq!(a.belief.last_visit(t2), seen);
    assert_eq!(a.counters().decisions, 4);
    assert!(target(&a).is_some());
}

#[test]
fn alone_and_deaf_it_still_patrols() {
    let mut a = agent("magec", 0.0);
    // Every peer's token vanishes, and every notice of it is lost on
    // the way in, like every peer message below.
    for p in 1..6 {
        assert!(matches!(
            a.on_peer_down(p),
            Some(Notice::PeerLost { peer, told: false, .. }) if peer == p
        ));
    }
    for seq in 1..50 {
        let body = Body::Visit {
            node: 3,
            time_s: 1.0,
        };
        a.on_peer_frame(1, AgentTopic::Visit, &frame(1, seq, 1.0, body));
    }
    assert_eq!(a.counters().msgs_dropped, 5 + 49);
    assert_eq!(a.counters().msgs_in, 0);
    let visited = patrol(&mut a, 300);
    assert_eq!(a.counters().decisions, 300);
    let mut distinct = visited.clone();
    distinct.sort_unstable();
    distinct.dedup();
    let n = a.map.node_count();
    assert!(
        distinct.len() * 4 >= n * 3,
        "alone, it visited only {} of {n} nodes",
        distinct.len()
    );
}

#[test]
fn peer_frames_are_checked_before_use() {
    let mut a = agent("sebs", 1.0);
    let visit = Body::Visit {
        node: 3,
        time_s: 5.0,
    };
    a.set_sim_time(10.0);
    a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 1, 5.0, visit.clone()));
    assert_eq!(a.counters().msgs_in, 1);
    assert_eq!(a.belief().last_visit(3), 5.0);
    let mut foreign = frame(2, 2, 5.0, visit.clone());
    foreign[0] ^= 0xff; // no longer a frame of this protocol
    for (from, topic, bytes) in [
        (3, AgentTopic::Visit, frame(2, 2, 5.0, visit.clone())), // sender is not the key's
        (0, AgentTopic::Visit, frame(0, 2, 5.0, visit.clone())), // its own echo
        (9, AgentTopic::Visit, frame(9, 2, 5.0, visit.clone())), // not in the fleet
        (2, AgentTopic::Intent, frame(2, 2, 5.0, visit.clone())), // wrong topic
        (2, AgentTopic::Visit, foreign),
        (2, AgentTopic::Visit, vec![0u8; 3]),
    ] {
        a.on_peer_frame(from, topic, &bytes);
    }
    let c = a.counters();
    assert_eq!(c.msgs_rejected, 6);
    assert_eq!((c.rejected_sender, c.rejected_tag), (3, 2));
    assert_eq!(c.msgs_in, 1);
    // Another fleet's frame.
    let mut other = frame(2, 3, 5.0, visit);
    let msg = proto::decode(&other, &key()).unwrap();
    let msg = Message {
        envelope: Envelope {
            fleet: 2,
            ..msg.envelope
        },
        ..msg
    };
    other = vec![0u8; MAX_ENCODED_LEN];
    let len = proto::encode(&msg, &key(), &mut other).unwrap().len();
    a.on_peer_frame(2, AgentTopic::Visit, &other[..len]);
    assert_eq!(a.counters().msgs_rejected, 7);
    assert_eq!(a.counters().rejected_sender, 4);
}

#[test]
fn forged_and_replayed_frames_are_counted_and_never_applied() {
    let mut a = agent("sebs", 1.0);
    a.set_sim_time(100.0);
    let visit = |node| Body::Visit { node, time_s: 99.0 };
    // Forged: a frame claiming a visit, tagged with a key not the fleet's.
    let forger = FleetKey::new(&[0xee; 32]).unwrap();
    let msg = Message {
        envelope: Envelope {
            fleet: 1,
            sender: 2,
            boot: 1,
            seq: 1,
            time_s: 99.0,
        },
        body: visit(4),
    };
    let mut buf = vec![0u8; MAX_ENCODED_LEN];
    let forged = proto::encode(&msg, &forger, &mut buf).unwrap().to_vec();
    a.on_peer_frame(2, AgentTopic::Visit, &forged);
    assert_eq!(a.counters().rejected_tag, 1);
    assert_eq!(a.belief().last_visit(4), 0.0);
    // A forged frame does not move the window: the genuine seq 1 passes.
    let genuine = frame(2, 1, 99.0, visit(5));
    a.on_peer_frame(2, AgentTopic::Visit, &genuine);
    assert_eq!(a.belief().last_visit(5), 99.0);
    // Replayed, now and after later frames: refused.
    a.on_peer_frame(2, AgentTopic::Visit, &genuine);
    a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 2, 99.0, visit(6)));
    a.on_peer_frame(2, AgentTopic::Visit, &genuine);
    assert_eq!(a.counters().rejected_replay, 2);
    assert_eq!(a.counters().msgs_in, 2);
    // The peer restarted (boot 2) and numbers from 1 again: accepted;
    // its first boot's frames are now stale.
    let mut restarted = Message {
        envelope: Envelope {
            boot: 2,
            ..msg.envelope
        },
        body: visit(7),
    };
    restarted.envelope.seq = 1;
    let len = proto::encode(&restarted, &key(), &mut buf).unwrap().len();
    a.on_peer_frame(2, AgentTopic::Visit, &buf[..len]);
    assert_eq!(a.belief().last_visit(7), 99.0);
    a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 3, 99.0, visit(8)));
    assert_eq!(a.belief().last_visit(8), 0.0);
    let c = a.counters();
    assert_eq!((c.rejected_tag, c.rejected_replay, c.msgs_in), (1, 3, 3));
    assert_eq!(c.msgs_rejected, 4);
    // Robot-side frames too: a replayed clock tick and a forged pose.
    a.on_clock_frame(&frame(MONITOR_ID, 1, 120.0, Body::Clock { time_s: 120.0 }));
    a.on_clock_frame(&frame(MONITOR_ID, 1, 120.0, Body::Clock { time_s: 120.0 }));
    let pose = Message {
        envelope: Envelope {
            sender: 0,
            ..msg.envelope
        },
        body: Body::Pose {
            x_m: 0.0,
            y_m: 0.0,
            heading_rad: 0.0,
        },
    };
    let forged_pose = proto::encode(&pose, &forger, &mut buf).unwrap().to_vec();
    assert_eq!(a.on_pose_frame(&forged_pose), None);
    let c = a.counters();
    assert_eq!((c.rejected_tag, c.rejected_replay), (2, 4));
    assert_eq!(a.now(), 120.0);
}

#[test]
fn digests_catch_up_and_merge_by_maximum() {
    let mut a = agent("magec", 1.0);
    a.set_sim_time(100.0);
    let n = a.map.node_count();
    let digest = |t: f64| Body::BeliefDigest {
        first: 0,
        last_visit_s: (0..n.min(MAX_IDLENESS_NODES))
            .map(|u| t + u as f64)
            .collect(),
    };
    a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 1, 90.0, digest(50.0)));
    assert_eq!(a.belief().last_visit(7), 57.0);
    // Older news, duplicates and a late copy change nothing.
    a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 2, 90.0, digest(10.0)));
    a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 1, 90.0, digest(50.0)));
    assert_eq!(a.belief().last_visit(7), 57.0);
    // A report from far in the future is held to now + the clock skew.
    a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 3, 90.0, digest(1.0e6)));
    assert_eq!(a.belief().last_visit(0), 100.0 + CLOCK_SKEW_S);
}

#[test]
fn liveliness_marks_peers_lost_and_back_once() {
    let mut a = agent("magec", 1.0);
    assert_eq!(a.on_peer_up(3), None);
    assert!(matches!(
        a.on_peer_down(3),
        Some(Notice::PeerLost {
            peer: 3,
            told: true,
            ..
        })
    ));
    assert_eq!(a.on_peer_down(3), None);
    assert!(a.belief().peers()[3].gone);
    assert_eq!(a.gone_mask(), 1 << 3);
    assert!(matches!(
        a.on_peer_up(3),
        Some(Notice::PeerBack { peer: 3, .. })
    ));
    assert!(!a.belief().peers()[3].gone);
    // Its own id and ids outside the fleet are ignored.
    assert_eq!(a.on_peer_down(0), None);
    assert_eq!(a.on_peer_down(40), None);
    assert_eq!(a.gone_mask(), 0);
}

#[test]
fn digests_go_out_every_period_or_never() {
    let digests = |period: f64| {
        let config: AgentConfig = serde_json::from_str(&format!(
            r#"{{"fleet": 1, "agent": 0, "fleet_size": 6, "map": "cumberland", "fleet_key": "{KEY_HEX}",
                "strategy": "cr", "clock": "sim", "digest_period_s": {period}}}"#
        ))
        .unwrap();
        let mut a = Agent::new(config.setup().unwrap()).unwrap();
        let p = a.map.position(0);
        let mut sent = 0;
        for k in 1..=100 {
            let t = f64::from(k);
            a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
            let pose = Body::Pose {
                x_m: p.x,
                y_m: p.y,
                heading_rad: 0.0,
            };
            a.on_pose_frame(&frame(0, k, t, pose));
            a.tick();
            while let Some(out) = a.pop_outgoing() {
                if let Key::Agent {
                    topic: AgentTopic::Belief,
                    ..
                } = out.key
                {
                    sent += 1;
                }
            }
        }
        sent
    };
    // At the first tick with a pose (1 s), then at 11, 21, ..., 91 s.
    assert_eq!(digests(10.0), 10);
    assert_eq!(digests(0.0), 0);
}

#[test]
fn the_injected_loss_drops_liveliness_notices_like_frames() {
    // Nothing delivered: the token's loss is logged, the belief and the
    // strategy are not told, and the drop is counted.
    let mut deaf = agent("cr", 0.0);
    assert!(matches!(
        deaf.on_peer_down(3),
        Some(Notice::PeerLost {
            peer: 3,
            told: false,
            ..
        })
    ));
    assert_eq!(deaf.gone_mask(), 0);
    assert!(!deaf.belief().peers()[3].gone);
    assert_eq!(deaf.counters().msgs_dropped, 1);
    // The token itself was seen to go and to come back, once each.
    assert_eq!(deaf.on_peer_down(3), None);
    assert!(matches!(
        deaf.on_peer_up(3),
        Some(Notice::PeerBack { peer: 3, .. })
    ));
    assert_eq!(deaf.on_peer_up(3), None);
    // Half delivered: the draw is the one for the peer's next frame
    // (its boot, the sequence number after the highest heard), so the
    // same agent and history give the same answer, and over many peers'
    // histories about half the notices get through.
    // One agent, peer 2 restarting 200 times: each boot's first frame,
    // then its token goes and comes back.
    let told = || {
        let mut a = agent("cr", 0.5);
        (1..=200)
            .map(|boot| {
                let body = Body::Visit {
                    node: 3,
                    time_s: 1.0,
                };
                a.on_peer_frame(2, AgentTopic::Visit, &frame_of_boot(2, boot, 1, 1.0, body));
                let told = matches!(a.on_peer_down(2), Some(Notice::PeerLost { told: true, .. }));
                a.on_peer_up(2);
                told
            })
            .collect::<Vec<bool>>()
    };
    let runs = told();
    assert_eq!(runs, told());
    let delivered = runs.iter().filter(|&&t| t).count();
    assert!((70..=130).contains(&delivered), "{delivered} of 200");
}

#[test]
fn the_same_inputs_give_the_same_decisions() {
    let run = || {
        let mut a = agent("magec", 0.5);
        patrol(&mut a, 60)
    };
    assert_eq!(run(), run());
}
