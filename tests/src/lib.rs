//! End-to-end tests live in `tests/tests/`; this library holds what several
//! of them share (where the built binaries are, running them). It holds no
//! test itself and is never a dependency of the product crates.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The directory holding this build's binaries (`target/<profile>`).
/// `cargo test --workspace` (the project's test command) builds
/// `firmware-agent` and `hil-sim` there before running the tests; a test run
/// of this crate alone builds them only if they are missing, so after
/// editing the agent or the harness run it through the workspace (a nested
/// `cargo build` here would resolve features differently and rebuild
/// everything).
pub fn binaries() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("test executable in target/<profile>/deps")
        .to_path_buf();
    if !dir.join("firmware-agent").is_file() || !dir.join("hil-sim").is_file() {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut build = Command::new(cargo);
        build.args(["build", "--workspace", "--bins"]);
        if dir.file_name().is_some_and(|p| p == "release") {
            build.arg("--release");
        }
        let status = build.status().expect("run cargo build");
        assert!(status.success(), "building the binaries failed");
    }
    dir
}

/// The JSON a command printed on stdout, from its finished `out`; panics
/// with both streams if it failed or printed none. `what` names it.
pub fn output_json(out: Output, what: &str) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{what} failed: {}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("{what} printed no JSON ({e}): {stdout}"))
}

/// Runs `cmd` to the end and returns the JSON it printed ([`output_json`]).
pub fn run_json(cmd: &mut Command) -> serde_json::Value {
    let out = cmd.output().expect("start the command");
    output_json(out, &format!("{cmd:?}"))
}

/// Replays the recorded SIL run `log` (`hil-sim replay --json`, every
/// agent) and asserts that every agent with a recorded decision made each
/// of them again, up to the first decision that may rest on a frame the
/// log lacks (`first_unverifiable`: a frozen peer's frames at its resume);
/// returns the reports, one per such agent.
pub fn assert_replays(bin: &Path, log: &Path) -> Vec<serde_json::Value> {
    let replay = run_json(
        Command::new(bin.join("hil-sim"))
            .arg("replay")
            .arg(log)
            .arg("--json"),
    );
    let reports = replay.as_array().expect("a list of reports").clone();
    for r in &reports {
        assert!(r["decisions"].as_u64().unwrap() > 0, "{r:#}");
        if r["matched"] != r["decisions"] {
            let (mismatch, unverifiable) = (
                r["first_mismatch"]["index"].as_u64(),
                r["first_unverifiable"].as_u64(),
            );
            assert!(
                unverifiable.is_some_and(|u| mismatch.is_some_and(|m| m >= u)),
                "a decision the log holds every input of differs: {r:#}"
            );
            eprintln!(
                "replay: agent {} differs after a frame the log lacks: {r}",
                r["agent"]
            );
        }
    }
    reports
}

/// `hil-sim sil` with `scenario` at 20×, the workspace's own agent binary,
/// harness and agents on the ports from `base_port` on, its run log in
/// `run_dir`, printing JSON; callers add their own flags.
pub fn sil_command(scenario: &[&str], base_port: u16, run_dir: &Path) -> Command {
    sil_command_at(20.0, scenario, base_port, run_dir)
}

/// [`sil_command`] at `speedup`.
pub fn sil_command_at(speedup: f64, scenario: &[&str], base_port: u16, run_dir: &Path) -> Command {
    let bin = binaries();
    let mut cmd = Command::new(bin.join("hil-sim"));
    cmd.arg("sil")
        .args(scenario)
        .args([
            "--speedup",
            &speedup.to_string(),
            "--base-port",
            &base_port.to_string(),
            "--json",
        ])
        .arg("--agent-bin")
        .arg(bin.join("firmware-agent"))
        .arg("--run-dir")
        .arg(run_dir);
    cmd
}
