//! Reading MCAP recordings back (`hil-sim replay`, `hil-sim snapshot`).
//!
//! Owns the walk through an MCAP file and its errors, nothing about what
//! the channels mean. The walk is linear (no index needed: a recording cut
//! short by a killed harness still reads up to the cut, then fails there)
//! and every fault names the file and the byte offset where the reader
//! stood. Chunks are CRC-checked before their messages are taken (and the
//! data and summary sections against theirs), and no
//! record longer than [`RECORD_LIMIT`] is buffered, so a corrupt length
//! cannot make the reader allocate without bound.
//!
//! It must not write recordings (`sinks` does) nor give a message meaning: the
//! replay's log reader (`sil::record`) and the snapshot decode what it hands
//! them.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// The first bytes of every MCAP file.
pub const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The longest record (or decompressed chunk) taken, bytes.
pub const RECORD_LIMIT: usize = 256 << 20;

/// One message of a recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub topic: String,
    pub encoding: String,
    /// Nanoseconds (UNIX time for live runs, simulated time for the fast
    /// world).
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

/// A whole recording, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    pub messages: Vec<Message>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

impl Recording {
    /// The messages on `topic`.
    pub fn on<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }
}

/// Why a recording cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable MCAP recording at byte offset {offset}: {problem}")]
    Format {
        path: String,
        offset: u64,
        problem: String,
    },
}

/// Whether `bytes` start like an MCAP file.
pub fn is_mcap(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

/// Reads the recording at `path`.
pub fn read(path: &Path) -> Result<Recording, RecordingError> {
    let shown = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: shown.clone(),
        source,
    })?;
    parse(&shown, &bytes)
}

/// Reads a recording from memory; `path` names it in errors.
pub fn parse(path: &str, bytes: &[u8]) -> Result<Recording, RecordingError> {
    let options = LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(RECORD_LIMIT);
    let mut reader = LinearReader::new_with_options(options);
    let mut fed = 0usize;
    let mut channels: HashMap<u16, (String, String)> = HashMap::new();
    let mut out = Recording::default();
    let fault = |offset: usize, problem: String| RecordingError::Format {
        path: path.to_string(),
        offset: offset as u64,
        problem,
    };
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| fault(fed, e.to_string()))? {
            LinearReadEvent::ReadRequest(want) => {
                // Never more than the file has left: a length field is
                // not a promise.
                let n = want.min(bytes.len() - fed);
                reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            LinearReadEvent::Record { data, opcode } => {
                // Only the records this reader uses are parsed: mcap 0.26.0's
                // `parse_record` panics on a short attachment record (a slice
                // past its end, found by the `recording_read` fuzz target;
                // fuzz/regressions/recording_read/), and nothing here needs
                // attachments, schemas or indexes.
                use mcap::records::op;
                if !matches!(opcode, op::CHANNEL | op::MESSAGE | op::METADATA) {
                    continue;
                }
                match mcap::parse_record(opcode, data).map_err(|e| fault(fed, e.to_string()))? {
                    mcap::records::Record::Channel(c) => {
                        channels.insert(c.id, (c.topic, c.message_encoding));
                    }
                    mcap::records::Record::Message { header, data } => {
                        let Some((topic, encoding)) = channels.get(&header.channel_id) else {
                            return Err(fault(
                                fed,
                                format!(
                                    "a message on channel {} before that channel's record",
                                    header.channel_id
                                ),
                            ));
                        };
                        out.messages.push(Message {
                            topic: topic.clone(),
                            encoding: encoding.clone(),
                            log_time_ns: header.log_time,
                            data: data.into_owned(),
                        });
                    }
                    mcap::records::Record::Metadata(m) => {
                        out.metadata.insert(m.name, m.metadata);
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut w = mcap::WriteOptions::default()
                .compression(Some(mcap::Compression::Zstd))
                .create(&mut buf)
                .unwrap();
            let ch = w.add_channel(0, "/a", "json", &BTreeMap::new()).unwrap();
            for i in 0..50u64 {
                let data = format!("{{\"i\":{i}}}");
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i as u32,
                        log_time: i * 10,
                        publish_time: i * 10,
                    },
                    data.as_bytes(),
                )
                .unwrap();
            }
            let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
            w.write_metadata(&mcap::records::Metadata {
                name: "m".into(),
                metadata: meta,
            })
            .unwrap();
            w.finish().unwrap();
        }
        buf.into_inner()
    }

    #[test]
    fn reads_messages_and_metadata_in_order() {
        let r = parse("x.mcap", &sample()).unwrap();
        assert_eq!(r.messages.len(), 50);
        assert_eq!(r.messages[7].data, b"{\"i\":7}");
        assert_eq!(r.messages[7].log_time_ns, 70);
        assert_eq!(r.on("/a").count(), 50);
        assert_eq!(r.metadata["m"]["k"], "v");
    }

    #[test]
    fn truncated_and_corrupt_files_name_the_file_and_the_offset() {
        let good = sample();
        for cut in [0, 4, 8, 9, 40, good.len() / 2, good.len() - 1] {
            let err = parse("cut.mcap", &good[..cut]).unwrap_err();
            let text = err.to_string();
            assert!(text.starts_with("cut.mcap: "), "{text}");
            match err {
                RecordingError::Format { offset, .. } => assert!(offset as usize <= cut, "{text}"),
                other => panic!("{other:?}"),
            }
        }
        // A flipped byte anywhere after the magic is an error: chunks, the
        // data section and the summary are CRC-checked.
        for at in 8..good.len() {
            let mut bad = good.clone();
            bad[at] ^= 0x55;
            match parse("bad.mcap", &bad) {
                Err(RecordingError::Format { offset, .. }) => {
                    assert!(offset as usize <= good.len())
                }
                other => panic!("byte {at} flipped: {other:?}"),
            }
        }
        assert!(!is_mcap(b"{\"kind\":\"header\"}") && is_mcap(&good));
    }
}
