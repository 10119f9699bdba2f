//! End to end, an intruder on the fleet's network: six real agents over
//! Zenoh on loopback run the same scenario twice, the second time with a
//! `hil-sim intruder` process connected to every one of them, publishing
//! forged visits and digests (every node "just visited"), forged clock ticks
//! and poses, replays of genuine frames it captured, and floods of random
//! bytes. Every agent must have refused every attack frame it received,
//! and the fleet's idleness must not be worse than the clean run's beyond
//! the SIL's run-to-run spread (below).

use std::process::{Command, Stdio};

use tests::{binaries, output_json as json, sil_command};

const SCENARIO: [&str; 10] = [
    "--strategy",
    "magec",
    "--duration",
    "600",
    "--attrition",
    "none",
    "--comms",
    "1.0",
    "--seed",
    "0",
];
const AGENTS: usize = 6;
/// The attacked run's time-averaged idleness may be at most this times the
/// clean run's (the measurements behind it are at the assertion).
const IDLENESS_RATIO_BOUND: f64 = 1.5;

fn sil(dir: &std::path::Path, port: u16) -> Command {
    let mut cmd = sil_command(&SCENARIO, port, &dir.join("run"));
    cmd.arg("--out").arg(dir.join("out"));
    cmd
}

fn counter(agent: &serde_json::Value, name: &str) -> u64 {
    agent["telemetry"][name]
        .as_u64()
        .unwrap_or_else(|| panic!("no {name} in {agent:#}"))
}

#[test]
fn an_intruder_without_the_key_changes_nothing_and_every_attack_is_refused() {
    let bin = binaries();
    let root = std::env::temp_dir().join(format!("magec-e2e-intruder-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    // Ports of these runs only, away from the other SIL tests' ranges.
    let port = 41_000 + (std::process::id() % 9_000) as u16;

    let clean = json(
        sil(&root.join("clean"), port).output().unwrap(),
        "clean run",
    );

    let attacked_port = port + 10;
    let run = sil(&root.join("attacked"), attacked_port)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut intruder = Command::new(bin.join("hil-sim"));
    intruder.arg("intruder").args([
        "--agents",
        &AGENTS.to_string(),
        "--from",
        "20",
        "--until",
        "560",
        "--period",
        "2",
        "--flood",
        "6",
        "--seed",
        "7",
    ]);
    for p in attacked_port..=attacked_port + AGENTS as u16 {
        intruder.args(["--connect", &format!("tcp/127.0.0.1:{p}")]);
    }
    let report = json(intruder.output().unwrap(), "intruder");
    let attacked = json(run.wait_with_output().unwrap(), "attacked run");

    // The intruder did attack, with every kind of frame.
    eprintln!("intruder: {report}");
    let rounds = report["rounds"].as_u64().unwrap();
    assert!(rounds >= 200, "{report}");
    for kind in ["forged", "replayed", "malformed"] {
        assert!(report[kind].as_u64().unwrap() >= rounds, "{kind}: {report}");
    }
    let report: hil_sim::intruder::IntruderReport = serde_json::from_value(report).unwrap();

    // Nothing crashed, and nothing was refused in the clean run.
    for run in [&clean, &attacked] {
        assert_eq!(run["crashes"], 0, "{:#}", run["agents_report"]);
    }
    for a in clean["agents_report"].as_array().unwrap() {
        assert_eq!(counter(a, "msgs_rejected"), 0, "{a:#}");
    }
    // The harness's fleet view (what Foxglove is shown, run.mcap) refused
    // every forged, malformed and replayed frame too, and nothing else:
    // nothing of the clean run, no genuine frame of the attacked one.
    assert_eq!(clean["view_refused_frames"], 0);
    let refused = attacked["view_refused_frames"].as_u64().unwrap();
    let bad = report.forged + report.malformed + report.replayed;
    eprintln!(
        "fleet view: {refused} frames refused; the intruder sent {bad} forged, malformed or replayed"
    );
    assert_eq!(
        refused, bad,
        "refused by the view against attack frames sent"
    );

    // Every attack frame each agent received was refused and counted: the
    // forged and malformed ones for their tag, the replays by the window.
    for (i, a) in attacked["agents_report"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let expected = report.expected(i);
        let (rejected, tag, replay, sender, dropped) = (
            counter(a, "msgs_rejected"),
            counter(a, "rejected_tag"),
            counter(a, "rejected_replay"),
            counter(a, "rejected_sender"),
            counter(a, "msgs_dropped"),
        );
        eprintln!(
            "agent {i}: {rejected} refused of {expected} attack frames \
             (tag {tag}, replay {replay}, sender {sender}; ring drops {dropped})"
        );
        assert_eq!(
            dropped, 0,
            "agent {i} dropped frames from a full ring: {a:#}"
        );
        assert_eq!(rejected, expected, "agent {i}: {a:#}");
        assert_eq!(tag + replay + sender, rejected, "agent {i}: {a:#}");
        assert!(replay > 0 && tag > 0, "agent {i}: {a:#}");
    }

    // The attack did not make the fleet patrol worse, beyond the SIL's own
    // run-to-run spread: the agents are separate processes, so message
    // timing differs between two runs of one scenario and MAGEC's decisions
    // with it. One-sided: an attacked run that patrols better is that
    // spread, not an effect of the attack. Measured on this scenario
    // (2-core machines, debug build), time-averaged idleness of single
    // runs: clean 45.4, 48.8, 48.0, 46.4, 49.2, 59.6 s; attacked 47.7,
    // 51.0, 56.6, 45.5, 46.1, 50.2 s. The pairs' attacked/clean ratios went
    // from 0.84 to 1.18, and two independent runs can be 60 / 45 = 1.33
    // apart: the 15 % two-sided bound this test had failed `.ci/run` twice
    // (ratios 1.18 and 0.84). The bound is 1.5 × clean. An attack that got
    // through is far above it: with the agents' tag check broken on
    // purpose (a forged frame accepted whatever its tag), the attacked
    // fleet's idleness was 292.7 s. (The refusal counts
    // above are the exact check; this one says what a missed attack would
    // cost.) The speedup and latency printed below say whether a run was
    // starved.
    let (with, without) = (
        attacked["avg_idleness_s"].as_f64().unwrap(),
        clean["avg_idleness_s"].as_f64().unwrap(),
    );
    for (name, run) in [("clean", &clean), ("attacked", &attacked)] {
        eprintln!(
            "{name}: avg_idleness_s {:.2}, speedup achieved {} of {}, frame latency {}",
            run["avg_idleness_s"].as_f64().unwrap_or(f64::NAN),
            run["speedup_achieved"],
            run["speedup_asked"],
            run["latency"]
        );
    }
    assert!(
        with <= IDLENESS_RATIO_BOUND * without,
        "attacked {with} s vs clean {without} s"
    );
    std::fs::remove_dir_all(&root).ok();
}
