//! The software-in-the-loop harness: real `firmware-agent` processes, one
//! per robot, talking over Zenoh on loopback, driving simulated robots.
//!
//! The harness is the world around the agents. It opens a Zenoh peer on
//! `tcp/127.0.0.1:<base_port>` (multicast scouting off, so nothing leaves the
//! machine), starts the agents one by one (agent `i` listens on
//! `base_port + 1 + i` and connects to the harness and to every agent before
//! it, so the fleet is a full mesh without discovery), and then steps the
//! simulation: every `step_s` it moves each robot towards its latest goal
//! with the kinematic model ([`crate::kinematics`]), records true visits,
//! publishes the clock, each robot's measured pose and (less often) what it
//! senses within the observation radius, and sleeps so that simulated time
//! runs `speedup` times faster than the wall clock.
//!
//! Faults: at the attrition times the lowest-id live agent is SIGKILLed;
//! optional freezes SIGSTOP an agent for a while; message loss is injected at
//! each receiver (the agents' `fault_injection`, seeded per run, Bernoulli or
//! bursty as the scenario says). A fault campaign ([`campaign`], `hil-sim
//! sil --faults campaign`) adds SIGKILLs followed by restarts, freezes,
//! fleet-wide loss bursts and a jump of the clock, and measures the
//! recovery. Every frame on the fleet's keys is recorded ([`record`]) for
//! `hil-sim replay` ([`replay`]).
//!
//! With a ROS 2 robot interface ([`SilConfig::ros2`], `hil-sim sil
//! --robot-interface ros2`), each robot is a ROS 2 robot instead: the
//! agents drive it through its Nav2 over a second Zenoh session to the
//! robot's own router ([`nav2`]: a router per robot on loopback playing
//! Nav2, TF and odometry), the harness publishes no pose or sensing frames,
//! and the robots drive to the goals Nav2 accepted.
//!
//! Every frame is authenticated with a fleet key made afresh for each run
//! ([`fresh_fleet_key`]); it is written to `fleet.key` in the run directory
//! (owner-only) for replays, and left out of the run log's configurations.

pub mod campaign;
mod config;
pub mod fleet;
pub mod nav2;
mod output;
pub mod record;
pub mod replay;

pub use config::{
    ARRIVAL_TOLERANCE_M, FLEET_KEY_FILE, Freeze, SilConfig, SilError, fresh_fleet_key, router_port,
};
use config::{io, write_key_file};
pub use output::{
    AgentReport, Detection, FrameCounts, Latency, Nav2RobotReport, ProcessReport, Ros2Report,
    SilOutput,
};

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use firmware_agent::agent::ClockSource;
use firmware_agent::config::{AgentConfig, FaultInjection};
use firmware_agent::inform::InformationModel;
use firmware_agent::link::{LinkSettings, zenoh_config};
use firmware_agent::map::Map;
use firmware_agent::robot::RobotSettings;
use firmware_agent::robot::ros2::{Ros2Settings, Sensing};
use nalgebra::Point2;
use proto::keys::{Key, RobotTopic, Wildcard};
use proto::{
    AgentId, Body, Envelope, FleetKey, MAX_ENCODED_LEN, MAX_FLEET, MONITOR_ID, Message, NodeId,
    SeenNode, SeenPeer,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use zenoh::Wait;

use crate::faults::LossModel;
use crate::kinematics::{KinematicLimits, Unicycle};
use crate::metrics::{IdlenessTracker, VISIT_RADIUS_M};
use crate::scenario::RunOutput;
use crate::view::{self, channels::HarnessEvent, channels::Viewer, state::FleetView};
use crate::world::{Start, WorldSummary, derive_seed};
use campaign::{CampaignPlan, FaultKind, InjectedFault, Restart, VisitHistory};
use fleet::{AgentProcess, Fate, LivenessEvent};
use record::{Header, LOG_VERSION, Record, Recorder};

/// A robot's latest goal: the node and where it is.
type Goal = (NodeId, Point2<f32>);

/// State shared with Zenoh's callbacks.
struct Shared {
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
}

fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// A simulated robot.
struct Robot {
    body: Unicycle,
    /// The node it last visited (its start node at first).
    last_node: NodeId,
    /// The node within the visit radius, if any (a visit counts on entry).
    inside: Option<NodeId>,
    alive: bool,
    /// When it was down: from a kill (or crash) until its restart, if any.
    downs: Vec<(f64, Option<f64>)>,
}

impl Robot {
    fn go_down(&mut self, t: f64) {
        self.alive = false;
        self.downs.push((t, None));
    }

    fn come_back(&mut self, t: f64) {
        self.alive = true;
        if let Some(last) = self.downs.last_mut() {
            last.1 = Some(t);
        }
    }

    fn alive_at(&self, t: f64) -> bool {
        !self
            .downs
            .iter()
            .any(|&(a, b)| a <= t && b.is_none_or(|b| t < b))
    }
}

/// A freeze and what became of it: when it was stopped (fleet time, UNIX
/// seconds) and resumed (fleet time).
struct FreezeState {
    freeze: Freeze,
    from_campaign: bool,
    stopped: Option<(f64, f64)>,
    resumed: Option<f64>,
}

/// A campaign kill and its restart.
struct CampaignKill {
    agent: AgentId,
    at_s: f64,
    restart_s: f64,
    /// When it was killed (fleet time, UNIX seconds) and restarted.
    killed: Option<(f64, f64)>,
    restarted: Option<f64>,
    /// Why it was not carried out.
    note: Option<String>,
}

/// A process replaced by a restart.
struct Retired {
    process: AgentProcess,
    from_s: f64,
    until_s: f64,
    telemetry: Option<serde_json::Value>,
}

/// Runs one SIL scenario.
pub fn run(cfg: &SilConfig) -> Result<SilOutput, SilError> {
    let started = Instant::now();
    let sc = &cfg.scenario;
    if !(cfg.speedup.is_finite() && cfg.speedup > 0.0) {
        return Err(SilError::Speedup(cfg.speedup));
    }
    if sc.agents > MAX_FLEET {
        return Err(SilError::TooManyAgents(sc.agents));
    }
    let info = cfg.info()?;
    if let Some(f) = cfg
        .freezes
        .iter()
        .find(|f| usize::from(f.agent) >= sc.agents)
    {
        return Err(SilError::FreezeAgent(f.agent));
    }
    if let Some(c) = &cfg.campaign
        && c.agents != sc.agents
    {
        return Err(SilError::CampaignAgents {
            plan: c.agents,
            scenario: sc.agents,
        });
    }
    if !cfg.agent_bin.is_file() {
        return Err(SilError::AgentBinary {
            path: cfg.agent_bin.display().to_string(),
            problem: "no such file (build it with `cargo build --release -p firmware_agent`)"
                .into(),
        });
    }
    // Checks the scenario and its map and model, as `hil-sim run` does.
    let (map, plan, starts) = sc.prepare()?;
    std::fs::create_dir_all(&cfg.out_dir)
        .map_err(io(format!("create {}", cfg.out_dir.display())))?;

    let key = cfg.fleet_key.key().map_err(SilError::FleetKey)?;
    let key_path = cfg.out_dir.join(FLEET_KEY_FILE);
    write_key_file(&key_path, &cfg.fleet_key)
        .map_err(io(format!("write {}", key_path.display())))?;
    let configs = agent_configs(cfg, &info, &plan.origins);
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
    let mcap = view::sinks::record(viewer.context(), &mcap_path)
        .map_err(|e| SilError::View(e.to_string()))?;
    run_metadata(&mcap, &mcap_path, cfg, &map, &configs)
        .map_err(|e| SilError::View(e.to_string()))?;
    let live = match &cfg.monitor {
        Some(address) => Some(
            view::sinks::serve(
                viewer.context(),
                address,
                &format!("hil-sim sil, fleet {}", cfg.fleet),
            )
            .map_err(|e| SilError::View(e.to_string()))?,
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
    let zconf = zenoh_config(&settings).map_err(|e| SilError::Zenoh(e.to_string()))?;
    let session = zenoh::open(zconf)
        .wait()
        .map_err(|e| SilError::Zenoh(e.to_string()))?;
    let zerr = |e: zenoh::Error| SilError::Zenoh(e.to_string());

    let tx = recorder.sender();
    let sh = shared.clone();
    let fleet_id = cfg.fleet;
    let feed = view::feed::Feed::start(viewer.clone());
    let v = feed.sender();
    let _all = session
        .declare_subscriber(Wildcard::All.to_key_string(fleet_id).as_str())
        .callback(move |sample| on_frame(&sh, &tx, &v, &sample))
        .wait()
        .map_err(zerr)?;
    let sh = shared.clone();
    let tx = recorder.sender();
    let v = feed.sender();
    let _alive = session
        .liveliness()
        .declare_subscriber(Wildcard::Alive.to_key_string(fleet_id).as_str())
        .history(true)
        .callback(move |sample| {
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
            v.token(id, up, now);
            v.harness_event(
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
        })
        .wait()
        .map_err(zerr)?;
    let events = recorder.sender();
    let view = feed.sender();
    let event = |event: &str, agent: Option<AgentId>, sim_s: f64| {
        let now = unix_ns();
        view.harness_event(
            HarnessEvent {
                sim_s,
                event: event.into(),
                agent,
            },
            now,
        );
        let _ = events.send(Record::Event {
            wall_ns: now,
            sim_s,
            event: event.into(),
            agent,
        });
    };

    // The robots' routers and Nav2 stacks, before their agents.
    let mut nav2s: Vec<nav2::Nav2Sim> = Vec::new();
    if let Some(plan) = &cfg.ros2 {
        for i in 0..n {
            nav2s.push(
                nav2::Nav2Sim::start(i as AgentId, router_port(cfg.base_port, i), plan)
                    .map_err(SilError::Zenoh)?,
            );
        }
    }
    let mut ros_targets: Vec<Option<Point2<f32>>> = vec![None; n];
    // This project's robots report what they sense; ROS 2 robots only when
    // their agents read sense frames (`robot.sensing = "frames"`).
    let sense_frames = cfg
        .ros2
        .as_ref()
        .is_none_or(|plan| plan.sensing == Sensing::Frames);

    // Start the agents one at a time, each once the previous ones listen.
    let mut procs: Vec<AgentProcess> = Vec::with_capacity(n);
    let config_path = |i: usize| cfg.out_dir.join(format!("agent-{i}.json"));
    for (i, c) in configs.iter().enumerate() {
        let id = i as AgentId;
        let path = config_path(i);
        let text = serde_json::to_string_pretty(c).unwrap_or_default();
        std::fs::write(&path, text).map_err(io(format!("write {}", path.display())))?;
        let log = cfg.out_dir.join(format!("agent-{i}.log"));
        let mut p = fleet::spawn(&cfg.agent_bin, id, &path, &log)
            .map_err(io(format!("start {}", cfg.agent_bin.display())))?;
        event("spawn", Some(id), 0.0);
        let deadline = Instant::now() + cfg.startup_timeout;
        loop {
            let up = shared.alive_tokens.lock().map(|a| a[i]).unwrap_or(false);
            if up {
                break;
            }
            if !p.check_alive() || Instant::now() > deadline {
                return Err(SilError::Startup {
                    agent: id,
                    timeout: cfg.startup_timeout,
                    log: log.display().to_string(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        procs.push(p);
    }
    // Let the last connections between the agents settle.
    std::thread::sleep(Duration::from_millis(300));

    let mut robots: Vec<Robot> = starts
        .iter()
        .map(|s| {
            let (node, position) = match *s {
                Start::AtNode(u) => (u, map.position(u)),
                Start::OnEdge {
                    from,
                    to,
                    travelled_m,
                } => {
                    let (a, b) = (map.position(from), map.position(to));
                    let len = nalgebra::distance(&a, &b).max(f32::EPSILON);
                    (from, a + (b - a) * (travelled_m / len).min(1.0))
                }
            };
            Robot {
                body: Unicycle::at(position, 0.0),
                last_node: node,
                inside: None,
                alive: true,
                downs: Vec::new(),
            }
        })
        .collect();

    // The harness's own boot count: a second harness on the same fleet (a
    // rerun) starts above this one's, so its frames are not taken as replays.
    let boot = firmware_agent::boot::from_clock();
    let publish = |to: Key, body: Body, sender: AgentId, seq: u32, t: f64, buf: &mut [u8]| {
        let msg = Message {
            envelope: Envelope {
                fleet: fleet_id,
                sender,
                boot,
                seq,
                time_s: t,
            },
            body,
        };
        if let Ok(frame) = proto::encode(&msg, &key, buf) {
            let _ = session
                .put(to.to_key_string().as_str(), frame.to_vec())
                .wait();
        }
    };

    let limits = KinematicLimits::for_speed(sc.speed_mps as f32);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 400));
    let mut truth = IdlenessTracker::new(map.node_count(), true);
    let mut history = VisitHistory::new(map.node_count());
    let mut attrition: Vec<f64> = sc.attrition_s.clone();
    attrition.sort_by(f64::total_cmp);
    let mut attrition = attrition.into_iter().peekable();
    let mut kills: Vec<(AgentId, f64, f64)> = Vec::new(); // (agent, sim, wall unix s)
    let plan = cfg.campaign.as_ref();
    let mut freezes: Vec<FreezeState> = cfg
        .freezes
        .iter()
        .map(|&f| (f, false))
        .chain(
            plan.into_iter()
                .flat_map(|c| c.freezes())
                .map(|f| (f, true)),
        )
        .map(|(freeze, from_campaign)| FreezeState {
            freeze,
            from_campaign,
            stopped: None,
            resumed: None,
        })
        .collect();
    let mut campaign_kills: Vec<CampaignKill> = plan
        .into_iter()
        .flat_map(|c| c.kills())
        .map(|(agent, at_s, restart_s)| CampaignKill {
            agent,
            at_s,
            restart_s,
            killed: None,
            restarted: None,
            note: None,
        })
        .collect();
    let clock_jump = plan.and_then(|c| c.clock_jump());
    let mut jumped: Option<f64> = None; // fleet time the clock jumped from
    let mut retired: Vec<Vec<Retired>> = (0..n).map(|_| Vec::new()).collect();
    let mut down_telemetry: Vec<Option<serde_json::Value>> = vec![None; n];
    let mut restarts: Vec<Restart> = Vec::new();
    let mut born_s: Vec<f64> = vec![0.0; n];
    let mut buf = vec![0u8; MAX_ENCODED_LEN];
    // The clock jump shortens the run's motion, so that it still ends at
    // the scenario's duration of fleet time.
    let jump_s = clock_jump.map_or(0.0, |j| j.1);
    let steps = ((sc.duration_s - jump_s) / cfg.step_s).round().max(0.0) as u64;
    let pose_every = ((1.0 / cfg.pose_hz) / cfg.step_s).round().max(1.0) as u64;
    let sense_every = ((1.0 / cfg.sense_hz) / cfg.step_s).round().max(1.0) as u64;
    let mut seq: u32 = 0;
    let wall0 = Instant::now();
    let mut alive_count = n;
    let dt = cfg.step_s as f32;
    let mut t = 0.0;
    let clear_goal = |i: usize| {
        if let Ok(mut g) = shared.goals.lock()
            && let Some(slot) = g.get_mut(i)
        {
            *slot = None;
        }
    };
    let take_telemetry = |i: usize| {
        shared
            .telemetry
            .lock()
            .ok()
            .and_then(|mut t| t.get_mut(i).and_then(Option::take))
    };

    for k in 0..=steps {
        let motion_t = k as f64 * cfg.step_s;
        // The campaign's clock jump: the published clock leaps forward in
        // one step; the world only takes its ordinary step (module docs of
        // `campaign`).
        if let Some((at, by)) = clock_jump
            && jumped.is_none()
            && k > 0
            && motion_t >= at
        {
            jumped = Some(motion_t);
            event("clock_jump", None, motion_t + by);
        }
        t = motion_t + jumped.map_or(0.0, |_| jump_s);
        shared.sim_bits.store(t.to_bits(), Ordering::Relaxed);
        if k > 0 {
            let goals = shared.goals.lock().map(|g| g.clone()).unwrap_or_default();
            for (i, r) in robots.iter_mut().enumerate() {
                if r.alive {
                    let goal = if nav2s.is_empty() {
                        goals[i].map(|g| g.1)
                    } else {
                        ros_targets[i]
                    };
                    r.body.step(goal, &limits, dt);
                }
            }
        }
        truth.advance(t, alive_count);
        for r in robots.iter_mut().filter(|r| r.alive) {
            let near = nearest_within(&map, r.body.position, VISIT_RADIUS_M);
            if near.is_some() && near != r.inside {
                let u = near.unwrap_or(0);
                truth.visit(usize::from(u));
                history.visit(usize::from(u), t);
                r.last_node = u;
            }
            r.inside = near;
        }
        // Attrition: SIGKILL the lowest-id live agent.
        while attrition.peek().is_some_and(|&a| a <= t) {
            attrition.next();
            if let Some(i) = robots.iter().position(|r| r.alive) {
                robots[i].go_down(t);
                alive_count -= 1;
                shared.live.store(alive_count as u64, Ordering::Relaxed);
                let wall = unix_ns() as f64 * 1e-9;
                let _ = procs[i].kill();
                kills.push((i as AgentId, t, wall));
                event("sigkill", Some(i as AgentId), t);
            }
        }
        // The campaign's kills, each restarted later with its own config.
        for ck in campaign_kills.iter_mut().filter(|c| c.note.is_none()) {
            let i = usize::from(ck.agent);
            if ck.killed.is_none() && t >= ck.at_s {
                if !robots[i].alive {
                    ck.note = Some("the agent was not running".into());
                    continue;
                }
                robots[i].go_down(t);
                alive_count -= 1;
                shared.live.store(alive_count as u64, Ordering::Relaxed);
                let wall = unix_ns() as f64 * 1e-9;
                let _ = procs[i].kill();
                clear_goal(i);
                down_telemetry[i] = take_telemetry(i);
                kills.push((ck.agent, t, wall));
                ck.killed = Some((t, wall));
                event("sigkill", Some(ck.agent), t);
            }
            if let Some((killed_s, _)) = ck.killed
                && ck.restarted.is_none()
                && t >= ck.restart_s
            {
                let log = cfg
                    .out_dir
                    .join(format!("agent-{i}.restart-{}.log", retired[i].len() + 1));
                clear_goal(i);
                match fleet::spawn(&cfg.agent_bin, ck.agent, &config_path(i), &log) {
                    Ok(p) => {
                        let process = std::mem::replace(&mut procs[i], p);
                        retired[i].push(Retired {
                            process,
                            from_s: born_s[i],
                            until_s: killed_s,
                            telemetry: down_telemetry[i].take(),
                        });
                        born_s[i] = t;
                        robots[i].come_back(t);
                        alive_count += 1;
                        shared.live.store(alive_count as u64, Ordering::Relaxed);
                        ck.restarted = Some(t);
                        restarts.push(Restart {
                            agent: ck.agent,
                            killed_s,
                            restarted_s: t,
                            restarted_wall_unix_s: unix_ns() as f64 * 1e-9,
                        });
                        event("restart", Some(ck.agent), t);
                    }
                    Err(e) => ck.note = Some(format!("restart failed: {e}")),
                }
            }
        }
        for fs in freezes.iter_mut() {
            let f = fs.freeze;
            let i = usize::from(f.agent);
            if fs.stopped.is_none() && t >= f.at_s && robots[i].alive {
                fs.stopped = Some((t, unix_ns() as f64 * 1e-9));
                let _ = procs[i].freeze();
                event("sigstop", Some(f.agent), t);
            }
            if fs.stopped.is_some()
                && fs.resumed.is_none()
                && t >= f.at_s + f.for_s
                && robots[i].alive
            {
                fs.resumed = Some(t);
                let _ = procs[i].thaw();
                event("sigcont", Some(f.agent), t);
            }
        }
        // A process that died on its own is a crash, and a lost robot.
        if k % 10 == 0 {
            for (i, p) in procs.iter_mut().enumerate() {
                if robots[i].alive && !p.check_alive() {
                    robots[i].go_down(t);
                    alive_count -= 1;
                    shared.live.store(alive_count as u64, Ordering::Relaxed);
                    event("crash", Some(i as AgentId), t);
                }
            }
        }

        seq = seq.wrapping_add(1);
        view.harness_clock(t, unix_ns());
        publish(
            Key::Clock { fleet: fleet_id },
            Body::Clock { time_s: t },
            MONITOR_ID,
            seq,
            t,
            &mut buf,
        );
        // ROS 2 robots: Nav2 and TF instead of pose and sensing frames.
        if !nav2s.is_empty() {
            for (i, r) in robots.iter().enumerate() {
                if !r.alive {
                    ros_targets[i] = None;
                    continue;
                }
                let measured = r.body.measured(&cfg.noise, &mut noise_rng);
                let body = &r.body;
                ros_targets[i] = nav2s[i].step(
                    t,
                    |g| body.reached(g, &limits),
                    measured,
                    k % pose_every == 0,
                );
            }
        }
        if k % pose_every == 0 && nav2s.is_empty() {
            for (i, r) in robots.iter().enumerate().filter(|(_, r)| r.alive) {
                let (p, heading) = r.body.measured(&cfg.noise, &mut noise_rng);
                let key = Key::Robot {
                    fleet: fleet_id,
                    id: i as AgentId,
                    topic: RobotTopic::Pose,
                };
                let body = Body::Pose {
                    x_m: p.x,
                    y_m: p.y,
                    heading_rad: heading,
                };
                publish(key, body, i as AgentId, seq, t, &mut buf);
            }
        }
        if k % sense_every == 0 && sense_frames {
            let goals = if nav2s.is_empty() {
                shared.goals.lock().map(|g| g.clone()).unwrap_or_default()
            } else {
                // A ROS robot's goal is the node its Nav2 target is on.
                ros_targets
                    .iter()
                    .map(|t| {
                        let p = (*t)?;
                        Some((nearest_within(&map, p, VISIT_RADIUS_M)?, p))
                    })
                    .collect()
            };
            for i in (0..n).filter(|&i| robots[i].alive) {
                let body = sensing(&map, &robots, &goals, &truth, i, sc.obs_radius_m);
                let key = Key::Robot {
                    fleet: fleet_id,
                    id: i as AgentId,
                    topic: RobotTopic::Sense,
                };
                publish(key, body, i as AgentId, seq, t, &mut buf);
            }
        }
        // The view at the robots' pose rate.
        if k % pose_every == 0 {
            view.publish(unix_ns());
        }
        // Pace: simulated time runs `speedup` times the wall clock (the
        // clock jump takes no wall time).
        let target = Duration::from_secs_f64(motion_t / cfg.speedup);
        if let Some(wait) = target.checked_sub(wall0.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    let sim_s = t;
    let motion_s = steps as f64 * cfg.step_s;
    let loop_wall = wall0.elapsed().as_secs_f64();
    truth.advance(sim_s, alive_count);

    // Let the last frames arrive, then stop the survivors cleanly.
    std::thread::sleep(Duration::from_millis(100));
    for p in procs.iter_mut() {
        p.stop(Duration::from_secs(5));
    }
    let ros2 = cfg.ros2.as_ref().map(|plan| Ros2Report {
        dialect: plan.dialect.name(),
        faults: plan.faults.clone(),
        robots: nav2s
            .iter()
            .enumerate()
            .map(|(i, s)| Nav2RobotReport {
                id: i as AgentId,
                counters: s.counters(),
                injected: s.injected.clone(),
                last_success_s: s.last_success_s(),
            })
            .collect(),
    });
    for s in nav2s {
        s.close();
    }
    drop(_all);
    drop(_alive);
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

    // Reports per agent, from the processes, their logs and telemetry.
    let telemetry = shared
        .telemetry
        .lock()
        .map(|t| t.clone())
        .unwrap_or_default();
    let mut liveness: Vec<LivenessEvent> = Vec::new();
    let mut reports = Vec::with_capacity(n);
    let mut last_process = Vec::with_capacity(n);
    for (i, p) in procs.iter().enumerate() {
        let id = i as AgentId;
        let log = fleet::read_agent_log(&p.log_path, id).unwrap_or_default();
        let until_s = if robots[i].alive {
            sim_s
        } else {
            robots[i].downs.last().map_or(sim_s, |d| d.0)
        };
        let alive_s = (until_s - born_s[i]).max(cfg.step_s);
        let mut earlier = Vec::new();
        let mut peers_lost: Vec<AgentId> = Vec::new();
        let mut transport_errors = Vec::new();
        for r in &retired[i] {
            let old = fleet::read_agent_log(&r.process.log_path, id).unwrap_or_default();
            transport_errors.extend(old.transport_errors.iter().cloned());
            peers_lost.extend(old.liveness.iter().filter(|e| e.lost).map(|e| e.peer));
            liveness.extend(old.liveness.iter().copied());
            earlier.push(ProcessReport {
                fate: r.process.fate,
                exit: r.process.exit.clone(),
                cpu_s: r.process.stats.map(|s| s.cpu_s),
                peak_rss_bytes: r.process.stats.map(|s| s.peak_rss_bytes),
                from_s: r.from_s,
                until_s: r.until_s,
                telemetry: r.telemetry.clone(),
                log: r.process.log_path.clone(),
                log_errors: old.errors,
            });
        }
        peers_lost.extend(
            log.liveness
                .iter()
                .filter(|e| e.lost && e.fleet_time_s < sim_s)
                .map(|e| e.peer),
        );
        peers_lost.sort_unstable();
        peers_lost.dedup();
        liveness.extend(log.liveness.iter().copied());
        transport_errors.extend(log.transport_errors.iter().cloned());
        let final_counters = (p.fate == Fate::Stopped)
            .then_some(log.final_counters)
            .flatten();
        last_process.push((p.spawned_unix_ns, final_counters));
        reports.push(AgentReport {
            id,
            fate: p.fate,
            exit: p.exit.clone(),
            cpu_s: p.stats.map(|s| s.cpu_s),
            cpu_per_sim_s: p.stats.map(|s| s.cpu_s / alive_s),
            peak_rss_bytes: p.stats.map(|s| s.peak_rss_bytes),
            // A killed agent's last document was set aside at the kill.
            telemetry: telemetry[i].clone().or_else(|| down_telemetry[i].clone()),
            peers_lost,
            robot_faults: log.robot_faults,
            log_errors: log.errors,
            transport_errors,
            restarts: retired[i].len(),
            earlier,
        });
    }
    let alive_at = |a: AgentId, t: f64| robots.get(usize::from(a)).is_some_and(|r| r.alive_at(t));
    let detections = detections(&kills, &freezes, &liveness, &alive_at, n);
    let crashes = reports
        .iter()
        .map(|r| {
            usize::from(r.fate == Fate::Crashed)
                + r.earlier.iter().filter(|e| e.fate == Fate::Crashed).count()
        })
        .sum();
    let latency = latency(&shared);
    let mut frames = shared.counts.lock().map(|c| *c).unwrap_or_default();
    if let Some(r) = &ros2 {
        // Goals went to Nav2, not on the fleet's keys: count what it accepted.
        frames.goals = r.robots.iter().map(|r| r.counters.goals_accepted).sum();
    }

    let sum = |key: &str| -> u64 {
        let docs = reports.iter().flat_map(|r| {
            std::iter::once(&r.telemetry).chain(r.earlier.iter().map(|e| &e.telemetry))
        });
        docs.filter_map(|d| d.as_ref()?.get(key)?.as_u64()).sum()
    };
    let summary = WorldSummary {
        idleness: truth.summary(),
        decisions: frames.decisions,
        agents: n,
        agents_lost: robots.iter().filter(|r| !r.alive).count(),
        messages_sent: shared.copies.load(Ordering::Relaxed),
        messages_delivered: sum("msgs_in"),
        messages_dropped: sum("msgs_dropped"),
        messages_ignored: sum("msgs_ignored"),
        invalid_goals: sum("invalid_goals"),
        sim_s,
    };

    let campaign = match plan {
        None => None,
        Some(plan) => {
            let log = record::read_log(&log_path).map_err(|e| SilError::Log(e.to_string()))?;
            let tokens = shared.tokens.lock().map(|t| t.clone()).unwrap_or_default();
            let faults = injected_faults(plan, &campaign_kills, &freezes, jumped);
            let frozen: Vec<(AgentId, f64, f64)> = freezes
                .iter()
                .filter_map(|f| {
                    let (from, _) = f.stopped?;
                    Some((f.freeze.agent, from, f.resumed.unwrap_or(sim_s)))
                })
                .collect();
            Some(campaign::report(campaign::Inputs {
                plan,
                faults,
                crashes,
                history: &history,
                sim_s,
                restarts: &restarts,
                tokens: &tokens,
                liveness: &liveness,
                alive_at: &alive_at,
                freezes: &frozen,
                last_process,
                digest_period_s: info.digest_period_s.unwrap_or(f64::INFINITY),
                log: &log,
                key: &key,
                nodes: map.node_count(),
            }))
        }
    };
    Ok(SilOutput {
        run: RunOutput {
            summary,
            map: map.name().to_string(),
            strategy: sc.strategy.name().to_string(),
            info: info.label(),
            seed: sc.seed,
            wall_s: started.elapsed().as_secs_f64(),
            series: truth.take_series(),
        },
        agents_report: reports,
        detections,
        latency,
        frames,
        frames_per_s: frames.total as f64 / loop_wall.max(1e-9),
        log_path,
        mcap_path,
        view_refused_frames,
        speedup_asked: cfg.speedup,
        speedup_achieved: motion_s / loop_wall.max(1e-9),
        crashes,
        campaign,
        ros2,
    })
}

/// The campaign's faults as they were injected.
fn injected_faults(
    plan: &CampaignPlan,
    kills: &[CampaignKill],
    freezes: &[FreezeState],
    jumped: Option<f64>,
) -> Vec<InjectedFault> {
    let mut out = Vec::new();
    for k in kills {
        let (at_s, for_s) = match (k.killed, k.restarted) {
            (Some((a, _)), Some(b)) => (a, b - a),
            (Some((a, _)), None) => (a, k.restart_s - k.at_s),
            _ => (k.at_s, k.restart_s - k.at_s),
        };
        out.push(InjectedFault {
            kind: FaultKind::Sigkill,
            agent: Some(k.agent),
            at_s,
            for_s,
            delivery: None,
            injected: k.killed.is_some() && k.restarted.is_some(),
            note: k.note.clone().or_else(|| {
                (k.killed.is_some() && k.restarted.is_none())
                    .then(|| "killed, not restarted before the end".to_string())
            }),
        });
    }
    for f in freezes.iter().filter(|f| f.from_campaign) {
        let (at_s, for_s) = match (f.stopped, f.resumed) {
            (Some((a, _)), Some(b)) => (a, b - a),
            _ => (f.freeze.at_s, f.freeze.for_s),
        };
        out.push(InjectedFault {
            kind: FaultKind::Sigstop,
            agent: Some(f.freeze.agent),
            at_s,
            for_s,
            delivery: None,
            injected: f.stopped.is_some() && f.resumed.is_some(),
            note: (f.stopped.is_none() || f.resumed.is_none())
                .then(|| "the agent was not running".to_string()),
        });
    }
    for w in plan.loss_windows() {
        out.push(InjectedFault {
            kind: FaultKind::LossBurst,
            agent: None,
            at_s: w.from_s,
            for_s: w.until_s - w.from_s,
            delivery: Some(w.delivery),
            injected: true,
            note: None,
        });
    }
    if let Some((at, by)) = plan.clock_jump() {
        out.push(InjectedFault {
            kind: FaultKind::ClockJump,
            agent: None,
            at_s: jumped.unwrap_or(at),
            for_s: by,
            delivery: None,
            injected: jumped.is_some(),
            note: jumped
                .is_none()
                .then(|| "the run ended before it".to_string()),
        });
    }
    out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    out
}

/// Each agent's configuration: the scenario's strategy, map, model and
/// radius, loopback endpoints, the simulation clock, the information model
/// `info`, and the scenario's message loss injected at reception with a
/// per-run seed (with the campaign's loss bursts as windows), on every
/// frame a peer sends and on the liveliness notices, whatever the strategy:
/// the fast world's lossy links.
fn agent_configs(cfg: &SilConfig, info: &InformationModel, origins: &[NodeId]) -> Vec<AgentConfig> {
    let sc = &cfg.scenario;
    let base = (sc.comms < 1.0).then(|| sc.loss_model());
    let windows = cfg
        .campaign
        .as_ref()
        .map(CampaignPlan::loss_windows)
        .unwrap_or_default();
    let port = |i: usize| cfg.base_port as usize + 1 + i;
    (0..sc.agents)
        .map(|i| {
            let mut connect = vec![format!("tcp/127.0.0.1:{}", cfg.base_port)];
            connect.extend((0..i).map(|j| format!("tcp/127.0.0.1:{}", port(j))));
            AgentConfig {
                fleet: cfg.fleet,
                agent: i as AgentId,
                fleet_size: sc.agents,
                fleet_key: cfg.fleet_key.clone(),
                boot_file: Some(
                    cfg.out_dir
                        .join(format!("agent-{i}.boot"))
                        .display()
                        .to_string(),
                ),
                map: sc.map.clone(),
                strategy: sc.strategy.name().to_string(),
                model: sc.model.clone(),
                origins: origins.to_vec(),
                link: LinkSettings {
                    listen: vec![format!("tcp/127.0.0.1:{}", port(i))],
                    connect,
                    lease_ms: cfg.lease_ms,
                    ..LinkSettings::default()
                },
                obs_radius_m: sc.obs_radius_m.is_finite().then_some(sc.obs_radius_m),
                telemetry_hz: 1.0,
                state_hz: 1.0,
                digest_period_s: info.digest_period_s.unwrap_or(0.0),
                speed_mps: sc.speed_mps,
                goal_tolerance_m: ARRIVAL_TOLERANCE_M,
                clock: ClockSource::Sim,
                seed: derive_seed(sc.seed, i as u64),
                fault_injection: (base.is_some() || !windows.is_empty()).then(|| FaultInjection {
                    loss: base
                        .clone()
                        .unwrap_or(LossModel::Bernoulli { delivery: 1.0 }),
                    seed: derive_seed(sc.seed, 300),
                    windows: windows.clone(),
                }),
                robot: match &cfg.ros2 {
                    None => RobotSettings::Magec {},
                    Some(plan) => RobotSettings::Ros2(Ros2Settings {
                        namespace: nav2::namespace(i as AgentId),
                        router: format!("tcp/127.0.0.1:{}", router_port(cfg.base_port, i)),
                        dialect: plan.dialect,
                        sensing: plan.sensing,
                        result_grace_s: plan
                            .result_grace_s
                            .unwrap_or(Ros2Settings::default().result_grace_s),
                        ..Ros2Settings::default()
                    }),
                },
            }
        })
        .collect()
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

/// The node within `radius` of `p`, if any (nodes are metres apart, so at
/// most one is that close).
fn nearest_within(map: &Map, p: Point2<f32>, radius: f32) -> Option<NodeId> {
    map.positions()
        .iter()
        .position(|q| nalgebra::distance(&p, q) <= radius)
        .map(|u| u as NodeId)
}

/// What robot `me` senses: nodes within the radius with their true last
/// visit, and the other live robots within it with where they are on the
/// graph (at the node they stand on, or on the edge to their goal).
fn sensing(
    map: &Map,
    robots: &[Robot],
    goals: &[Option<Goal>],
    truth: &IdlenessTracker,
    me: usize,
    radius: f64,
) -> Body {
    let here = robots[me].body.position;
    let within =
        |p: Point2<f32>| radius.is_infinite() || f64::from(nalgebra::distance(&here, &p)) <= radius;
    let mut nodes = heapless::Vec::new();
    for (u, q) in map.positions().iter().enumerate() {
        if within(*q) {
            let _ = nodes.push(SeenNode {
                node: u as NodeId,
                last_visit_s: truth.last_visit(u),
            });
        }
    }
    let mut peers = heapless::Vec::new();
    for (j, r) in robots.iter().enumerate() {
        if j == me || !r.alive || !within(r.body.position) {
            continue;
        }
        let (from, to) = match (r.inside, goals[j]) {
            (Some(u), _) => (u, u),
            (None, Some((g, _))) => (r.last_node, g),
            (None, None) => (r.last_node, r.last_node),
        };
        let _ = peers.push(SeenPeer {
            agent: j as AgentId,
            from,
            to,
            x_m: r.body.position.x,
            y_m: r.body.position.y,
        });
    }
    Body::Sensed { nodes, peers }
}

fn detections(
    kills: &[(AgentId, f64, f64)],
    freezes: &[FreezeState],
    liveness: &[LivenessEvent],
    alive_at: &dyn Fn(AgentId, f64) -> bool,
    n: usize,
) -> Vec<Detection> {
    let faults = kills
        .iter()
        .map(|&(a, sim, wall)| (a, "sigkill", sim, wall))
        .chain(freezes.iter().filter_map(|f| {
            let (sim, wall) = f.stopped?;
            Some((f.freeze.agent, "sigstop", sim, wall))
        }));
    faults
        .map(|(peer, cause, sim, wall)| {
            let mut delays_s = Vec::new();
            let mut missed_by = Vec::new();
            let mut untold = Vec::new();
            for o in (0..n as AgentId).filter(|&o| o != peer && alive_at(o, sim)) {
                let first = liveness
                    .iter()
                    .filter(|e| {
                        e.observer == o && e.peer == peer && e.lost && e.wall_unix_s >= wall - 1e-3
                    })
                    .min_by(|a, b| a.wall_unix_s.total_cmp(&b.wall_unix_s));
                match first {
                    Some(e) => {
                        delays_s.push((o, e.wall_unix_s - wall));
                        if !e.told {
                            untold.push(o);
                        }
                    }
                    None => missed_by.push(o),
                }
            }
            Detection {
                peer,
                cause,
                fault_sim_s: sim,
                delays_s,
                missed_by,
                untold,
            }
        })
        .collect()
}

fn latency(sh: &Shared) -> Option<Latency> {
    let mut l = sh.latencies_ns.lock().ok()?.clone();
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
