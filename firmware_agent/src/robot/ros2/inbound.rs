//! What Zenoh's callbacks hand the agent's loop: samples and replies copied
//! into fixed buffers on a lock-free ring, the attachment and the type hash
//! checked first, the action server's liveliness followed. Runs on Zenoh's
//! threads: no blocking, no panics, no allocation.
//!
//! It owns the ring and the refusal counters; it must not decode a payload or
//! act on one: `Ros2Robot::step` drains the ring on the loop's thread, `msgs`
//! reads and `nav` decides.

use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::Thread;

use crossbeam_queue::ArrayQueue;
use zenoh::sample::{Sample, SampleKind};

use super::MAX_PAYLOAD;
use super::wire::{self, Attachment, Dialect};

/// Room for an attachment of either rmw_zenoh form.
pub(super) const MAX_ATTACHMENT: usize = 96;

/// Which stream or query an inbound item belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Stream {
    Tf,
    Amcl,
    Feedback,
    Status,
    SendGoal,
    GetResult,
    Cancel,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    Sample(Stream),
    Reply { stream: Stream, query: u32 },
    Done { query: u32, replied: bool },
    Server { up: bool },
}

/// One sample or reply, copied into fixed buffers.
#[derive(Clone)]
pub(super) struct Inbound {
    pub(super) kind: Kind,
    pub(super) len: usize,
    pub(super) bytes: [u8; MAX_PAYLOAD],
}

impl Inbound {
    pub(super) fn payload(&self) -> &[u8] {
        &self.bytes[..self.len.min(MAX_PAYLOAD)]
    }
}

/// What the callbacks and the loop share.
pub(super) struct Shared {
    pub(super) owner: Thread,
    pub(super) ring: ArrayQueue<Inbound>,
    pub(super) dialect: Dialect,
    pub(super) our_hash: &'static str,
    /// The mangled (rmw_zenoh) or escaped (bridge) name that identifies the
    /// action server's token.
    pub(super) server_marker: String,
    pub(super) missing_attachment: AtomicU64,
    pub(super) bad_attachment: AtomicU64,
    pub(super) type_hash_mismatch: AtomicU64,
    pub(super) oversized: AtomicU64,
    pub(super) ring_overflow: AtomicU64,
    pub(super) query_errors: AtomicU64,
    /// Our server tokens currently alive.
    pub(super) servers_alive: AtomicU64,
}

pub(super) fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

impl Shared {
    /// `our_hash`: the send_goal type hash we speak; `server_marker`: the
    /// mangled (rmw_zenoh) or escaped (bridge) name of the server's token.
    pub(super) fn new(
        owner: Thread,
        dialect: Dialect,
        our_hash: &'static str,
        server_marker: String,
    ) -> Shared {
        Shared {
            owner,
            ring: ArrayQueue::new(super::ROS_RING),
            dialect,
            our_hash,
            server_marker,
            missing_attachment: AtomicU64::new(0),
            bad_attachment: AtomicU64::new(0),
            type_hash_mismatch: AtomicU64::new(0),
            oversized: AtomicU64::new(0),
            ring_overflow: AtomicU64::new(0),
            query_errors: AtomicU64::new(0),
            servers_alive: AtomicU64::new(0),
        }
    }

    pub(super) fn push(&self, item: Inbound) {
        if self.ring.force_push(item).is_some() {
            bump(&self.ring_overflow);
        }
        self.owner.unpark();
    }

    /// Copies a sample or reply payload; checks the attachment first.
    /// Runs on a Zenoh thread: no blocking, no panics, no allocation.
    pub(super) fn deliver(&self, kind: Kind, sample: &Sample) {
        if self.dialect == Dialect::RmwZenoh {
            let Some(att) = sample.attachment() else {
                bump(&self.missing_attachment);
                return;
            };
            let mut buf = [0u8; MAX_ATTACHMENT];
            let mut n = 0;
            for s in att.slices() {
                let Some(dst) = buf.get_mut(n..n + s.len()) else {
                    bump(&self.bad_attachment);
                    return;
                };
                dst.copy_from_slice(s);
                n += s.len();
            }
            if Attachment::decode(&buf[..n]).is_err() {
                bump(&self.bad_attachment);
                return;
            }
        }
        let payload = sample.payload();
        if payload.len() > MAX_PAYLOAD {
            bump(&self.oversized);
            return;
        }
        let mut item = Inbound {
            kind,
            len: 0,
            bytes: [0; MAX_PAYLOAD],
        };
        for s in payload.slices() {
            let end = item.len + s.len();
            let Some(dst) = item.bytes.get_mut(item.len..end) else {
                bump(&self.oversized);
                return;
            };
            dst.copy_from_slice(s);
            item.len = end;
        }
        self.push(item);
    }

    /// A topic sample: its key's hash chunk must be ours (rmw_zenoh).
    pub(super) fn on_topic(&self, stream: Stream, hash: &'static str, sample: &Sample) {
        if self.dialect == Dialect::RmwZenoh && wire::last_chunk(sample.key_expr().as_str()) != hash
        {
            bump(&self.type_hash_mismatch);
            return;
        }
        self.deliver(Kind::Sample(stream), sample);
    }

    pub(super) fn on_token(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let ours = match self.dialect {
            Dialect::RmwZenoh => match wire::parse_server_token(key) {
                Some(t) if t.service == self.server_marker => {
                    if t.hash != self.our_hash {
                        if sample.kind() == SampleKind::Put {
                            bump(&self.type_hash_mismatch);
                        }
                        return;
                    }
                    true
                }
                _ => false,
            },
            // @/<zid>/@ros2_lv/AS/<escaped key>/<type>
            Dialect::Ros2dds => key.split('/').nth(4) == Some(self.server_marker.as_str()),
        };
        if !ours {
            return;
        }
        let up = sample.kind() == SampleKind::Put;
        let before = if up {
            self.servers_alive.fetch_add(1, Ordering::Relaxed)
        } else {
            self.servers_alive
                .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |v| {
                    Some(v.saturating_sub(1))
                })
                .unwrap_or(0)
        };
        // Report transitions only: none → some, some → none.
        if (up && before == 0) || (!up && before == 1) {
            self.push(Inbound {
                kind: Kind::Server { up },
                len: 0,
                bytes: [0; MAX_PAYLOAD],
            });
        }
    }
}
