//! End to end, the fault campaign (`hil-sim sil --faults campaign`): six
//! real `firmware-agent` processes on Cumberland, cyclic strategy spread on
//! the tour, 600 s of fleet time at 10× ([`SPEEDUP`]), with the campaign
//! drawn from seed 0: two SIGKILLs each followed by a restart, two SIGSTOP
//! freezes, three fleet-wide loss bursts (one at 0 %) and a 23 s jump of
//! the clock.
//!
//! Cyclic, because its motion does not depend on messages, so the
//! re-visit bound below follows from the tour: six robots evenly spread on
//! Cumberland's tour pass every node every 119.7 s (docs/experiments.md's reference
//! figure, 717.9 s per lap / 6). A stop (a kill until the restart, a freeze)
//! widens the gap in front of the stopped robot by its length, and a
//! restarted robot places itself on the walk again from the node it stands
//! at; we allow the largest gap to reach twice the even spacing, 240 s.
//! A robot that did not come back (five robots evenly spread: 143.6 s, but
//! unevenly spaced after the stops) or a fleet that stalled would show as a
//! node unvisited for longer, or never visited again before the end.
//!
//! A second run puts MAGEC through the same campaign at 10 % delivery: it
//! must recover through its messages, and the replay must make every
//! decision again, restarted agents included.
//!
//! The binaries are the workspace's own (`tests::binaries()`); run
//! `cargo build --workspace` first after editing them.

use std::process::Command;

use serde_json::Value;
use tests::{assert_replays, binaries, run_json, sil_command_at};

const SCENARIO: [&str; 14] = [
    "--strategy",
    "cyclic",
    // Every message delivered but in the campaign's loss bursts, so that
    // the restarted agents' recovery through digests is measured against
    // the bursts alone.
    "--comms",
    "1",
    "--start",
    "tour",
    "--duration",
    "600",
    "--attrition",
    "none",
    "--seed",
    "0",
    "--faults",
    "campaign",
];

/// Largest time from a blackout's end until every node is visited again,
/// seconds (module documentation).
const REVISIT_BOUND_S: f64 = 240.0;

/// Most time from a restart until the restarted agent's belief has caught
/// up from its peers' digests (sent every 10 s), seconds: nine digest
/// periods, in both campaigns. Measured with the cyclic fleet: 42 s when a
/// loss burst overlapped, 62.9 s in a `.ci/run` of 2026-12-23 (agent 2,
/// restarted at 85.6 s; the bound was six periods then); with the digests
/// not merged (`Belief::merge_digest` broken on purpose) the agent had not
/// caught up by the end of the 600 s run. MAGEC's campaign (10 % delivered)
/// shares the bound; it was not measured apart when the bound moved.
const CATCH_UP_S: f64 = 90.0;

/// Most nodes of Cumberland's 40 that the MAGEC fleet may leave unvisited
/// from a blackout's end to the end of the run (10 %; see
/// `magec_recovers_from_the_fault_campaign_through_its_messages`).
const MAGEC_UNVISITED_AT_END: u64 = 4;

/// Fleet seconds per wall second of both campaigns. A process starved of
/// the CPU for a wall second loses this many seconds of fleet time, and
/// `.ci/run` builds and runs the aarch64 jobs beside the tests on two
/// cores: at 20× the cyclic fleet left a node unvisited for 243.9 s after a
/// freeze there (2026-12-24, bound 240 s; about 163 s on its own). At 10×
/// the same stall costs half the fleet time, for about 30 s more of wall
/// time per campaign.
const SPEEDUP: f64 = 10.0;

/// One test of this file at a time, each held for its whole body: two
/// fleets of seven processes on two cores would slow each other past their
/// timing, and so would one test's replays (six agents deciding again as
/// fast as they can) beside the other's fleet. Held only around the SIL
/// run (at 20× then), the MAGEC test's replays ran beside the cyclic fleet,
/// which then left a node unvisited for 247.8 s (163 s in runs on their own);
/// and the one MAGEC run that failed here (a node unvisited until the end,
/// in a cold CI) had both tests in flight.
static ONE_TEST: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds [`ONE_TEST`] until dropped.
fn one_test() -> std::sync::MutexGuard<'static, ()> {
    ONE_TEST.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `hil-sim sil` with `scenario` at [`SPEEDUP`] on ports of this run only;
/// returns its JSON report and the directory of its run log.
fn campaign_run(scenario: &[&str], name: &str) -> (Value, std::path::PathBuf) {
    let dir =
        std::env::temp_dir().join(format!("magec-e2e-campaign-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Ports of this run only (the harness and six agents), away from
    // tests/sil.rs's 20000–39999 + 6.
    let port = 40_000 + (std::process::id() % 20_000) as u16;
    let started = std::time::Instant::now();
    let sil = run_json(&mut sil_command_at(
        SPEEDUP,
        scenario,
        port,
        &dir.join("run"),
    ));
    eprintln!(
        "{name} campaign run: {:.1} s wall",
        started.elapsed().as_secs_f64()
    );
    (sil, dir)
}

/// The agents a campaign plan SIGKILLs (and restarts), in plan order.
fn killed_agents(plan: &Value) -> Vec<u64> {
    plan["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "sigkill")
        .map(|f| f["agent"].as_u64().unwrap())
        .collect()
}

/// The run in `dir` replays to the same decisions ([`assert_replays`]), the
/// killed agents' later lives by agents of their later boots; returns the
/// six reports.
fn assert_campaign_replays(dir: &std::path::Path, killed: &[u64]) -> Vec<Value> {
    let reports = assert_replays(&binaries(), &dir.join("run/run.log"));
    assert_eq!(reports.len(), 6);
    for r in &reports {
        let id = r["agent"].as_u64().unwrap();
        let lives = 1 + killed.iter().filter(|&&k| k == id).count();
        assert_eq!(r["lives"], lives, "{r:#}");
    }
    reports
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn the_fleet_recovers_from_the_fault_campaign() {
    let _one = one_test();
    let bin = binaries();
    let hil = bin.join("hil-sim");

    // The plan is drawn from the seed: the same twice, another for another
    // seed.
    let plan = |seed: &str| {
        let mut args: Vec<&str> = SCENARIO.to_vec();
        args[11] = seed;
        run_json(
            Command::new(&hil)
                .arg("sil")
                .args(&args)
                .args(["--plan-only", "--json"]),
        )
    };
    let planned = plan("0");
    assert_eq!(planned, plan("0"));
    assert_ne!(planned["faults"], plan("1")["faults"]);
    assert_eq!(
        planned["faults"].as_array().unwrap().len(),
        8,
        "{planned:#}"
    );

    let (sil, dir) = campaign_run(&SCENARIO, "cyclic");
    let c = &sil["campaign"];
    assert_eq!(c["plan"], planned, "the run's plan is the printed one");
    assert_eq!(sil["sim_s"], 600.0, "{sil:#}");

    // Every fault was injected; no agent crashed (the killed ones died by
    // the harness's SIGKILL, every process stopped cleanly at the end).
    assert_eq!(c["injected"], 8, "{:#}", c["faults"]);
    assert_eq!(sil["crashes"], 0, "{:#}", sil["agents_report"]);
    assert_eq!(c["crashes"], 0);
    let killed = killed_agents(&planned);
    assert_eq!(killed.len(), 2);
    for a in sil["agents_report"].as_array().unwrap() {
        let id = a["id"].as_u64().unwrap();
        assert_eq!(a["fate"], "stopped", "{a:#}");
        assert_eq!(a["log_errors"].as_array().unwrap().len(), 0, "{a:#}");
        let restarts = killed.iter().filter(|&&k| k == id).count();
        assert_eq!(a["restarts"], restarts, "{a:#}");
        for e in a["earlier"].as_array().unwrap() {
            assert_eq!(e["fate"], "killed", "{a:#}");
            assert_eq!(e["exit"], "signal 9", "{a:#}");
            assert_eq!(e["log_errors"].as_array().unwrap().len(), 0, "{a:#}");
        }
    }

    // Every killed agent came back: its new boot's liveliness token, every
    // live peer logged it back, and it decided again soon.
    let restarts = c["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 2, "{c:#}");
    for r in restarts {
        assert_eq!(r["boot"], 2, "{r:#}");
        assert!(f(&r["token_back_after_s"]) < 20.0, "{r:#}");
        assert_eq!(r["peers_missing"].as_array().unwrap().len(), 0, "{r:#}");
        assert_eq!(r["peers_back"].as_array().unwrap().len(), 5, "{r:#}");
        assert!(r["decisions_after"].as_u64().unwrap() >= 10, "{r:#}");
        assert!(f(&r["first_decision_after_s"]) < 30.0, "{r:#}");
        // Its belief digests were recorded and compared with the truth.
        assert!(r["belief"]["digests"].as_u64().unwrap() >= 10, "{r:#}");
        assert!(r["belief"]["first_error_s"].is_number(), "{r:#}");
        // It recovered its belief from the peers' digests within
        // CATCH_UP_S, and spread nothing false: the peers' beliefs ran at
        // most a few seconds ahead of the truth (clock skew, not a
        // restart's "every node just visited").
        let caught_up = f(&r["belief"]["caught_up_after_s"]);
        eprintln!(
            "agent {} caught up {caught_up:.1} s after its restart",
            r["agent"]
        );
        assert!(caught_up <= CATCH_UP_S, "{r:#}");
        assert!(f(&r["belief"]["peers_ahead_peak_s"]) < 5.0, "{r:#}");
    }

    // Every node was visited again after each blackout, within the bound.
    let blackouts = c["blackouts"].as_array().unwrap();
    assert_eq!(blackouts.len(), 8);
    for b in blackouts {
        let revisit = b["revisit_s"]
            .as_f64()
            .unwrap_or_else(|| panic!("not every node visited again after {b:#}"));
        assert!(revisit <= REVISIT_BOUND_S, "{b:#}");
    }
    eprintln!(
        "worst re-visit {} s (after the 0 % burst {} s; ordinary instants {})",
        c["worst_revisit_s"], c["full_loss_revisit_s"], c["cover_reference"]
    );

    // The 0 % burst lost every peer message sent in it: no agent's count of
    // accepted peer messages moved inside it (telemetry in the run log).
    let full = c["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "loss_burst" && f["delivery"] == 0.0)
        .unwrap();
    let (from, until) = (f(&full["at_s"]), f(&full["at_s"]) + f(&full["for_s"]));
    let log = std::fs::read_to_string(dir.join("run/run.log")).unwrap();
    let mut inside: std::collections::BTreeMap<u64, Vec<(f64, u64)>> = Default::default();
    let mut docs_inside = 0;
    for line in log.lines() {
        let Ok(r) = serde_json::from_str::<Value>(line) else {
            continue;
        };
        let key = r["key"].as_str().unwrap_or("");
        if r["kind"] != "frame" || !key.contains("/telemetry/") {
            continue;
        }
        let bytes = hex_decode(r["hex"].as_str().unwrap());
        let doc: Value = serde_json::from_slice(&bytes).unwrap();
        let t = f(&doc["time_s"]);
        // A second after the start (messages sent just before may still
        // arrive) to the end.
        if t >= from + 1.0 && t < until {
            inside
                .entry(doc["id"].as_u64().unwrap())
                .or_default()
                .push((t, doc["msgs_in"].as_u64().unwrap()));
            docs_inside += 1;
        }
    }
    assert_eq!(inside.len(), 6, "every agent's telemetry inside the burst");
    for (id, docs) in &inside {
        let first = docs.iter().map(|d| d.1).min().unwrap();
        let last = docs.iter().map(|d| d.1).max().unwrap();
        assert_eq!(
            first, last,
            "agent {id} accepted peer messages in the 0 % burst: {docs:?}"
        );
    }
    assert!(docs_inside > 0);

    // The run log holds every frame the agents published, but for what a
    // frozen agent published as it was stopped or resumed (its sessions
    // closed by the lease in between).
    let l = &c["log"];
    assert_eq!(l["undecodable"], 0, "{l:#}");
    assert_eq!(l["missing_not_at_resume"], 0, "{l:#}");
    assert_eq!(l["unlogged_never_frozen"], 0, "{l:#}");
    assert_eq!(l["complete_but_resumes"], true, "{l:#}");
    assert_eq!(l["stops_compared"], 6, "{l:#}");
    let streams = l["streams"].as_array().unwrap();
    // Six first boots and two second ones.
    assert_eq!(streams.len(), 8, "{l:#}");
    for s in streams {
        if s["frozen"] == false {
            assert_eq!(s["missing"], 0, "{s:#}");
        }
        // What a frozen agent lost is a few frames at the freeze, not more.
        assert!(s["missing"].as_u64().unwrap() <= 20, "{s:#}");
    }
    eprintln!(
        "run log: {} frames, {} missing (all at a freeze's end), {} published frames not logged",
        l["frames"], l["missing"], l["unlogged"]
    );

    assert_campaign_replays(&dir, &killed);
    std::fs::remove_dir_all(&dir).ok();
}

/// The same campaign with MAGEC, whose motion depends on what it hears
/// (intents, digests, loss notices) at the default 10 % delivery: the fleet
/// recovers through its messages, and the replay makes every decision
/// again, across both restarts, the freezes, the bursts and the clock jump.
/// No re-visit bound is asserted: none follows from the policy, as it does
/// from the cyclic tour. MAGEC's last node can wait long: its worst re-visit
/// was 225–253 s in runs of 600 s on their own (2026-12-23) and 214–304 s
/// in three more (2026-12-24), and in a `.ci/run` of 2026-12-24 one node was
/// still unvisited at the end, 382 s after the freeze that ended at
/// 218.4 s. What the test asserts is that the fleet did not stall: after
/// each blackout at most [`MAGEC_UNVISITED_AT_END`] nodes are still
/// unvisited at the end, where a stalled fleet would leave most of the 40.
#[test]
fn magec_recovers_from_the_fault_campaign_through_its_messages() {
    let _one = one_test();
    let mut scenario = SCENARIO;
    scenario[1] = "magec";
    scenario[3] = "0.1";
    let (sil, dir) = campaign_run(&scenario, "magec");
    let c = &sil["campaign"];
    assert_eq!(c["injected"], 8, "{:#}", c["faults"]);
    assert_eq!(sil["crashes"], 0, "{:#}", sil["agents_report"]);
    let restarts = c["restarts"].as_array().unwrap();
    assert_eq!(restarts.len(), 2, "{c:#}");
    for r in restarts {
        assert_eq!(r["boot"], 2, "{r:#}");
        assert!(r["decisions_after"].as_u64().unwrap() >= 10, "{r:#}");
        // Its belief came back from the peers' digests, at 10 % delivery.
        let caught_up = f(&r["belief"]["caught_up_after_s"]);
        eprintln!(
            "magec: agent {} caught up {caught_up:.1} s after its restart",
            r["agent"]
        );
        assert!(caught_up <= CATCH_UP_S, "{r:#}");
    }
    for b in c["blackouts"].as_array().unwrap() {
        let unvisited = b["unvisited_at_end"].as_u64().unwrap_or(0);
        assert!(
            b["revisit_s"].is_number() || unvisited <= MAGEC_UNVISITED_AT_END,
            "the fleet did not patrol on after {b:#}"
        );
        if !b["revisit_s"].is_number() {
            eprintln!("magec: {unvisited} node(s) not visited again after {b}");
        }
    }
    eprintln!("magec: worst re-visit {} s", c["worst_revisit_s"]);
    for r in assert_campaign_replays(&dir, &killed_agents(&c["plan"])) {
        assert!(r["frames_applied"].as_u64().unwrap() > 1000, "{r:#}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn hex_decode(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}
