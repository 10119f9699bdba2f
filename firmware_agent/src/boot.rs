//! The agent's boot count: how many times it has started, kept in a small
//! file across restarts.
//!
//! Peers refuse a sender's frames that they accepted before (the replay
//! window of [`proto::ReplayWindow`]). A restarted agent numbers its frames
//! from 1 again, so it needs a number that grows with every start for peers
//! to tell "restarted" from "replayed": the envelope's `boot`.
//!
//! It owns that file and nothing else; it must not decide what a restart means
//! (the agent does, from the count: after boot 1 it may be joining a patrol in
//! progress).

use std::io::Write;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// Reads the count in `path` (none yet: 0), adds one, and stores it durably
/// (written to a temporary file, synced, renamed over the old one) before
/// returning it, so a crash cannot hand out the same count twice.
pub fn next(path: &Path) -> std::io::Result<u32> {
    let previous = match std::fs::read_to_string(path) {
        Ok(text) => text.trim().parse::<u32>().map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("not a boot count ({e}); delete the file to start again from 1"),
            )
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => 0,
        Err(e) => return Err(e),
    };
    let boot = previous.checked_add(1).ok_or_else(|| {
        std::io::Error::new(std::io::ErrorKind::InvalidData, "boot count at its maximum")
    })?;
    let tmp = path.with_extension("tmp");
    {
        let mut f = std::fs::File::create(&tmp)?;
        writeln!(f, "{boot}")?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    Ok(boot)
}

/// The boot count without a file: the system clock's UNIX seconds.
pub fn from_clock() -> u32 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u32::try_from(d.as_secs()).unwrap_or(u32::MAX))
}
