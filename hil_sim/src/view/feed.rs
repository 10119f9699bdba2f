//! Feeding a [`Viewer`] from Zenoh's callbacks without doing the work in
//! them: a callback only queues the frame (an unbounded channel: nothing is
//! dropped) and one thread applies, records and publishes. The SIL
//! harness's callbacks stay as light as they were before the view existed,
//! so the view cannot hold back Zenoh's receive path (and, through it, the
//! agents' links to the harness).
//!
//! Owns that thread and the order of what it applies (frames and tokens in
//! the order the callbacks queued them).

use std::sync::Arc;
use std::sync::mpsc;
use std::thread::JoinHandle;

use proto::AgentId;

use super::channels::Viewer;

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
}

impl Feed {
    /// Starts the thread applying inputs to `viewer`.
    pub fn start(viewer: Arc<Viewer>) -> Feed {
        let (tx, rx) = mpsc::channel::<Input>();
        let worker = std::thread::spawn(move || {
            for input in rx {
                match input {
                    Input::Frame { key, bytes, log_ns } => viewer.frame(&key, &bytes, log_ns),
                    Input::Token { id, up, log_ns } => viewer.token(id, up, log_ns),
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
