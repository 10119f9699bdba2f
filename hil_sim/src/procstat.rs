//! Resource figures of a running child process, read from Linux's /proc.
//!
//! The SIL harness reads them for each agent just before it kills or stops
//! it: once the process is reaped its /proc entry is gone, and
//! `wait4`-style rusage would only cover the processes the harness waits for
//! itself. The figures say what one agent costs (CPU time, resident memory),
//! which is what matters for running it on a robot's small computer.
//!
//! The parsing is in pure functions over the files' text ([`parse_stat`],
//! [`parse_status`]) so it can be tested on any content without /proc.
//! Content is never trusted: anything unexpected is an error naming the file
//! and the problem, never a panic.

use std::path::PathBuf;

use serde::Serialize;

/// What one process has used so far.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ProcStats {
    /// CPU time in user and kernel mode together (utime + stime), seconds,
    /// over all of the process's threads. Children are not included.
    pub cpu_s: f64,
    /// Peak resident set size (VmHWM), bytes.
    ///
    /// The kernel reports the larger of the current RSS and a high-water
    /// mark it only updates on some events (unmapping, exit), so this is
    /// never below [`rss_bytes`](Self::rss_bytes) of the same reading, but
    /// it can miss a short-lived peak and can even drop between two readings
    /// (memory released through a path that does not update the mark, such
    /// as `madvise`; the kernel's RSS counters are also only approximately
    /// summed). Take it as a lower bound on the true peak.
    pub peak_rss_bytes: u64,
    /// Current resident set size (VmRSS), bytes.
    pub rss_bytes: u64,
}

/// Why the figures of a process could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ProcStatError {
    /// The file could not be read: most often the process has already
    /// exited (not found) or belongs to someone else (permission).
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file was read but is not what the kernel writes for a live
    /// process (a zombie or a kernel thread has no memory lines, for one).
    #[error("{}: {problem}", path.display())]
    Malformed { path: PathBuf, problem: ParseError },
    /// The system would not say how long a clock tick is.
    #[error("sysconf(_SC_CLK_TCK) returned {0}, not a tick rate")]
    ClockTicks(libc::c_long),
}

/// What was wrong with the content of a /proc file.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// `stat` has no `)` closing the command name.
    #[error("no ')' closing the command name")]
    NoCommandEnd,
    /// `stat` ends before the field numbered `field` (1-based, as in
    /// proc(5)).
    #[error("field {field} ({name}) is missing")]
    MissingField { field: usize, name: &'static str },
    /// A field or value that must be a non-negative integer is not.
    #[error("{name} is not a non-negative integer: {token:?}")]
    NotANumber { name: &'static str, token: String },
    /// `status` has no line for `key`.
    #[error("no {key} line")]
    MissingKey { key: &'static str },
    /// A `status` line for `key` is not `<number> kB`.
    #[error("{key} line is not '<number> kB': {line:?}")]
    BadLine { key: &'static str, line: String },
    /// A value does not fit in 64 bits once converted.
    #[error("{name} overflows")]
    Overflow { name: &'static str },
}

/// Memory figures from `/proc/<pid>/status`, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Memory {
    /// VmHWM.
    pub peak_rss_bytes: u64,
    /// VmRSS.
    pub rss_bytes: u64,
}

/// Reads the figures of process `pid` from `/proc/<pid>/stat` and
/// `/proc/<pid>/status`. The two files are read one after the other, so
/// a process that exits in between gives a [`ProcStatError::Io`] error
/// for the second.
pub fn read(pid: u32) -> Result<ProcStats, ProcStatError> {
    let dir = PathBuf::from(format!("/proc/{pid}"));
    let stat_path = dir.join("stat");
    let ticks =
        parse_stat(&read_text(&stat_path)?).map_err(|problem| ProcStatError::Malformed {
            path: stat_path,
            problem,
        })?;
    let status_path = dir.join("status");
    let memory =
        parse_status(&read_text(&status_path)?).map_err(|problem| ProcStatError::Malformed {
            path: status_path,
            problem,
        })?;
    Ok(ProcStats {
        cpu_s: ticks as f64 / clock_ticks_per_s()? as f64,
        peak_rss_bytes: memory.peak_rss_bytes,
        rss_bytes: memory.rss_bytes,
    })
}

/// utime + stime, in clock ticks, from the content of `/proc/<pid>/stat`.
///
/// The second field is the command name in parentheses, and the name is
/// whatever the process set (up to 15 bytes): it may hold spaces and
/// parentheses itself, so the fields are counted from after the *last* `)`
/// (the kernel writes nothing after it but numbers and the one-letter state).
/// utime and stime are fields 14 and 15 (1-based, as in proc(5)).
pub fn parse_stat(text: &str) -> Result<u64, ParseError> {
    let end = text.rfind(')').ok_or(ParseError::NoCommandEnd)?;
    // The field after the command name is field 3 (the state).
    let mut fields = text[end + 1..].split_ascii_whitespace();
    let mut field = |number: usize, name: &'static str| {
        fields
            .next()
            .ok_or(ParseError::MissingField {
                field: number,
                name,
            })
            .map(|token| (token, name))
    };
    for number in 3..14 {
        field(number, "before utime")?;
    }
    let utime = number(field(14, "utime")?)?;
    let stime = number(field(15, "stime")?)?;
    utime.checked_add(stime).ok_or(ParseError::Overflow {
        name: "utime + stime",
    })
}

/// VmHWM and VmRSS, in bytes, from the content of `/proc/<pid>/status`.
///
/// The kernel writes them as `VmHWM:\t    2180 kB`, where kB means KiB.
/// A process without them (a zombie, a kernel thread) is an error: its
/// memory can no longer be told.
pub fn parse_status(text: &str) -> Result<Memory, ParseError> {
    Ok(Memory {
        peak_rss_bytes: status_bytes(text, "VmHWM")?,
        rss_bytes: status_bytes(text, "VmRSS")?,
    })
}

/// The value of the `key:` line of a status file, in bytes.
fn status_bytes(text: &str, key: &'static str) -> Result<u64, ParseError> {
    let line = text
        .lines()
        .find(|line| line.split_once(':').is_some_and(|(k, _)| k == key))
        .ok_or(ParseError::MissingKey { key })?;
    let bad = || ParseError::BadLine {
        key,
        line: line.to_owned(),
    };
    let value = line.split_once(':').map_or("", |(_, v)| v);
    let mut tokens = value.split_ascii_whitespace();
    let (Some(amount), Some("kB"), None) = (tokens.next(), tokens.next(), tokens.next()) else {
        return Err(bad());
    };
    let kib: u64 = amount.parse().map_err(|_| bad())?;
    kib.checked_mul(1024)
        .ok_or(ParseError::Overflow { name: key })
}

fn number((token, name): (&str, &'static str)) -> Result<u64, ParseError> {
    token.parse().map_err(|_| ParseError::NotANumber {
        name,
        token: token.to_owned(),
    })
}

/// The file's content as text. The command name in `stat` (and `Name:` in
/// `status`) is raw bytes chosen by the process and need not be UTF-8, so
/// invalid sequences are replaced rather than refused: only numbers are
/// read, and those are ASCII.
fn read_text(path: &std::path::Path) -> Result<String, ProcStatError> {
    std::fs::read(path)
        .map(|bytes| String::from_utf8_lossy(&bytes).into_owned())
        .map_err(|source| ProcStatError::Io {
            path: path.to_owned(),
            source,
        })
}

/// Clock ticks per second, the unit of utime and stime.
fn clock_ticks_per_s() -> Result<libc::c_long, ProcStatError> {
    // SAFETY: sysconf only reads a configuration value; it has no
    // preconditions and touches no memory of ours.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 {
        Ok(ticks)
    } else {
        Err(ProcStatError::ClockTicks(ticks))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    /// A real line (from `cat /proc/self/stat`) with the command name
    /// replaced by `comm`; utime = 1234, stime = 56.
    fn stat_line(comm: &str) -> String {
        format!(
            "31070 ({comm}) R 31065 31065 27388 0 -1 4194304 101 0 0 0 1234 56 0 0 20 0 1 0 \
             1780641 3133440 362 18446744073709551615 94372149760000 94372149779881 \
             140723584949120 0 0 0 0 0 0 0 0 0 17 0 0 0 0 0 0 94372149795888 94372149797504 \
             94372856520704 140723584952978 140723584952998 140723584952998 140723584954347 0\n"
        )
    }

    const STATUS: &str = "Name:\tcat\nUmask:\t0022\nState:\tR (running)\n\
        VmPeak:\t    3892 kB\nVmSize:\t    3892 kB\nVmLck:\t       0 kB\n\
        VmHWM:\t    2180 kB\nVmRSS:\t    2100 kB\nVmData:\t     424 kB\n";

    #[test]
    fn parses_a_plain_stat_line() {
        assert_eq!(parse_stat(&stat_line("cat")), Ok(1290));
    }

    #[test]
    fn parses_a_stat_line_whose_command_has_spaces_and_parentheses() {
        for comm in [
            "(a) b)",
            "a b c",
            ") 1 2 3 4 5 6 7 8 9 10 11 12 13",
            "x)",
            "(",
        ] {
            assert_eq!(parse_stat(&stat_line(comm)), Ok(1290), "comm {comm:?}");
        }
    }

    #[test]
    fn garbage_stat_content_is_an_error() {
        assert_eq!(parse_stat(""), Err(ParseError::NoCommandEnd));
        assert_eq!(
            parse_stat("no parenthesis at all"),
            Err(ParseError::NoCommandEnd)
        );
        assert_eq!(
            parse_stat("1 (x) R 2 3"),
            Err(ParseError::MissingField {
                field: 6,
                name: "before utime"
            })
        );
        assert_eq!(
            parse_stat("1 (x) R 2 3 4 5 6 7 8 9 10 11 12"),
            Err(ParseError::MissingField {
                field: 15,
                name: "stime"
            })
        );
        assert_eq!(
            parse_stat("1 (x) R 2 3 4 5 6 7 8 9 10 11 -5 6"),
            Err(ParseError::NotANumber {
                name: "utime",
                token: "-5".into()
            })
        );
        assert!(matches!(
            parse_stat("1 (x) R 2 3 4 5 6 7 8 9 10 11 18446744073709551615 1"),
            Err(ParseError::Overflow { .. })
        ));
        assert!(parse_stat("\u{0}\u{fffd})))").is_err());
    }

    #[test]
    fn parses_status_memory_lines() {
        assert_eq!(
            parse_status(STATUS),
            Ok(Memory {
                peak_rss_bytes: 2180 * 1024,
                rss_bytes: 2100 * 1024
            })
        );
    }

    #[test]
    fn garbage_status_content_is_an_error() {
        assert_eq!(
            parse_status(""),
            Err(ParseError::MissingKey { key: "VmHWM" })
        );
        // A zombie's status: no memory lines.
        assert_eq!(
            parse_status("Name:\tx\nState:\tZ (zombie)\n"),
            Err(ParseError::MissingKey { key: "VmHWM" })
        );
        assert_eq!(
            parse_status("VmHWM:\t12 kB\n"),
            Err(ParseError::MissingKey { key: "VmRSS" })
        );
        for bad in [
            "VmHWM:\n",
            "VmHWM:\t12\n",
            "VmHWM:\t12 MB\n",
            "VmHWM:\tlots kB\n",
            "VmHWM:\t-3 kB\n",
            "VmHWM:\t1 kB extra\n",
        ] {
            assert!(
                matches!(
                    parse_status(bad),
                    Err(ParseError::BadLine { key: "VmHWM", .. })
                ),
                "{bad:?}"
            );
        }
        assert_eq!(
            parse_status("VmHWM:\t18446744073709551615 kB\nVmRSS:\t1 kB\n"),
            Err(ParseError::Overflow { name: "VmHWM" })
        );
        // A key that merely starts with the name is not it.
        assert_eq!(
            parse_status("VmHWMx:\t1 kB\nVmRSS:\t1 kB\n"),
            Err(ParseError::MissingKey { key: "VmHWM" })
        );
    }

    #[test]
    fn errors_name_the_file_and_the_problem() {
        let err = ProcStatError::Malformed {
            path: "/proc/1/stat".into(),
            problem: ParseError::NoCommandEnd,
        };
        assert_eq!(
            err.to_string(),
            "/proc/1/stat: no ')' closing the command name"
        );
    }

    #[test]
    fn reads_the_current_process() {
        let pid = std::process::id();
        let first = read(pid).unwrap();
        assert!(first.rss_bytes > 0, "{first:?}");
        assert!(first.peak_rss_bytes >= first.rss_bytes, "{first:?}");
        assert!(first.cpu_s >= 0.0 && first.cpu_s.is_finite(), "{first:?}");

        // Spin until the CPU time moves on by a few ticks (10 ms each on
        // most systems); the deadline only guards against a stalled machine.
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut x = 1u64;
        let mut now = first;
        while now.cpu_s < first.cpu_s + 0.05 && Instant::now() < deadline {
            for i in 0..1_000_000u64 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i));
            }
            now = read(pid).unwrap();
        }
        assert!(now.cpu_s >= first.cpu_s + 0.05, "{first:?} then {now:?}");
        // Not asserted: `now.peak_rss_bytes >= first.peak_rss_bytes`, which
        // does not hold (see `ProcStats::peak_rss_bytes`); it failed here
        // about one run in twenty with the other tests allocating alongside.
    }

    #[test]
    fn a_missing_process_is_an_io_error_naming_the_file() {
        // Above the kernel's pid limit (at most 2^22), so never a process.
        let err = read(u32::MAX).unwrap_err();
        assert!(matches!(err, ProcStatError::Io { .. }), "{err:?}");
        assert!(
            err.to_string()
                .contains(&format!("/proc/{}/stat", u32::MAX)),
            "{err}"
        );
    }
}
