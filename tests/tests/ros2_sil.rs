//! End to end through ROS 2: real `firmware-agent` processes drive robots
//! that speak ROS 2 / Nav2 over Zenoh (`hil-sim sil --robot-interface
//! ros2`: a router per robot on loopback playing Nav2's
//! `navigate_to_pose`, TF and odometry in rmw_zenoh's wire format), with
//! faults of the simulated Nav2. Each fault must show in every agent's
//! telemetry as its named counter and in its log as a `robot_fault` line,
//! no agent may crash, and the robots must go on patrolling once the faults
//! are over. A second run goes through the zenoh-bridge-ros2dds dialect,
//! with the robots' sensing as sense frames (`--ros-sensing frames`).
//!
//! Short runs (two robots, a few minutes of fleet time at 20×) so that the
//! suite stays within CI's budget; `docs/ros2.md` gives the figures of the
//! default scenario.

use std::process::Command;

use serde_json::Value;
use tests::{binaries, run_json};

fn sil(name: &str, port: u16, speedup: u32, args: &[&str]) -> Value {
    let bin = binaries();
    let dir = std::env::temp_dir().join(format!("magec-e2e-ros2-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = run_json(
        Command::new(bin.join("hil-sim"))
            .arg("sil")
            .args([
                "--strategy",
                "cyclic",
                "--agents",
                "2",
                "--seed",
                "0",
                "--speedup",
                &speedup.to_string(),
            ])
            .args([
                "--robot-interface",
                "ros2",
                "--base-port",
                &port.to_string(),
                "--json",
            ])
            .args(args)
            .arg("--agent-bin")
            .arg(bin.join("firmware-agent"))
            .arg("--run-dir")
            .arg(&dir),
    );
    std::fs::remove_dir_all(&dir).ok();
    out
}

fn port(offset: u16) -> u16 {
    21_000 + (std::process::id() % 15_000) as u16 + offset
}

/// Checks what every run must show: no crash, no error logged, both
/// agents stopped cleanly.
fn healthy(out: &Value) {
    assert_eq!(out["crashes"], 0, "{:#}", out["agents_report"]);
    for a in out["agents_report"].as_array().unwrap() {
        assert_eq!(a["fate"], "stopped", "{a:#}");
        assert_eq!(a["log_errors"].as_array().unwrap().len(), 0, "{a:#}");
    }
}

#[test]
fn nav2_faults_are_counted_named_and_survived() {
    // Fault windows (fleet seconds), one after the other, for both robots.
    let faults = [
        "reject@30:25",
        "abort@75:25",
        "slow-result@120:45",
        "no-attachment@185:15",
        "wrong-hash@220:20",
        "router-down@260:15",
    ];
    let last_fault_end = 275.0;
    // No attrition: every robot must live through the faults and after them.
    let mut args = vec!["--duration", "420", "--attrition", "none"];
    for f in &faults {
        args.extend(["--nav2-fault", f]);
    }
    let out = sil("faults", port(0), 20, &args);
    healthy(&out);
    let ros2 = &out["ros2"];
    assert_eq!(ros2["dialect"], "rmw_zenoh");

    // Each fault as its named condition, counted and logged by each agent.
    let expected = [
        ("reject", "goals_rejected"),
        ("abort", "goals_aborted"),
        ("slow-result", "results_late"),
        ("no-attachment", "missing_attachment"),
        ("wrong-hash", "type_hash_mismatch"),
    ];
    for a in out["agents_report"].as_array().unwrap() {
        let robot = &a["telemetry"]["robot"];
        eprintln!("agent {}: {robot}", a["id"]);
        let logged: Vec<&str> = a["robot_faults"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect();
        for (fault, counter) in expected {
            assert!(
                robot[counter].as_u64().unwrap() > 0,
                "{fault}: {counter} not counted: {robot:#}"
            );
            assert!(
                logged.contains(&counter),
                "{fault}: {counter} not logged: {logged:?}"
            );
        }
        // The router going away: the server's token vanished, or the
        // queries found nobody, or a result was lost with it.
        let router = ["server_lost", "no_response", "results_lost"];
        assert!(
            router
                .iter()
                .any(|c| robot[c].as_u64().unwrap() > 0 && logged.contains(c)),
            "router-down left no trace: {robot:#}"
        );
        // The late result was taken from the pose and its goal cancelled.
        assert!(robot["goals_canceled"].as_u64().unwrap() > 0, "{robot:#}");
        assert_eq!(robot["pose_source"], "tf", "{robot:#}");
        assert_eq!(robot["server_up"], true, "{robot:#}");
    }
    // The simulated Nav2 saw the faults it injected, restarted its router,
    // and goals succeeded again after the last fault: the patrol went on.
    for r in ros2["robots"].as_array().unwrap() {
        assert_eq!(
            r["injected"].as_array().unwrap().len(),
            faults.len(),
            "{r:#}"
        );
        assert_eq!(r["router_restarts"], 1, "{r:#}");
        assert!(r["goals_rejected"].as_u64().unwrap() > 0, "{r:#}");
        // The late goals taken from the pose were cancelled on the robot.
        assert!(r["goals_canceled"].as_u64().unwrap() > 0, "{r:#}");
        let last = r["last_success_s"].as_f64().unwrap();
        assert!(
            last > last_fault_end + 30.0,
            "no goal succeeded after the faults: {r:#}"
        );
    }
    assert!(out["decisions"].as_u64().unwrap() > 10, "{out:#}");
}

#[test]
fn a_dds_robot_behind_zenoh_bridge_ros2dds_patrols() {
    let out = sil(
        "ros2dds",
        port(100),
        20,
        &[
            "--duration",
            "150",
            "--ros-dialect",
            "ros2dds",
            "--ros-sensing",
            "frames",
        ],
    );
    healthy(&out);
    assert_eq!(out["ros2"]["dialect"], "ros2dds");
    for a in out["agents_report"].as_array().unwrap() {
        // `robot.sensing = "frames"`: the agents took the robots' sense
        // frames (the harness publishes them at 2 Hz of fleet time: ~300
        // in 150 s, of which the last telemetry document has most).
        let sensed = a["telemetry"]["sense_frames"].as_u64().unwrap();
        assert!(sensed >= 100, "sense frames taken: {sensed}: {a:#}");
        let robot = &a["telemetry"]["robot"];
        assert_eq!(robot["dialect"], "ros2dds", "{robot:#}");
        assert!(robot["goals_succeeded"].as_u64().unwrap() >= 2, "{robot:#}");
        assert_eq!(robot["server_up"], true, "{robot:#}");
        // No fault in a clean run.
        for (name, value) in robot.as_object().unwrap() {
            if [
                "goals_rejected",
                "goals_aborted",
                "no_response",
                "malformed",
                "type_hash_mismatch",
                "missing_attachment",
            ]
            .contains(&name.as_str())
            {
                assert_eq!(value, 0, "{name}: {robot:#}");
            }
        }
    }
    assert!(out["decisions"].as_u64().unwrap() >= 4, "{out:#}");
}

/// Nav2 answers `get_result` when the goal ends, which may be minutes
/// after it was asked; a Zenoh query ends after 10 s unless its client asks
/// for more. With results held back (`slow-result`) at real time and the
/// agents told to wait for them (a grace longer than the hold), every
/// result must reach its agent through a query that waited longer than
/// that: none lost, none taken from the pose or the status topic instead.
#[test]
fn a_result_after_more_than_ten_seconds_still_arrives() {
    let out = sil(
        "slow",
        port(200),
        1,
        &[
            "--duration",
            "60",
            "--attrition",
            "none",
            "--nav2-fault",
            "slow-result@0:60",
            "--ros-result-grace-s",
            "60",
        ],
    );
    healthy(&out);
    for a in out["agents_report"].as_array().unwrap() {
        let robot = &a["telemetry"]["robot"];
        assert!(robot["goals_succeeded"].as_u64().unwrap() >= 1, "{robot:#}");
        for lost in ["results_lost", "results_late", "results_from_status"] {
            assert_eq!(robot[lost], 0, "{lost}: {robot:#}");
        }
    }
    for r in out["ros2"]["robots"].as_array().unwrap() {
        // SLOW_RESULT_S (20 s) after the robot reached its goal, at 1x.
        let waited = r["longest_result_wait_ms"].as_u64().unwrap();
        assert!(
            waited > 15_000,
            "the longest get_result waited {waited} ms: {r:#}"
        );
    }
}

#[test]
fn bad_ros2_options_are_refused_naming_them() {
    let bin = binaries();
    for (args, says) in [
        (
            &["--nav2-fault", "reject@1:2"][..],
            "--nav2-fault needs --robot-interface ros2",
        ),
        (
            &["--ros-dialect", "ros2dds"][..],
            "--ros-dialect needs --robot-interface ros2",
        ),
        (
            &["--ros-sensing", "frames"][..],
            "--ros-sensing needs --robot-interface ros2",
        ),
        (
            &["--ros-result-grace-s", "30"][..],
            "--ros-result-grace-s needs --robot-interface ros2",
        ),
        (
            &["--robot-interface", "ros2", "--ros-result-grace-s=-1"][..],
            "--ros-result-grace-s -1: must be positive and finite",
        ),
        (
            &[
                "--robot-interface",
                "ros2",
                "--agents",
                "2",
                "--nav2-fault",
                "abort@1:2:5",
            ][..],
            "no robot 5 in a fleet of 2",
        ),
        (
            &["--robot-interface", "ros2", "--nav2-fault", "explode@1:2"][..],
            "unknown fault \"explode\"",
        ),
        (
            &["--robot-interface", "ros2", "--nav2-fault", "reject@1"][..],
            "expected KIND@FROM:FOR",
        ),
    ] {
        let out = Command::new(bin.join("hil-sim"))
            .arg("sil")
            .args(["--duration", "1"])
            .args(args)
            .output()
            .expect("run hil-sim");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
