//! Watching a fleet: the live Foxglove view, MCAP recordings, and snapshots.
//!
//! - [`state`]: what a watcher knows (node idleness, robots, fleet time);
//! - [`frames`]: verified fleet frames into that state, and fleet events;
//! - [`scale`]: the one idleness colour scale;
//! - [`channels`]: the state as Foxglove channels, for any sink;
//! - [`feed`]: Zenoh's callbacks queue, one thread applies;
//! - [`sinks`]: the MCAP file and the WebSocket server on those channels;
//! - [`monitor`]: `hil-sim monitor`, a read-only member of a live fleet;
//! - [`fast`]: the fast world's run recorded with the same channels;
//! - [`recording`]: reading MCAP files back;
//! - [`snapshot`]: the scene at one moment of a recording as a PNG.
//!
//! Nothing here takes part in the fleet: the monitor's Zenoh session only
//! subscribes.

pub mod channels;
pub mod fast;
pub mod feed;
pub mod frames;
pub mod monitor;
pub mod recording;
pub mod scale;
pub mod sinks;
pub mod snapshot;
pub mod state;
