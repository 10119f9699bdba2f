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
//!
//! [`run`] goes through stages, each a module of its own: `spawn` (the
//! agents' configurations and processes, and the robots' Nav2 for ROS 2),
//! `harness` (the harness's Zenoh peer, recorder and view), `robots` (the
//! simulated robots, their motion, visits and frames), `inject` (attrition,
//! freezes, a campaign's kills, restarts and clock jump), and `report`
//! (what the run left, as a [`SilOutput`]).

pub mod campaign;
mod clock;
mod config;
pub mod fleet;
mod harness;
mod inject;
pub mod nav2;
mod output;
pub mod record;
pub mod replay;
mod report;
mod robots;
mod spawn;

pub use config::{
    ARRIVAL_TOLERANCE_M, FLEET_KEY_FILE, Freeze, SilConfig, SilError, fresh_fleet_key, router_port,
};
use config::{io, write_key_file};
use harness::Harness;
use inject::Injector;
pub use output::{
    AgentReport, Detection, FrameCounts, Latency, Nav2RobotReport, ProcessReport, Ros2Report,
    SilOutput,
};
use robots::SimRobots;

use std::time::{Duration, Instant};

use firmware_agent::inform::InformationModel;
use firmware_agent::robot::ros2::Sensing;
use proto::{AgentId, MAX_FLEET};

/// Runs one SIL scenario.
pub fn run(cfg: &SilConfig) -> Result<SilOutput, SilError> {
    let started = Instant::now();
    let info = check(cfg)?;
    let sc = &cfg.scenario;
    // Checks the scenario and its map and model, as `hil-sim run` does.
    let (map, plan, starts) = sc.prepare()?;
    std::fs::create_dir_all(&cfg.out_dir)
        .map_err(io(format!("create {}", cfg.out_dir.display())))?;
    let key = cfg.fleet_key.key().map_err(SilError::FleetKey)?;
    let key_path = cfg.out_dir.join(FLEET_KEY_FILE);
    write_key_file(&key_path, &cfg.fleet_key)
        .map_err(io(format!("write {}", key_path.display())))?;
    let configs = spawn::agent_configs(cfg, &info, &plan.origins);
    let mut harness = Harness::open(cfg, &map, &configs, key.clone())?;
    // The robots' routers and Nav2 stacks, before their agents.
    let mut nav2s = spawn::start_nav2s(cfg)?;
    let mut procs = spawn::start_agents(cfg, &configs, &harness)?;
    let mut robots = SimRobots::place(&map, &starts, sc, cfg.ros2.is_some());
    let mut faults = Injector::new(cfg);

    // This project's robots report what they sense; ROS 2 robots only when
    // their agents read sense frames (`robot.sensing = "frames"`).
    let sense_frames = cfg
        .ros2
        .as_ref()
        .is_none_or(|plan| plan.sensing == Sensing::Frames);
    let steps = ((sc.duration_s - faults.jump_s()) / cfg.step_s)
        .round()
        .max(0.0) as u64;
    let pose_every = ((1.0 / cfg.pose_hz) / cfg.step_s).round().max(1.0) as u64;
    let sense_every = ((1.0 / cfg.sense_hz) / cfg.step_s).round().max(1.0) as u64;
    let dt = cfg.step_s as f32;
    let wall0 = Instant::now();
    let mut t = 0.0;
    for k in 0..=steps {
        let motion_t = k as f64 * cfg.step_s;
        t = faults.fleet_time(k, motion_t, &harness);
        harness.set_time(t);
        if k > 0 {
            robots.drive(&harness.shared().goals(), dt);
        }
        robots.record_visits(&map, t);
        faults.apply(cfg, k, t, &mut robots, &mut procs, &harness);
        harness.clock(t);
        if !nav2s.is_empty() {
            // ROS 2 robots: Nav2 and TF instead of pose and sensing frames.
            robots.step_nav2(&mut nav2s, &cfg.noise, t, k % pose_every == 0);
        } else if k % pose_every == 0 {
            robots.publish_poses(&mut harness, &cfg.noise, t);
        }
        if k % sense_every == 0 && sense_frames {
            robots.publish_sensing(&map, &mut harness, sc.obs_radius_m, t);
        }
        // The view at the robots' pose rate.
        if k % pose_every == 0 {
            harness.publish_view();
        }
        // Pace: simulated time runs `speedup` times the wall clock (the
        // clock jump takes no wall time).
        let target = Duration::from_secs_f64(motion_t / cfg.speedup);
        if let Some(wait) = target.checked_sub(wall0.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    let loop_wall_s = wall0.elapsed().as_secs_f64();
    robots.truth.advance(t, robots.alive_count());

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
    let (log_path, mcap_path) = (harness.log_path.clone(), harness.mcap_path.clone());
    let (closed, shared) = harness.close()?;
    report::report(report::Finished {
        cfg,
        info: &info,
        map: &map,
        key: &key,
        started,
        sim_s: t,
        motion_s: steps as f64 * cfg.step_s,
        loop_wall_s,
        procs: &procs,
        robots,
        faults: &faults,
        shared: &shared,
        ros2,
        log_path,
        mcap_path,
        view_refused_frames: closed.view_refused_frames,
    })
}

/// The run's own settings, before anything starts; the information model
/// the agents get.
fn check(cfg: &SilConfig) -> Result<InformationModel, SilError> {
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
    Ok(info)
}
