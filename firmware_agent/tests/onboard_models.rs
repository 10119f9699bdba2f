//! The onboard build given a bad model file: a clear error and exit code 1,
//! never an abort.
//!
//! The robot's binary is built with `[profile.onboard]`, whose `panic =
//! "abort"` means no `catch_unwind` guard can save the agent from a panic
//! inside tract: every ONNX file the fuzzer found to make tract panic
//! (`fuzz/regressions/model_load/`) must be refused by the graph check
//! (`policy/check.rs`) before tract sees it. This test runs *that* binary,
//! not the test profile's, on each of those files, and on the fuzzer's two
//! valid seeds as the control (they must load and the agent start).
//!
//! It needs the binary, so it is ignored unless asked for:
//!
//! ```sh
//! # native
//! cargo build --profile onboard -p firmware_agent --bin firmware-agent
//! MAGEC_ONBOARD_BIN=target/onboard/firmware-agent \
//!     cargo test -p firmware_agent --test onboard_models -- --ignored
//! # the aarch64 binary under qemu-user: scripts/cross.sh aarch64-unknown-linux-gnu test
//! ```
//!
//! `MAGEC_ONBOARD_RUNNER` (optional) is a command line put in front of the
//! binary, e.g. `qemu-aarch64-static -L /`.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Longest a start may take (under qemu, the onboard binary opens its Zenoh
/// session in a few seconds).
const START_LIMIT: Duration = Duration::from_secs(120);

fn fuzz_dir(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../fuzz")
        .join(kind)
        .join("model_load");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no .onnx files in {}", dir.display());
    files
}

/// The onboard binary, with its runner in front when one is set.
fn onboard_command() -> Command {
    let bin = std::env::var_os("MAGEC_ONBOARD_BIN").expect(
        "MAGEC_ONBOARD_BIN must name a firmware-agent built with --profile onboard \
         (see this file's doc)",
    );
    assert!(
        Path::new(&bin).is_file(),
        "MAGEC_ONBOARD_BIN={}: no such file (build it first)",
        Path::new(&bin).display()
    );
    let runner = std::env::var("MAGEC_ONBOARD_RUNNER").unwrap_or_default();
    let mut words = runner.split_whitespace();
    let mut command = match words.next() {
        Some(program) => {
            let mut c = Command::new(program);
            c.args(words).arg(&bin);
            c
        }
        None => Command::new(&bin),
    };
    command
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    command
}

/// Starts the agent on `model`: a two-robot fleet on Cumberland, listening
/// on a free loopback port, JSON logs on stderr.
fn spawn_agent(model: &Path, dir: &Path) -> Child {
    let config = dir.join("agent.json");
    let doc = serde_json::json!({
        "fleet": 1, "agent": 0, "fleet_size": 2,
        "fleet_key": "00".repeat(32),
        "boot_file": dir.join("boot"),
        "map": "cumberland", "strategy": "magec",
        "model": model,
        "link": { "listen": ["tcp/127.0.0.1:0"], "connect": [], "lease_ms": 1000 },
    });
    std::fs::write(&config, doc.to_string()).expect("the config is written");
    onboard_command()
        .arg("--config")
        .arg(&config)
        .args(["--log-format", "json"])
        .spawn()
        .expect("the onboard binary starts")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "magec-onboard-models-{}-{name}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    dir
}

/// Starts the agent on every model file of `fuzz/<kind>/model_load/` in
/// turn and hands each run to `check` with the file's name.
fn for_each_model(kind: &str, check: impl Fn(&str, &mut Child)) {
    for file in fuzz_dir(kind) {
        let name = file.file_name().expect("a file name").to_string_lossy();
        let dir = scratch(&name);
        let mut child = spawn_agent(&file, &dir);
        check(&name, &mut child);
        let _ = child.kill();
        let _ = child.wait();
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
#[ignore = "needs MAGEC_ONBOARD_BIN, a firmware-agent built with --profile onboard (see the file's doc)"]
fn every_regression_file_is_refused_with_a_clear_error() {
    for_each_model("regressions", |name, child| {
        let mut stderr = String::new();
        child
            .stderr
            .take()
            .expect("stderr is piped")
            .read_to_string(&mut stderr)
            .expect("stderr reads");
        let status = child.wait().expect("the agent is waited for");
        assert_eq!(
            status.signal(),
            None,
            "{name}: the onboard agent died of signal {:?} (6 is SIGABRT: a panic)\n{stderr}",
            status.signal()
        );
        assert_eq!(status.code(), Some(1), "{name}: exit status\n{stderr}");
        let last = stderr.lines().last().unwrap_or_default();
        assert!(
            last.starts_with("firmware-agent: config field `model`: ")
                && last.contains(name)
                && last.contains("not a usable actor graph: "),
            "{name}: the last line names the field, the file and why it is refused:\n{stderr}"
        );
        println!("{name}: {last}");
    });
}

#[test]
#[ignore = "needs MAGEC_ONBOARD_BIN, a firmware-agent built with --profile onboard (see the file's doc)"]
fn the_valid_seeds_load_and_the_agent_starts() {
    for_each_model("seeds", |name, child| {
        let lines = BufReader::new(child.stderr.take().expect("stderr is piped")).lines();
        let started = Instant::now();
        let mut seen = Vec::new();
        let mut up = false;
        for line in lines {
            let line = line.expect("stderr reads");
            up = line.contains(r#""event":"started""#);
            seen.push(line);
            if up || started.elapsed() > START_LIMIT {
                break;
            }
        }
        // Stopped before the verdict, so a failure leaves no agent running.
        let _ = child.kill();
        assert!(up, "{name}: the agent did not start:\n{}", seen.join("\n"));
        println!("{name}: started");
    });
}
