//! The agent processes of a SIL run: spawn, freeze, kill, stop, and what
//! they said in their logs.
//!
//! Faults are signals, as on a robot: SIGKILL is a robot that dies without
//! a goodbye (its TCP sockets close, so peers see its liveliness token go at
//! once); SIGSTOP is one that hangs or drives out of radio range with its
//! sockets open (peers notice only when its lease runs out); SIGTERM is an
//! orderly shutdown.
//!
//! It owns the processes and the reading of their logs; it must not decide when
//! a fault happens (`inject` does) nor write an agent's configuration (`spawn`
//! does, before the first start).

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use proto::AgentId;
use serde::Serialize;

use crate::procstat::{self, ProcStats};

/// What became of an agent process.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fate {
    Running,
    /// Killed by the harness (attrition).
    Killed,
    /// Stopped by the harness with SIGTERM and exited with status 0.
    Stopped,
    /// Exited on its own, or failed to stop cleanly: a crash.
    Crashed,
}

/// One agent process.
pub struct AgentProcess {
    pub id: AgentId,
    child: Child,
    pub log_path: PathBuf,
    /// When it was started, UNIX nanoseconds.
    pub spawned_unix_ns: u64,
    pub fate: Fate,
    pub frozen: bool,
    /// Resource figures, read just before the process ended.
    pub stats: Option<ProcStats>,
    pub exit: Option<String>,
}

/// Starts `bin --config CONFIG --log-format json`, its stderr to `log_path`.
pub fn spawn(
    bin: &Path,
    id: AgentId,
    config: &Path,
    log_path: &Path,
) -> std::io::Result<AgentProcess> {
    let log = std::fs::File::create(log_path)?;
    let child = Command::new(bin)
        .arg("--config")
        .arg(config)
        .arg("--log-format")
        .arg("json")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()?;
    Ok(AgentProcess {
        id,
        child,
        log_path: log_path.to_path_buf(),
        spawned_unix_ns: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64),
        fate: Fate::Running,
        frozen: false,
        stats: None,
        exit: None,
    })
}

impl AgentProcess {
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn signal(&self, sig: libc::c_int) -> std::io::Result<()> {
        let pid = libc::pid_t::try_from(self.pid()).map_err(std::io::Error::other)?;
        // SAFETY: kill(2) with a pid this process spawned and still owns
        // (not yet reaped, so the pid cannot have been reused).
        if unsafe { libc::kill(pid, sig) } == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    fn read_stats(&mut self) {
        if let Ok(s) = procstat::read(self.pid()) {
            self.stats = Some(s);
        }
    }

    /// Whether it exited on its own (a crash); notes it if so.
    pub fn check_alive(&mut self) -> bool {
        if self.fate != Fate::Running {
            return false;
        }
        match self.child.try_wait() {
            Ok(None) => true,
            Ok(Some(status)) => {
                self.fate = Fate::Crashed;
                self.exit = Some(describe(status));
                false
            }
            Err(e) => {
                self.fate = Fate::Crashed;
                self.exit = Some(format!("cannot wait: {e}"));
                false
            }
        }
    }

    /// SIGKILL: attrition without a goodbye. A process found to have
    /// exited before the signal (or to end any other way than by it) is a
    /// crash, not a kill.
    pub fn kill(&mut self) -> std::io::Result<()> {
        use std::os::unix::process::ExitStatusExt;
        if !self.check_alive() {
            return Ok(());
        }
        self.read_stats();
        self.signal(libc::SIGKILL)?;
        let status = self.child.wait()?;
        self.fate = if status.signal() == Some(libc::SIGKILL) {
            Fate::Killed
        } else {
            Fate::Crashed
        };
        self.frozen = false;
        self.exit = Some(describe(status));
        Ok(())
    }

    /// SIGSTOP: frozen, sockets open.
    pub fn freeze(&mut self) -> std::io::Result<()> {
        self.signal(libc::SIGSTOP)?;
        self.frozen = true;
        Ok(())
    }

    /// SIGCONT after a freeze.
    pub fn thaw(&mut self) -> std::io::Result<()> {
        self.signal(libc::SIGCONT)?;
        self.frozen = false;
        Ok(())
    }

    /// Current resource figures while it runs.
    pub fn sample_stats(&mut self) {
        if self.fate == Fate::Running {
            self.read_stats();
        }
    }

    /// SIGTERM, then waits up to `grace` for a clean exit (status 0); a
    /// process that does not stop in time is killed and counted as crashed.
    pub fn stop(&mut self, grace: Duration) {
        if self.fate != Fate::Running {
            return;
        }
        self.read_stats();
        if self.frozen {
            let _ = self.thaw();
        }
        if self.signal(libc::SIGTERM).is_err() {
            self.check_alive();
            return;
        }
        let deadline = Instant::now() + grace;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => {
                    self.fate = if status.success() {
                        Fate::Stopped
                    } else {
                        Fate::Crashed
                    };
                    self.exit = Some(describe(status));
                    return;
                }
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                _ => {
                    let _ = self.signal(libc::SIGKILL);
                    let _ = self.child.wait();
                    self.fate = Fate::Crashed;
                    self.exit = Some(format!("did not stop within {grace:?} of SIGTERM"));
                    return;
                }
            }
        }
    }
}

impl Drop for AgentProcess {
    /// Never leaves an agent behind, whatever happened to the harness.
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.signal(libc::SIGKILL);
            let _ = self.child.wait();
        }
    }
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(sig)) => format!("signal {sig}"),
        _ => "unknown".into(),
    }
}

/// A peer's liveliness change, as one agent logged it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LivenessEvent {
    /// The agent that noticed.
    pub observer: AgentId,
    pub peer: AgentId,
    /// `true`: lost; `false`: back.
    pub lost: bool,
    /// A loss the agent's belief and strategy were told of (false: its
    /// injected receive-side loss dropped the notice; always true for
    /// "back").
    pub told: bool,
    pub fleet_time_s: f64,
    pub wall_unix_s: f64,
}

/// What an agent's JSON log says: its liveliness events, and whether it
/// logged an error.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AgentLog {
    pub liveness: Vec<LivenessEvent>,
    pub errors: Vec<String>,
    /// Errors Zenoh logged about its own transports (a session closed by
    /// the lease while the process was frozen, a connection refused while a
    /// peer restarted): kept apart from the agent's own errors.
    pub transport_errors: Vec<String>,
    pub started: bool,
    pub stopped_cleanly: bool,
    /// Its counters as the `stopping` line gives them (a clean stop only).
    pub final_counters: Option<FinalCounters>,
    /// The robot-interface fault conditions it logged (`robot_fault`
    /// lines), each name once, in order of first appearance.
    pub robot_faults: Vec<String>,
}

/// An agent's counters at a clean stop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FinalCounters {
    pub decisions: u64,
    pub msgs_in: u64,
    /// Frames it queued for publication: every proto frame (one sequence
    /// number each) and every telemetry document.
    pub msgs_out: u64,
    pub msgs_dropped: u64,
    pub publish_errors: u64,
}

/// Reads the log of agent `observer` (lines that are not JSON are counted
/// as errors: an agent only writes JSON with `--log-format json`).
pub fn read_agent_log(path: &Path, observer: AgentId) -> std::io::Result<AgentLog> {
    let file = std::fs::File::open(path)?;
    let mut log = AgentLog::default();
    for line in std::io::BufReader::new(file).lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line) else {
            log.errors.push(line);
            continue;
        };
        let level = v["level"].as_str().unwrap_or("");
        match v["event"].as_str() {
            Some(e @ ("peer_lost" | "peer_back")) => {
                let (Some(peer), Some(fleet_time_s), Some(wall_unix_s)) = (
                    v["peer"].as_u64(),
                    v["fleet_time_s"].as_f64(),
                    v["wall_unix_s"].as_f64(),
                ) else {
                    log.errors.push(line);
                    continue;
                };
                log.liveness.push(LivenessEvent {
                    observer,
                    peer: peer as AgentId,
                    lost: e == "peer_lost",
                    told: v["told"].as_bool().unwrap_or(true),
                    fleet_time_s,
                    wall_unix_s,
                });
            }
            Some("started") => log.started = true,
            Some("robot_fault") => {
                if let Some(c) = v["condition"].as_str()
                    && !log.robot_faults.iter().any(|f| f == c)
                {
                    log.robot_faults.push(c.to_owned());
                }
            }
            Some("stopping") => {
                log.stopped_cleanly = true;
                let n = |k: &str| v[k].as_u64();
                if let (Some(decisions), Some(msgs_in), Some(msgs_out), Some(msgs_dropped)) = (
                    n("decisions"),
                    n("msgs_in"),
                    n("msgs_out"),
                    n("msgs_dropped"),
                ) {
                    log.final_counters = Some(FinalCounters {
                        decisions,
                        msgs_in,
                        msgs_out,
                        msgs_dropped,
                        publish_errors: n("publish_errors").unwrap_or(0),
                    });
                }
            }
            _ if level == "ERROR"
                && v["target"].as_str().is_some_and(|t| t.starts_with("zenoh")) =>
            {
                log.transport_errors.push(line)
            }
            _ if level == "ERROR" => log.errors.push(line),
            _ => {}
        }
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agent_logs_are_read() {
        let dir = std::env::temp_dir().join(format!("magec-fleet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("agent-1.log");
        std::fs::write(
            &path,
            concat!(
                r#"{"timestamp":"x","level":"INFO","event":"started","agent":1}"#,
                "\n",
                r#"{"level":"WARN","event":"peer_lost","peer":0,"fleet_time_s":150.2,"wall_unix_s":1000.5}"#,
                "\n",
                r#"{"level":"INFO","event":"peer_back","peer":0,"fleet_time_s":160.0,"wall_unix_s":1001.0}"#,
                "\n",
                "thread 'main' panicked at src/main.rs\n",
                r#"{"level":"ERROR","message":"Transport with peer 57a1 is closed","target":"zenoh_transport::unicast"}"#,
                "\n",
                r#"{"level":"INFO","event":"stopping","decisions":7,"msgs_in":3,"msgs_out":40,"msgs_dropped":9,"publish_errors":0}"#,
                "\n"
            ),
        )
        .unwrap();
        let log = read_agent_log(&path, 1).unwrap();
        assert!(log.started && log.stopped_cleanly);
        assert_eq!(log.liveness.len(), 2);
        assert!(log.liveness[0].lost && !log.liveness[1].lost);
        assert_eq!(log.liveness[0].peer, 0);
        assert_eq!(log.errors.len(), 1);
        assert_eq!(log.transport_errors.len(), 1);
        let c = log.final_counters.unwrap();
        assert_eq!((c.decisions, c.msgs_out, c.msgs_dropped), (7, 40, 9));
        std::fs::remove_dir_all(&dir).ok();
    }
}
