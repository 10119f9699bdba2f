//! The wall clock as the harness records it (the run log, the view, the
//! fault times), in one place. Fleet time is not here: the run's step loop
//! owns it.

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall-clock time, nanoseconds since the UNIX epoch (0 if the clock is
/// before it).
pub(super) fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// Wall-clock time, seconds since the UNIX epoch.
pub(super) fn unix_s() -> f64 {
    unix_ns() as f64 * 1e-9
}
