//! Does a decision allocate? The observation builder promises it does not;
//! the policy's own input filling is meant not to either, leaving only what
//! tract allocates inside its run.
//!
//! A counting global allocator tallies, per thread, the allocations made
//! while a closure runs. The test asserts that `Observation::build` and
//! `Policy::set_inputs` (run right after a decision, when tract must have let
//! go of the inputs, or they would be copied) make none, and that the count
//! per `Policy::decide` (our input filling plus tract's run) is tract's
//! floor: the same at every decision and at most two and a half per node
//! of the plan (tract 0.23 gives each node's output a fresh tensor at every
//! run). It
//! prints that count with the sizes of its first allocations, so a clone of
//! an input tensor would stand out.
//! To see the numbers:
//!
//! ```text
//! cargo test -p firmware_agent --test allocations -- --nocapture
//! ```
//!
//! Own file, own process: the allocator is global, and keeping it out of
//! the other tests keeps their timings honest.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::Arc;

use firmware_agent::belief::Belief;
use firmware_agent::map::shipped;
use firmware_agent::observation::{NODE_FEATURES, Observation, ObservationLimits};
use firmware_agent::policy::{Capacity, Model, Policy, Selection};

mod common;
use common::{AGENTS, World};

/// Sizes of the first allocations kept per measurement.
const KEPT: usize = 256;

thread_local! {
    // Const-initialised cells without destructors: reading them never
    // allocates, so the allocator can use them.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static BYTES: Cell<usize> = const { Cell::new(0) };
    static SIZES: Cell<[usize; KEPT]> = const { Cell::new([0; KEPT]) };
}

/// `System`, counting the allocations (alloc, alloc_zeroed, realloc) of the
/// thread that is counting.
struct Counting;

fn note(size: usize) {
    let _ = COUNTING.try_with(|on| {
        if on.get() {
            let k = ALLOCS.get();
            if k < KEPT {
                let mut sizes = SIZES.get();
                sizes[k] = size;
                SIZES.set(sizes);
            }
            ALLOCS.set(k + 1);
            BYTES.set(BYTES.get() + size);
        }
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// What one measured closure allocated.
#[derive(Clone, Copy, Debug)]
struct Tally {
    allocs: usize,
    bytes: usize,
    /// Sizes of the first `KEPT` allocations.
    sizes: [usize; KEPT],
}

fn counted<R>(f: impl FnOnce() -> R) -> (R, Tally) {
    ALLOCS.set(0);
    BYTES.set(0);
    SIZES.set([0; KEPT]);
    COUNTING.set(true);
    let r = f();
    COUNTING.set(false);
    let tally = Tally {
        allocs: ALLOCS.get(),
        bytes: BYTES.get(),
        sizes: SIZES.get(),
    };
    (r, tally)
}

const DECISIONS: usize = 100;

/// Start-up (allocating freely), warm-up, then `DECISIONS` measured
/// decisions; returns the allocations `Policy::set_inputs` made in them
/// (each right after a run, when tract must have let go of the inputs or
/// `Arc::make_mut` copies them).
fn measure(file: &str, label: &str) -> usize {
    let map = shipped("cumberland").unwrap();
    let capacity = Capacity::for_map(&map, AGENTS);
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(file);
    let model = Arc::new(Model::load(&path, capacity).unwrap());
    let mut policy = Policy::new(model, Selection::Greedy).unwrap();
    let mut obs = Observation::new(ObservationLimits {
        max_map_nodes: map.node_count(),
        max_agents: AGENTS,
    });
    let mut world = World::new(map, 21);
    for _ in 0..3 {
        world.step();
        world.build(&mut obs);
        policy.decide(&obs).unwrap();
    }

    let mut decides = Vec::with_capacity(DECISIONS);
    let mut writes = 0;
    for d in 0..DECISIONS {
        world.step();
        let ((), b) = counted(|| world.build(&mut obs));
        assert_eq!(
            b.allocs, 0,
            "{label}: Observation::build allocated at decision {d}: {b:?}"
        );
        let ((), w) = counted(|| policy.set_inputs(&obs.view()).unwrap());
        writes += w.allocs;
        let (action, t) = counted(|| policy.decide(&obs).unwrap());
        assert!(obs.action_mask[action]);
        decides.push(t);
    }

    let counts: Vec<usize> = decides.iter().map(|t| t.allocs).collect();
    let bytes: Vec<usize> = decides.iter().map(|t| t.bytes).collect();
    let (lo, hi) = (counts.iter().min().unwrap(), counts.iter().max().unwrap());
    // tract's floor: its plan gives every node's output a fresh tensor at
    // every run (no arena on the CPU in tract 0.23), so the count is a
    // property of the plan, the same at every decision, and one to two per
    // node (the buffer, and for some operators a shape or scratch), a few
    // more for `Reduce<Sum>` (the sum, then the tensor): 107 (f32) and
    // 162 (int8) for the 63 and 76 nodes of the format-3 actors on
    // Cumberland, 2026-12-24.
    let nodes = policy.profile(&obs.view()).unwrap().nodes.len();
    assert_eq!(
        lo, hi,
        "{label}: the allocations per decision vary ({lo}..={hi}): something beside tract's \
         per-node outputs allocates"
    );
    assert!(
        2 * *hi <= 5 * nodes,
        "{label}: {hi} allocations per decision for a plan of {nodes} nodes (more than 2.5 a \
         node)"
    );
    println!(
        "{label}: the plan runs {nodes} nodes: {hi} allocations per decision is tract's floor"
    );
    println!(
        "{label}: Observation::build: 0 allocations in {DECISIONS} builds; Policy::decide: \
         {:.1} allocations ({lo}..={hi}), {:.0} bytes per decision on average",
        counts.iter().sum::<usize>() as f64 / DECISIONS as f64,
        bytes.iter().sum::<usize>() as f64 / DECISIONS as f64,
    );
    // `Policy::set_inputs` writes node_features first: had tract kept the inputs,
    // `Arc::make_mut` would clone it, a block of exactly this size.
    let nf_bytes = capacity.nodes * NODE_FEATURES * 4;
    let first = &decides[0];
    let kept = &first.sizes[..first.allocs.min(KEPT)];
    println!(
        "{label}: one decide: first sizes {:?}…; blocks of node_features' size ({nf_bytes} B) among \
         its first {}: {}",
        &kept[..kept.len().min(12)],
        kept.len(),
        kept.iter().filter(|&&s| s == nf_bytes).count(),
    );
    writes
}

#[test]
fn a_decision_allocates_only_inside_tract() {
    for (file, label) in [("magec-lean.onnx", "f32"), ("magec-lean-int8.onnx", "int8")] {
        let writes = measure(file, label);
        println!(
            "{label}: Policy::set_inputs after a run made {writes} allocations in {DECISIONS} decisions \
             (tract let go of the inputs: no copy)"
        );
        assert_eq!(writes, 0, "{label}: writing the inputs allocated");
    }
}

/// The robot's whole observation path (`Observer::observe`: perception,
/// peers placed from their reports, the build) allocates nothing either.
#[test]
fn observing_allocates_nothing() {
    use firmware_agent::observation::Observer;
    use firmware_agent::perception::Blind;
    let map = shipped("cumberland").unwrap();
    let limits = ObservationLimits {
        max_map_nodes: map.node_count(),
        max_agents: AGENTS,
    };
    let mut observer = Observer::new(limits, 0.52);
    let mut belief = Belief::with_fleet(map.node_count(), AGENTS);
    let mut total = 0;
    for k in 0..100u16 {
        let now = 10.0 * k as f64;
        let node = k % map.node_count() as u16;
        belief.record_visit(node, now);
        // A peer's intent: it places that peer on an edge by dead reckoning.
        let peer = 1 + k % (AGENTS as u16 - 1);
        let next = map.neighbours(node)[0];
        belief.note_peer(
            peer,
            &proto::Body::Intent {
                node,
                next,
                time_s: now,
            },
            now,
        );
        let (r, t) = counted(|| {
            observer
                .observe(&map, &belief, now + 5.0, 0, node, &Blind)
                .map(|_| ())
        });
        r.unwrap();
        total += t.allocs;
    }
    assert_eq!(
        total, 0,
        "Observer::observe allocated {total} times in 100 decisions"
    );
}

/// The agent's whole decision path, frames in to frames out
/// (`Agent::on_*_frame`, `tick`, `pop_outgoing`): peer messages decoded and
/// merged, the robot's pose and sensing, the decision, the goal, intent and
/// decision record encoded. With a classic strategy nothing in it
/// allocates; with MAGEC exactly what tract's run allocates per decision.
#[test]
fn the_agent_decision_path_allocates_only_inside_tract() {
    let (sebs, _) = agent_path("sebs");
    assert_eq!(sebs, 0, "sebs: our decision path allocated");
    let (allocs, decisions) = agent_path("magec");
    let per_decision = allocs as f64 / decisions as f64;
    // tract's own count per run of the same actor, measured directly.
    let (lo, hi) = tract_allocations("magec-lean-int8.onnx");
    println!(
        "agent decision path: sebs 0 allocations; magec {per_decision:.1} per decision \
         ({decisions} decisions), tract alone {lo}..={hi} per run"
    );
    assert!(
        allocs >= lo * decisions && allocs <= hi * decisions,
        "magec's path allocated {allocs} times in {decisions} decisions; tract alone {lo}..={hi} per run"
    );
}

/// tract's allocations per `Policy::decide` (min, max) over varied
/// observations.
fn tract_allocations(file: &str) -> (usize, usize) {
    let map = shipped("cumberland").unwrap();
    let capacity = Capacity::for_map(&map, AGENTS);
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(file);
    let mut policy = Policy::new(
        Arc::new(Model::load(&path, capacity).unwrap()),
        Selection::Greedy,
    )
    .unwrap();
    let mut obs = Observation::new(ObservationLimits {
        max_map_nodes: map.node_count(),
        max_agents: AGENTS,
    });
    let mut world = World::new(map, 5);
    let mut counts = Vec::new();
    for k in 0..40 {
        world.step();
        world.build(&mut obs);
        let (_, t) = counted(|| policy.decide(&obs).unwrap());
        if k >= 3 {
            counts.push(t.allocs);
        }
    }
    (*counts.iter().min().unwrap(), *counts.iter().max().unwrap())
}

/// Runs agent 0 of a six-robot fleet through 60 counted decisions; returns
/// (allocations, decisions) of the counted part.
fn agent_path(strategy: &str) -> (usize, usize) {
    use firmware_agent::agent::Agent;
    use firmware_agent::config::AgentConfig;
    use proto::keys::{AgentTopic, Key, RobotTopic};
    use proto::{Body, Envelope, MAX_ENCODED_LEN, Message, SeenNode, SeenPeer};

    let config: AgentConfig = serde_json::from_str(&format!(
        r#"{{"fleet": 1, "agent": 0, "fleet_size": {AGENTS}, "map": "cumberland",
            "fleet_key": "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f",
            "strategy": "{strategy}", "origins": [0, 5, 10, 15, 20, 25], "clock": "sim",
            "obs_radius_m": 40.0,
            "fault_injection": {{"loss": {{"model": "bernoulli", "delivery": 0.5}}, "seed": 3}}}}"#
    ))
    .unwrap();
    let mut agent = Agent::new(config.setup().unwrap()).unwrap();
    let map = config.load_map().unwrap();
    let key = config.fleet_key.key().unwrap();
    let encode = |sender: u16, seq: u32, t: f64, body: Body| -> Vec<u8> {
        let msg = Message {
            envelope: Envelope {
                fleet: 1,
                sender,
                boot: 1,
                seq,
                time_s: t,
            },
            body,
        };
        let mut buf = vec![0u8; MAX_ENCODED_LEN];
        let len = proto::encode(&msg, &key, &mut buf).unwrap().len();
        buf.truncate(len);
        buf
    };
    let (mut allocs, mut decisions) = (0, 0);
    let mut at = 0u16;
    let mut seq = 0u32;
    for cycle in 0..80u32 {
        let t = f64::from(cycle) * 10.0;
        seq += 1;
        let target = map.position(at);
        // Everything the agent will read this cycle, made before counting.
        let clock = encode(proto::MONITOR_ID, seq, t, Body::Clock { time_s: t });
        let peers: Vec<(u16, AgentTopic, Vec<u8>)> = (1..AGENTS as u16)
            .map(|p| {
                let node = (at + 3 * p) % map.node_count() as u16;
                let next = map.neighbours(node)[0];
                let body = Body::Intent {
                    node,
                    next,
                    time_s: t - 1.0,
                };
                (p, AgentTopic::Intent, encode(p, 2 * seq, t, body))
            })
            .chain([(
                2,
                AgentTopic::Belief,
                // One sequence per sender (its replay window refuses a
                // number far below its latest).
                encode(
                    2,
                    2 * seq + 1,
                    t,
                    Body::BeliefDigest {
                        first: 0,
                        last_visit_s: (0..map.node_count()).map(|u| t - u as f64).collect(),
                    },
                ),
            )])
            .collect();
        let sense = encode(
            0,
            seq,
            t,
            Body::Sensed {
                nodes: map
                    .neighbours(at)
                    .iter()
                    .map(|&u| SeenNode {
                        node: u,
                        last_visit_s: t - 3.0,
                    })
                    .collect(),
                peers: [SeenPeer {
                    agent: 3,
                    from: at,
                    to: at,
                    x_m: target.x,
                    y_m: target.y,
                }]
                .into_iter()
                .collect(),
            },
        );
        let pose = encode(
            0,
            seq,
            t,
            Body::Pose {
                x_m: target.x,
                y_m: target.y,
                heading_rad: 0.0,
            },
        );
        let before = agent.counters().decisions;
        let mut goal = None;
        let ((), tally) = counted(|| {
            agent.on_clock_frame(&clock);
            for (p, topic, frame) in &peers {
                agent.on_peer_frame(*p, *topic, frame);
            }
            agent.on_sense_frame(&sense);
            agent.on_pose_frame(&pose);
            agent.tick();
            while let Some(out) = agent.pop_outgoing() {
                if let Key::Robot {
                    topic: RobotTopic::Goal,
                    ..
                } = out.key
                    && let Ok(Message {
                        body: Body::Goal { node, .. },
                        ..
                    }) = proto::decode(out.frame(), &key)
                {
                    goal = Some(node);
                }
            }
        });
        let decided = (agent.counters().decisions - before) as usize;
        // Start-up and warm-up (the strategies' queues find their size).
        if cycle >= 20 {
            allocs += tally.allocs;
            decisions += decided;
        }
        if let Some(g) = goal {
            at = g;
        }
    }
    assert!(decisions >= 50, "{strategy}: only {decisions} decisions");
    assert_eq!(agent.counters().msgs_rejected, 0);
    (allocs, decisions)
}

/// The ROS 2 robot interface's part of every goal, without the network:
/// the `navigate_to_pose` client's logic ([`NavClient`]) through one goal
/// (sent, accepted, result asked, SUCCEEDED, reached), the CDR of each
/// request written into a fixed buffer with its rmw_zenoh attachment, and
/// the replies and a TF message read. None of it allocates. What the
/// interface then hands Zenoh does: each query's payload is copied into a
/// buffer Zenoh owns, and Zenoh's query machinery allocates (once per
/// goal, result and cancel, not per pose).
#[test]
fn the_ros2_goal_path_allocates_nothing_before_zenoh() {
    use firmware_agent::robot::ros2::msgs::{self, Quat, Stamped, Time, status};
    use firmware_agent::robot::ros2::nav::{
        Command, Event, MAX_COMMANDS, NavClient, NavLimits, Outcome, Target,
    };
    use firmware_agent::robot::ros2::wire::Attachment;
    use nalgebra::Point2;
    use rand::SeedableRng;

    let limits = NavLimits {
        max_attempts: 3,
        service_timeout_s: 5.0,
        result_grace_s: 5.0,
        retry_delay_s: 2.0,
        tolerance_m: 0.5,
    };
    let target = Target {
        node: 7,
        x: 12.5,
        y: -3.0,
        yaw: 0.5,
    };
    // The robot's replies, as Nav2 writes them, made before counting.
    let mut result_buf = [0u8; 256];
    let result = msgs::write_get_result_response(&mut result_buf, status::SUCCEEDED, 0, "")
        .unwrap()
        .to_vec();
    let transform = Stamped {
        stamp: Time::from_secs(3.0),
        frame_id: "odom",
        child: "base_link",
        x: 12.4,
        y: -3.0,
        z: 0.0,
        q: Quat::from_yaw(0.5),
    };
    let mut tf_buf = [0u8; 512];
    let tf = msgs::write_tf(&mut tf_buf, &[transform]).unwrap().to_vec();

    let mut client = NavClient::new(limits, rand_chacha::ChaCha8Rng::seed_from_u64(7));
    let (reached, tally) = counted(|| {
        let mut out: heapless::Vec<Command, MAX_COMMANDS> = heapless::Vec::new();
        let mut buf = [0u8; 1024];
        let mut written = 0;
        let mut reached = None;
        let mut sequence_number = 0;
        let far = Some(Point2::new(0.0, 0.0));
        let there = Some(Point2::new(target.x, target.y));
        for (k, pose) in [far, far, far, there].into_iter().enumerate() {
            let now = k as f64;
            out.clear();
            if let Some(o) = client.step(Some(target), pose, now, now, &mut out) {
                reached = Some(o);
            }
            for c in &out {
                sequence_number += 1;
                let attachment = Attachment {
                    sequence_number,
                    source_timestamp_ns: (now * 1e9) as i64,
                    gid: [3; 16],
                }
                .encode();
                let len = match *c {
                    Command::SendGoal {
                        goal_id, target, ..
                    } => {
                        let goal = Stamped {
                            stamp: Time::default(),
                            frame_id: "map",
                            child: "",
                            x: target.x,
                            y: target.y,
                            z: 0.0,
                            q: Quat::from_yaw(target.yaw),
                        };
                        msgs::write_send_goal_request(&mut buf, &goal_id, &goal, "")
                            .unwrap()
                            .len()
                    }
                    Command::GetResult { goal_id, .. } => {
                        msgs::write_goal_id_request(&mut buf, &goal_id)
                            .unwrap()
                            .len()
                    }
                    Command::Cancel { goal_id } => {
                        msgs::write_cancel_request(&mut buf, &goal_id, Time::default())
                            .unwrap()
                            .len()
                    }
                };
                written += len + attachment.len();
                // Nav2's answers to each query, then the query's end.
                let query = match *c {
                    Command::SendGoal { query, .. } => {
                        let accepted = true;
                        client.on_event(Event::SendGoalReply { query, accepted }, now, now);
                        Some(query)
                    }
                    Command::GetResult { query, .. } => {
                        let (status, _) = msgs::read_get_result_response(&result).unwrap();
                        client.on_event(Event::ResultReply { query, status }, now, now);
                        Some(query)
                    }
                    Command::Cancel { .. } => None,
                };
                if let Some(query) = query {
                    let replied = true;
                    client.on_event(Event::QueryDone { query, replied }, now, now);
                }
            }
            let mut poses = 0;
            msgs::for_each_transform(&tf, |_| poses += 1).unwrap();
            assert_eq!(poses, 1);
        }
        assert!(written > 0);
        reached
    });
    assert_eq!(
        reached,
        Some(Outcome::Reached(target.node)),
        "the goal was not reached"
    );
    println!(
        "ros2 goal path: {} allocations ({} bytes) for one goal sent, accepted, asked and reached",
        tally.allocs, tally.bytes
    );
    assert_eq!(tally.allocs, 0, "the ROS 2 goal path allocated");
}
