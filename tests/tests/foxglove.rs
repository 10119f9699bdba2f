//! The fleet view end to end, checked by readers that are not this
//! project's: the MCAP project's Python reader (`mcap`) on the recordings of
//! a SIL run and of a fast-world run, and a Foxglove WebSocket client
//! written against the protocol (Python `websockets` + `protobuf`, decoding
//! with the schema the server advertises) on a live `hil-sim monitor`.
//! The Python environment is installed by `scripts/python-env.sh` (pinned
//! versions; pip's registry only).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tests::{binaries, output_json, run_json, sil_command, sil_command_at};

/// Cumberland, four robots patrolling a cyclic tour, one lost at 30 s.
const SCENARIO: [&str; 12] = [
    "--strategy",
    "cyclic",
    "--agents",
    "4",
    "--duration",
    "60",
    "--attrition",
    "30",
    "--seed",
    "0",
    "--map",
    "cumberland",
];
const NODES: usize = 40;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// The test environment's python (installed on first use).
/// The Python of the independent readers, its environment set up once per
/// test binary: on a fresh machine that installs packages (seconds to a
/// minute), which a test must not spend while a paced fleet runs.
fn python() -> PathBuf {
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let out = Command::new(repo().join("scripts/python-env.sh"))
                .output()
                .expect("run scripts/python-env.sh");
            assert!(
                out.status.success(),
                "scripts/python-env.sh failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let stdout = String::from_utf8_lossy(&out.stdout);
            PathBuf::from(stdout.lines().last().expect("the python path").trim())
        })
        .clone()
}

fn read_mcap(path: &Path) -> Value {
    run_json(
        Command::new(python())
            .arg(repo().join("tests/python/read_mcap.py"))
            .arg(path),
    )
}

fn channels(summary: &Value) -> BTreeMap<String, Value> {
    summary["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["topic"].as_str().unwrap().to_string(), c.clone()))
        .collect()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("magec-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn a_sil_recording_reads_in_the_mcap_package_replays_and_draws() {
    let bin = binaries();
    let dir = scratch("mcap-sil");
    let port = 24_000 + (std::process::id() % 8_000) as u16;
    let run = dir.join("run");
    let sil = run_json(&mut sil_command(&SCENARIO, port, &run));
    assert_eq!(sil["agents_lost"], 1, "{sil:#}");
    assert_eq!(sil["view_refused_frames"], 0, "{sil:#}");
    let mcap = run.join("run.mcap");
    let s = read_mcap(&mcap);
    let ch = channels(&s);

    // The decoded channels, with their schemas.
    for (topic, encoding, schema, schema_encoding) in [
        ("/scene", "protobuf", "foxglove.SceneUpdate", "protobuf"),
        ("/events", "protobuf", "foxglove.Log", "protobuf"),
        ("/idleness", "json", "magec.Idleness", "jsonschema"),
        ("/robots", "json", "magec.Robots", "jsonschema"),
        (
            "/harness/events",
            "json",
            "magec.HarnessEvent",
            "jsonschema",
        ),
        ("/harness/clock", "json", "magec.HarnessClock", "jsonschema"),
    ] {
        let c = &ch[topic];
        assert_eq!(c["message_encoding"], encoding, "{c}");
        assert_eq!(c["schema_name"], schema, "{c}");
        assert_eq!(c["schema_encoding"], schema_encoding, "{c}");
    }
    for i in 0..4 {
        assert_eq!(ch[&format!("/telemetry/{i}")]["message_encoding"], "json");
    }
    // The summary's statistics agree with a full read, chunks are zstd.
    for c in ch.values() {
        assert_eq!(c["count"], c["counted"], "{c}");
    }
    assert_eq!(s["compression"], serde_json::json!(["zstd"]), "{s}");
    // The view at the pose rate (10 Hz of 60 s, and t = 0), the harness
    // clock at every 0.1 s step.
    for topic in ["/scene", "/idleness", "/robots", "/harness/clock"] {
        assert_eq!(ch[topic]["count"], 601, "{topic}");
    }
    assert_eq!(s["last_idleness"]["nodes"].as_array().unwrap().len(), NODES);
    assert!(s["last_idleness"]["time_s"].as_f64().unwrap() >= 59.9);
    // A robot lost, told on /events.
    assert!(ch["/events"]["count"].as_u64().unwrap() >= 1);

    // Every frame of the JSON-lines log, key by key, in the recording, and
    // the same span of time.
    let log = std::fs::read_to_string(run.join("run.log")).unwrap();
    let mut per_key: BTreeMap<String, u64> = BTreeMap::new();
    let (mut first, mut last) = (u64::MAX, 0);
    for line in log.lines().skip(1) {
        let r: Value = serde_json::from_str(line).unwrap();
        let t = r["wall_ns"].as_u64().unwrap();
        first = first.min(t);
        last = last.max(t);
        if r["kind"] == "frame" {
            *per_key
                .entry(r["key"].as_str().unwrap().to_string())
                .or_default() += 1;
        }
    }
    assert!(per_key.len() > 20, "{per_key:?}");
    for (key, n) in &per_key {
        let c = ch
            .get(key)
            .unwrap_or_else(|| panic!("{key} not in the recording"));
        assert_eq!(c["message_encoding"], "magec-frame");
        assert_eq!(c["count"].as_u64(), Some(*n), "{key}");
    }
    let (start, end) = (
        s["start_ns"].as_u64().unwrap(),
        s["end_ns"].as_u64().unwrap(),
    );
    assert_eq!(
        start, first,
        "the recording starts with the log's first record"
    );
    assert!(
        end >= last && end - last < 2_000_000_000,
        "end {end}, log's last {last}"
    );

    // The metadata: the run's header (key redacted), the map, versions.
    let header: Value =
        serde_json::from_str(s["metadata"]["magec.run"]["header"].as_str().unwrap()).unwrap();
    assert_eq!(header["agents"].as_array().unwrap().len(), 4);
    for a in header["agents"].as_array().unwrap() {
        assert!(
            !a["fleet_key"]
                .as_str()
                .unwrap()
                .chars()
                .all(|c| c.is_ascii_hexdigit()),
            "{a}"
        );
    }
    assert!(
        s["metadata"]["magec.map"]["graph"]
            .as_str()
            .unwrap()
            .starts_with("40\n")
    );
    assert!(s["metadata"]["magec.versions"]["hil_sim"].is_string());

    // `hil-sim replay` reads the recording as it reads the log.
    let replay = |p: &Path| {
        run_json(
            Command::new(bin.join("hil-sim"))
                .arg("replay")
                .arg(p)
                .arg("--json"),
        )
    };
    let (from_mcap, from_log) = (replay(&mcap), replay(&run.join("run.log")));
    assert_eq!(from_mcap, from_log);
    assert!(!from_mcap.as_array().unwrap().is_empty());

    // A truncated recording: an error naming the file and the offset.
    let bytes = std::fs::read(&mcap).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = Command::new(bin.join("hil-sim"))
        .arg("replay")
        .arg(&cut)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "{}: not a readable MCAP recording at byte offset",
            cut.display()
        )),
        "{err}"
    );

    // The snapshot: a PNG of the asked size.
    let png = dir.join("snap.png");
    let out = Command::new(bin.join("hil-sim"))
        .args(["snapshot", "--at", "45", "--size", "800x600", "--mcap"])
        .arg(&mcap)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let img = std::fs::read(&png).unwrap();
    assert_eq!(&img[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        (
            u32::from_be_bytes(img[16..20].try_into().unwrap()),
            u32::from_be_bytes(img[20..24].try_into().unwrap())
        ),
        (800, 600)
    );
    let out = Command::new(bin.join("hil-sim"))
        .args(["snapshot", "--at", "500", "--mcap"])
        .arg(&mcap)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("nothing recorded at 500 s"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_fast_world_recording_has_the_view_and_changes_nothing() {
    let bin = binaries();
    let dir = scratch("mcap-fast");
    let mcap = dir.join("fast.mcap");
    let plain = run_json(
        Command::new(bin.join("hil-sim"))
            .arg("run")
            .args(SCENARIO)
            .arg("--json"),
    );
    let recorded = run_json(
        Command::new(bin.join("hil-sim"))
            .arg("run")
            .args(SCENARIO)
            .arg("--json")
            .arg("--record")
            .arg(&mcap),
    );
    // Watching the world in 0.1 s steps leaves its figures as they were
    // (up to the rounding of the idleness integral over more pieces).
    for k in ["avg_idleness_s", "worst_idleness_s", "final_avg_idleness_s"] {
        let (a, b) = (plain[k].as_f64().unwrap(), recorded[k].as_f64().unwrap());
        assert!((a - b).abs() <= 1e-9 * a.abs().max(1.0), "{k}: {a} vs {b}");
    }
    assert_eq!(plain["visits"], recorded["visits"]);
    let s = read_mcap(&mcap);
    let ch = channels(&s);
    for topic in ["/scene", "/idleness", "/robots"] {
        assert_eq!(ch[topic]["count"], 601, "{topic}");
    }
    assert!(ch.keys().all(|t| !t.starts_with("magec/")), "{ch:?}");
    assert_eq!(ch["/events"]["count"], 1, "one robot lost");
    assert_eq!(s["start_ns"], 0);
    assert_eq!(s["end_ns"], 60_000_000_000u64);
    std::fs::remove_dir_all(&dir).ok();
}

/// A child process killed when dropped (a failing test leaves none behind).
struct Child(Option<std::process::Child>);

impl Child {
    fn spawn(cmd: &mut Command) -> Child {
        Child(Some(
            cmd.stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        ))
    }

    fn id(&self) -> u32 {
        self.0.as_ref().map_or(0, std::process::Child::id)
    }

    /// Waits for it to end on its own.
    fn output(mut self) -> std::process::Output {
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn a_foxglove_client_sees_the_live_fleet_and_a_robot_lost() {
    let bin = binaries();
    // Before the fleet starts: the watcher must connect within seconds of
    // the run's start to see robot 0 go.
    let python = python();
    let dir = scratch("monitor");
    let port = 32_000 + (std::process::id() % 8_000) as u16;
    let ws_port = port - 100;
    let run = dir.join("run");
    // Two minutes of fleet time at 10×: robot 0 lost at 60 s, 6 s in.
    let scenario = [
        "--strategy",
        "cyclic",
        "--agents",
        "4",
        "--duration",
        "120",
        "--attrition",
        "60",
        "--seed",
        "1",
        "--map",
        "cumberland",
    ];
    let sil = Child::spawn(&mut sil_command_at(10.0, &scenario, port, &run));
    let config = run.join("agent-0.json");
    let deadline = Instant::now() + Duration::from_secs(60);
    while !config.is_file() {
        assert!(Instant::now() < deadline, "no agent configuration");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(100));
    let monitor = Child::spawn(
        Command::new(bin.join("hil-sim"))
            .args([
                "monitor",
                "--duration-s",
                "40",
                "--address",
                &format!("127.0.0.1:{ws_port}"),
                "--config",
            ])
            .arg(&config)
            .arg("--record")
            .arg(dir.join("monitor.mcap")),
    );
    let watched = Command::new(&python)
        .arg(repo().join("tests/python/watch_fleet.py"))
        .arg(format!("ws://127.0.0.1:{ws_port}"))
        .arg(NODES.to_string())
        .arg("4")
        .arg("35")
        .output()
        .unwrap();
    let seen: Value = serde_json::from_slice(&watched.stdout).unwrap_or(Value::Null);
    assert!(
        watched.status.success(),
        "{seen:#}\n{}",
        String::from_utf8_lossy(&watched.stderr)
    );
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    let full = &seen["full_scene"];
    assert_eq!(full["spheres"], NODES as u64, "{seen:#}");
    assert_eq!(full["texts"], NODES as u64);
    assert_eq!(full["robots"], serde_json::json!([0, 1, 2, 3]));
    assert_eq!(full["frame_id"], "map");
    assert!(full["edges"].as_u64().unwrap() >= NODES as u64 - 1);
    assert!(full["legend"].as_str().unwrap().starts_with("idleness"));
    assert!(
        seen["lost_event"]
            .as_str()
            .unwrap()
            .contains("agent 0 lost"),
        "{seen:#}"
    );
    assert_eq!(seen["channels"]["/scene"], "foxglove.SceneUpdate");
    assert!(
        seen["channels"]
            .as_object()
            .unwrap()
            .keys()
            .all(|t| !t.starts_with("magec/")),
        "raw frames stay out of the live view"
    );

    let sil = output_json(sil.output(), "hil-sim sil");
    assert_eq!(sil["agents_lost"], 1);
    // SIGTERM: the monitor stops cleanly and prints what it saw.
    sigterm(monitor.id());
    let report = output_json(monitor.output(), "hil-sim monitor");
    assert!(report["frames"].as_u64().unwrap() > 100, "{report}");
    assert_eq!(report["refused_frames"], 0, "{report}");
    // What it served, recorded: one scene per publication, the raw frames,
    // the robot lost.
    let s = read_mcap(&dir.join("monitor.mcap"));
    let ch = channels(&s);
    assert_eq!(ch["/scene"]["count"], report["publications"], "{s}");
    assert_eq!(ch["/idleness"]["count"], report["publications"]);
    assert!(ch.keys().any(|t| t.starts_with("magec/")), "{ch:?}");
    assert!(ch["/events"]["count"].as_u64().unwrap() >= 1);
    assert_eq!(s["metadata"]["magec.run"]["harness"], "hil-sim monitor");
    std::fs::remove_dir_all(&dir).ok();
}

fn sigterm(pid: u32) {
    let status = Command::new("kill")
        .arg("-TERM")
        .arg(pid.to_string())
        .status()
        .unwrap();
    assert!(status.success());
}
