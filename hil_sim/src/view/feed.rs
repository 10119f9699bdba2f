//! Feeding a [`Viewer`] without doing its work where the inputs arise: a
//! Zenoh callback or the SIL harness's step loop only queues (an unbounded
//! channel: nothing is dropped) and one thread, at a lower scheduling
//! priority ([`VIEW_NICE`]), verifies, records and publishes. The harness's
//! callbacks and loop stay as light as they were before the view existed,
//! and on a loaded machine the agents and the harness go first: watching
//! cannot slow the fleet, the view only falls behind.
//!
//! Owns that thread, its priority and the order of what it applies (inputs
//! in the order they were queued).
//!
//! It must not look inside an input: whether a frame verifies and what it says
//! are the `Viewer`'s, applied on that thread.

use std::sync::Arc;
use std::sync::mpsc;
use std::thread::JoinHandle;

use proto::AgentId;

use super::channels::{HarnessEvent, Viewer};

/// The view thread's nice value (Linux: per thread), above the default 0.
pub const VIEW_NICE: i32 = 10;

/// One input of the view.
enum Input {
    Frame {
        key: String,
        bytes: Vec<u8>,
        log_ns: u64,
    },
    Token {
        id: AgentId,
        up: bool,
        log_ns: u64,
    },
    Publish {
        log_ns: u64,
    },
    Clock {
        sim_s: f64,
        log_ns: u64,
    },
    Harness {
        event: HarnessEvent,
        log_ns: u64,
    },
}

/// The queue into a viewer, and the thread draining it.
pub struct Feed {
    tx: mpsc::Sender<Input>,
    worker: JoinHandle<()>,
}

/// A handle for one callback.
#[derive(Clone)]
pub struct FeedSender(mpsc::Sender<Input>);

impl FeedSender {
    /// A frame seen on `key` at `log_ns`.
    pub fn frame(&self, key: &str, bytes: Vec<u8>, log_ns: u64) {
        let _ = self.0.send(Input::Frame {
            key: key.to_string(),
            bytes,
            log_ns,
        });
    }

    /// Agent `id`'s liveliness token came (`up`) or went at `log_ns`.
    pub fn token(&self, id: AgentId, up: bool, log_ns: u64) {
        let _ = self.0.send(Input::Token { id, up, log_ns });
    }

    /// Publish the view as it is once everything queued before is applied.
    pub fn publish(&self, log_ns: u64) {
        let _ = self.0.send(Input::Publish { log_ns });
    }

    /// The harness's simulated clock.
    pub fn harness_clock(&self, sim_s: f64, log_ns: u64) {
        let _ = self.0.send(Input::Clock { sim_s, log_ns });
    }

    /// A harness event.
    pub fn harness_event(&self, event: HarnessEvent, log_ns: u64) {
        let _ = self.0.send(Input::Harness { event, log_ns });
    }
}

impl Feed {
    /// Starts the thread applying inputs to `viewer`.
    pub fn start(viewer: Arc<Viewer>) -> Feed {
        let (tx, rx) = mpsc::channel::<Input>();
        let worker = std::thread::spawn(move || {
            lower_priority();
            for input in rx {
                match input {
                    Input::Frame { key, bytes, log_ns } => viewer.frame(&key, &bytes, log_ns),
                    Input::Token { id, up, log_ns } => viewer.token(id, up, log_ns),
                    Input::Publish { log_ns } => viewer.publish(log_ns),
                    Input::Clock { sim_s, log_ns } => viewer.harness_clock(sim_s, log_ns),
                    Input::Harness { event, log_ns } => viewer.harness_event(&event, log_ns),
                }
            }
        });
        Feed { tx, worker }
    }

    pub fn sender(&self) -> FeedSender {
        FeedSender(self.tx.clone())
    }

    /// Applies everything queued so far and stops the thread (once every
    /// [`FeedSender`] is gone too: drop the subscriptions first).
    pub fn finish(self) {
        drop(self.tx);
        let _ = self.worker.join();
    }
}

/// Gives the calling thread the nice value [`VIEW_NICE`] (on Linux a
/// thread's own; elsewhere, or if refused, it keeps its priority: the view
/// still works, only without yielding).
fn lower_priority() {
    #[cfg(target_os = "linux")]
    // SAFETY: gettid has no preconditions; setpriority only reads its
    // arguments and changes this thread's nice value.
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid, VIEW_NICE);
    }
}
