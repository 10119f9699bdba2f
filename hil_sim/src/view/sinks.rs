//! Where the channels go: an MCAP file and the Foxglove WebSocket server.
//!
//! Owns the MCAP writing options (zstd-compressed chunks with message and
//! chunk indexes, the defaults of rosbag2's MCAP storage) and the server's
//! address parsing and channel filter (raw fleet frames stay out of the
//! live view: Foxglove cannot decode them; recordings keep them).
//!
//! It must not make the channels or their messages (those are `channels`'s) nor
//! read a recording back (`recording` does).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use firmware_agent::map::Map;
use foxglove::{
    Context, McapCompression, McapWriteOptions, McapWriterHandle, WebSocketServer,
    WebSocketServerHandle,
};

use super::channels::FRAME_ENCODING;

/// The default address of the live view (Foxglove's own default).
pub const DEFAULT_MONITOR_ADDRESS: &str = "127.0.0.1:8765";

/// Chunk size before compression, bytes.
const CHUNK_BYTES: u64 = 1 << 20;

/// The metadata records of a recording: the run (scenario, configuration,
/// harness; for a SIL run the JSON-lines log's header), the map as `.graph`
/// text (`name`, `graph`: a recording needs nothing beside it), versions.
pub const RUN_METADATA: &str = "magec.run";
pub const MAP_METADATA: &str = "magec.map";
pub const VERSIONS_METADATA: &str = "magec.versions";

/// Why a sink could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    #[error("cannot write the recording {path}: {problem}")]
    Mcap { path: String, problem: String },
    #[error("monitor address {address:?}: {problem}")]
    Address { address: String, problem: String },
    #[error("cannot serve the live view on {address}: {problem}")]
    Serve { address: String, problem: String },
}

/// An open MCAP recording; closing it writes the summary and index.
pub type Mcap = McapWriterHandle<BufWriter<File>>;

/// Records every channel of `ctx` into `path` (replaced if it exists).
pub fn record(ctx: &Arc<Context>, path: &Path) -> Result<Mcap, SinkError> {
    let fail = |problem: String| SinkError::Mcap {
        path: path.display().to_string(),
        problem,
    };
    let file = File::create(path).map_err(|e| fail(e.to_string()))?;
    let options = McapWriteOptions::default()
        .compression(Some(McapCompression::Zstd))
        .chunk_size(Some(CHUNK_BYTES))
        .use_chunks(true)
        .library(format!("hil-sim {}", env!("CARGO_PKG_VERSION")));
    ctx.mcap_writer_with_options(options)
        .create(BufWriter::new(file))
        .map_err(|e| fail(e.to_string()))
}

/// Writes a metadata record.
pub fn metadata(
    mcap: &Mcap,
    path: &Path,
    name: &str,
    entries: BTreeMap<String, String>,
) -> Result<(), SinkError> {
    mcap.write_metadata(name, entries)
        .map_err(|e| SinkError::Mcap {
            path: path.display().to_string(),
            problem: e.to_string(),
        })
}

/// Writes the three metadata records: `run` as [`RUN_METADATA`], `map`,
/// and the versions.
pub fn run_metadata(
    mcap: &Mcap,
    path: &Path,
    run: BTreeMap<String, String>,
    map: &Map,
) -> Result<(), SinkError> {
    metadata(mcap, path, RUN_METADATA, run)?;
    let graph = BTreeMap::from([
        ("name".to_string(), map.name().to_string()),
        (
            "graph".to_string(),
            firmware_agent::map::to_graph_format(map),
        ),
    ]);
    metadata(mcap, path, MAP_METADATA, graph)?;
    let versions = BTreeMap::from([
        ("hil_sim".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("proto".to_string(), proto::PROTOCOL_VERSION.to_string()),
    ]);
    metadata(mcap, path, VERSIONS_METADATA, versions)
}

/// Closes the recording (summary, index, end magic).
pub fn close(mcap: Mcap, path: &Path) -> Result<(), SinkError> {
    mcap.close().map(drop).map_err(|e| SinkError::Mcap {
        path: path.display().to_string(),
        problem: e.to_string(),
    })
}

/// `HOST:PORT` into its parts (port 0: any free port).
pub fn parse_address(address: &str) -> Result<(String, u16), SinkError> {
    let bad = |problem: &str| SinkError::Address {
        address: address.to_string(),
        problem: problem.into(),
    };
    let (host, port) = address
        .rsplit_once(':')
        .ok_or_else(|| bad("expected HOST:PORT"))?;
    let port: u16 = port
        .parse()
        .map_err(|_| bad("the port is not a number 0..=65535"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad("no host (write 127.0.0.1:PORT for this machine only)"));
    }
    Ok((host.to_string(), port))
}

/// Serves `ctx`'s decoded channels with the Foxglove WebSocket protocol on
/// `address` (its own runtime threads; call from outside any async
/// context).
pub fn serve(
    ctx: &Arc<Context>,
    address: &str,
    name: &str,
) -> Result<WebSocketServerHandle, SinkError> {
    let (host, port) = parse_address(address)?;
    WebSocketServer::new()
        .name(name)
        .bind(host, port)
        .context(ctx)
        .channel_filter_fn(|c| c.message_encoding() != FRAME_ENCODING)
        .start_blocking()
        .map_err(|e| SinkError::Serve {
            address: address.to_string(),
            problem: e.to_string(),
        })
}

/// Stops the server: its clients are disconnected, its tasks joined.
pub fn stop(server: WebSocketServerHandle) {
    server.stop().wait_blocking();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_checked() {
        assert_eq!(
            parse_address("127.0.0.1:8765").unwrap(),
            ("127.0.0.1".into(), 8765)
        );
        assert_eq!(parse_address("[::1]:0").unwrap(), ("::1".into(), 0));
        for bad in ["8765", ":8765", "127.0.0.1:http", "127.0.0.1:70000"] {
            let e = parse_address(bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("monitor address {bad:?}")), "{e}");
        }
    }
}
