//! The run log of a software-in-the-loop run: one JSON object per line,
//! and reading the same run back from its MCAP recording (`run.mcap`,
//! written through [`crate::view`]).
//!
//! The first line is the header (the scenario and every agent's
//! configuration, so a replay can rebuild any agent); then one line per frame
//! seen on the fleet's keys (every peer message, pose, sensing, goal, clock
//! tick and telemetry document, as raw bytes in hex) and one per harness
//! event (spawn, kill, freeze). JSON lines rather than a binary format: a
//! person can read them with `jq`, a truncated last line (a killed harness)
//! loses only itself, and the reader names the line of any fault.
//!
//! It keeps frames as raw bytes and must not verify or interpret them (`replay`
//! re-runs the agents on them); writing `run.mcap` is the view's (`sinks`),
//! reading it `recording`'s.

use std::io::{BufRead, BufWriter, Write};
use std::path::Path;
use std::sync::mpsc;
use std::thread::JoinHandle;

use firmware_agent::config::AgentConfig;

use crate::view::channels::{
    FRAME_ENCODING, HARNESS_CLOCK_TOPIC, HARNESS_EVENTS_TOPIC, HarnessEvent,
};
use crate::view::recording::{self, Recording, RecordingError};
use crate::view::sinks::RUN_METADATA;
use proto::keys::Key;
use proto::{AgentId, FleetId};
use serde::{Deserialize, Serialize};

/// Version of the log format; the reader refuses others.
pub const LOG_VERSION: u32 = 1;

/// The first line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    pub version: u32,
    pub fleet: FleetId,
    /// The scenario as `hil-sim sil --json` prints it.
    pub scenario: serde_json::Value,
    /// Every agent's configuration, by id.
    pub agents: Vec<AgentConfig>,
}

/// One line of the log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Record {
    Header(Header),
    /// A frame published on `key`, as the harness received it.
    Frame {
        /// When the harness received it: UNIX nanoseconds and simulation
        /// seconds.
        wall_ns: u64,
        sim_s: f64,
        key: String,
        hex: String,
    },
    /// Something the harness did or saw.
    Event {
        wall_ns: u64,
        sim_s: f64,
        event: String,
        agent: Option<AgentId>,
    },
}

/// Writes records from any thread (Zenoh's callbacks included) without
/// blocking them: records go through a channel to a writer thread.
pub struct Recorder {
    tx: mpsc::Sender<Record>,
    writer: JoinHandle<std::io::Result<u64>>,
}

impl Recorder {
    /// Creates `path` and writes the header.
    pub fn create(path: &Path, header: Header) -> std::io::Result<Recorder> {
        let mut out = BufWriter::new(std::fs::File::create(path)?);
        write_line(&mut out, &Record::Header(header))?;
        let (tx, rx) = mpsc::channel::<Record>();
        let writer = std::thread::spawn(move || {
            let mut lines = 1;
            for record in rx {
                write_line(&mut out, &record)?;
                lines += 1;
            }
            out.flush()?;
            Ok(lines)
        });
        Ok(Recorder { tx, writer })
    }

    /// A handle to record with.
    pub fn sender(&self) -> mpsc::Sender<Record> {
        self.tx.clone()
    }

    /// Flushes and closes the log once every sender is dropped; returns the
    /// number of lines written.
    pub fn finish(self) -> std::io::Result<u64> {
        drop(self.tx);
        self.writer
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("the log writer panicked")))
    }
}

fn write_line(out: &mut impl Write, record: &Record) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, record)?;
    out.write_all(b"\n")
}

/// A frame of the log, decoded as far as the key.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedFrame {
    pub wall_ns: u64,
    pub sim_s: f64,
    pub key: Key,
    pub bytes: Vec<u8>,
}

/// A whole log, read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Log {
    pub header: Header,
    /// Frames on keys of the fleet protocol, in the order recorded.
    pub frames: Vec<LoggedFrame>,
    /// Harness events: (wall_ns, sim_s, event, agent).
    pub events: Vec<(u64, f64, String, Option<AgentId>)>,
    /// Frames whose key is not one of the protocol's (kept out of `frames`).
    pub foreign_frames: usize,
}

/// Why a log cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {problem}")]
    Line {
        path: String,
        line: usize,
        problem: String,
    },
    #[error("{path}: empty, or the first line is not a header")]
    NoHeader { path: String },
    #[error("{path}: log format version {found}, this build reads {LOG_VERSION}")]
    Version { path: String, found: u32 },
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{path}: {problem}")]
    Content { path: String, problem: String },
}

/// Reads a run log: a JSON-lines log written by [`Recorder`] or an MCAP
/// recording (told apart by the MCAP magic).
pub fn read_log(path: &Path) -> Result<Log, LogError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| LogError::Io {
        path: shown.clone(),
        source,
    })?;
    if recording::is_mcap(&bytes) {
        return log_from_recording(&shown, &recording::parse(&shown, &bytes)?);
    }
    parse_log(&shown, &bytes[..])
}

/// The run log inside an MCAP recording: the header from its
/// [`RUN_METADATA`], the frames from the raw frame channels (each one's
/// simulated time: the harness clock's latest tick before it), the harness
/// events from their channel.
pub fn log_from_recording(path: &str, rec: &Recording) -> Result<Log, LogError> {
    let content = |problem: String| LogError::Content {
        path: path.to_string(),
        problem,
    };
    let header = rec
        .metadata
        .get(RUN_METADATA)
        .and_then(|m| m.get("header"))
        .ok_or_else(|| {
            content(format!(
                "no `{RUN_METADATA}` metadata with a `header` (not a hil-sim sil recording)"
            ))
        })?;
    let header: Header =
        serde_json::from_str(header).map_err(|e| content(format!("its run header: {e}")))?;
    if header.version != LOG_VERSION {
        return Err(LogError::Version {
            path: path.to_string(),
            found: header.version,
        });
    }
    let mut frames = Vec::new();
    let mut events = Vec::new();
    let mut foreign_frames = 0;
    let mut sim_s = 0.0;
    for m in &rec.messages {
        match m.topic.as_str() {
            HARNESS_CLOCK_TOPIC => {
                #[derive(Deserialize)]
                struct Tick {
                    sim_s: f64,
                }
                let tick: Tick = serde_json::from_slice(&m.data)
                    .map_err(|e| content(format!("a {HARNESS_CLOCK_TOPIC} message: {e}")))?;
                sim_s = tick.sim_s;
            }
            HARNESS_EVENTS_TOPIC => {
                let e: HarnessEvent = serde_json::from_slice(&m.data)
                    .map_err(|e| content(format!("a {HARNESS_EVENTS_TOPIC} message: {e}")))?;
                events.push((m.log_time_ns, e.sim_s, e.event, e.agent));
            }
            _ if m.encoding == FRAME_ENCODING => match Key::parse(&m.topic) {
                Some(key) => frames.push(LoggedFrame {
                    wall_ns: m.log_time_ns,
                    sim_s,
                    key,
                    bytes: m.data.clone(),
                }),
                None => foreign_frames += 1,
            },
            _ => {}
        }
    }
    Ok(Log {
        header,
        frames,
        events,
        foreign_frames,
    })
}

/// Parses a log from any reader; `path` names it in errors.
pub fn parse_log(path: &str, reader: impl BufRead) -> Result<Log, LogError> {
    let mut header = None;
    let mut frames = Vec::new();
    let mut events = Vec::new();
    let mut foreign_frames = 0;
    for (i, line) in reader.lines().enumerate() {
        let line_no = i + 1;
        let line = line.map_err(|source| LogError::Io {
            path: path.to_string(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        let bad = |problem: String| LogError::Line {
            path: path.to_string(),
            line: line_no,
            problem,
        };
        let record: Record = serde_json::from_str(&line).map_err(|e| bad(e.to_string()))?;
        match (record, header.is_some()) {
            (Record::Header(h), false) => {
                if h.version != LOG_VERSION {
                    return Err(LogError::Version {
                        path: path.to_string(),
                        found: h.version,
                    });
                }
                header = Some(h);
            }
            (Record::Header(_), true) => return Err(bad("a second header".into())),
            (_, false) => {
                return Err(LogError::NoHeader {
                    path: path.to_string(),
                });
            }
            (
                Record::Frame {
                    wall_ns,
                    sim_s,
                    key,
                    hex,
                },
                true,
            ) => {
                let bytes = hex::decode(&hex).map_err(|e| bad(format!("frame bytes: {e}")))?;
                match Key::parse(&key) {
                    Some(key) => frames.push(LoggedFrame {
                        wall_ns,
                        sim_s,
                        key,
                        bytes,
                    }),
                    None => foreign_frames += 1,
                }
            }
            (
                Record::Event {
                    wall_ns,
                    sim_s,
                    event,
                    agent,
                },
                true,
            ) => events.push((wall_ns, sim_s, event, agent)),
        }
    }
    let header = header.ok_or_else(|| LogError::NoHeader {
        path: path.to_string(),
    })?;
    Ok(Log {
        header,
        frames,
        events,
        foreign_frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            version: LOG_VERSION,
            fleet: 3,
            scenario: serde_json::json!({"map": "cumberland"}),
            agents: Vec::new(),
        }
    }

    #[test]
    fn records_round_trip_through_a_file() {
        let dir = std::env::temp_dir().join(format!("magec-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.log");
        let rec = Recorder::create(&path, header()).unwrap();
        let tx = rec.sender();
        tx.send(Record::Frame {
            wall_ns: 5,
            sim_s: 0.5,
            key: "magec/3/clock".into(),
            hex: hex::encode([1, 2, 3]),
        })
        .unwrap();
        tx.send(Record::Frame {
            wall_ns: 6,
            sim_s: 0.5,
            key: "other/thing".into(),
            hex: String::new(),
        })
        .unwrap();
        tx.send(Record::Event {
            wall_ns: 7,
            sim_s: 1.0,
            event: "kill".into(),
            agent: Some(2),
        })
        .unwrap();
        drop(tx);
        assert_eq!(rec.finish().unwrap(), 4);
        let log = read_log(&path).unwrap();
        assert_eq!(log.header, header());
        assert_eq!(log.frames.len(), 1);
        assert_eq!(log.frames[0].key, Key::Clock { fleet: 3 });
        assert_eq!(log.frames[0].bytes, vec![1, 2, 3]);
        assert_eq!(log.foreign_frames, 1);
        assert_eq!(log.events, vec![(7, 1.0, "kill".to_string(), Some(2))]);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn faults_name_the_line() {
        let head = serde_json::to_string(&Record::Header(header())).unwrap();
        let text = format!("{head}\n{{\"kind\": \"frame\", \"wall_ns\": 1}}\n");
        match parse_log("x.log", text.as_bytes()) {
            Err(LogError::Line { line, .. }) => assert_eq!(line, 2),
            other => panic!("{other:?}"),
        }
        let text = format!(
            "{head}\n{{\"kind\":\"frame\",\"wall_ns\":1,\"sim_s\":0,\"key\":\"magec/3/clock\",\"hex\":\"zz\"}}\n"
        );
        assert!(matches!(
            parse_log("x.log", text.as_bytes()),
            Err(LogError::Line { line: 2, .. })
        ));
        assert!(matches!(
            parse_log("x.log", &b""[..]),
            Err(LogError::NoHeader { .. })
        ));
        let old = head.replace("\"version\":1", "\"version\":0");
        assert!(matches!(
            parse_log("x.log", old.as_bytes()),
            Err(LogError::Version { found: 0, .. })
        ));
        assert!(matches!(
            parse_log("x.log", format!("{head}\n{head}\n").as_bytes()),
            Err(LogError::Line { line: 2, .. })
        ));
    }
}
