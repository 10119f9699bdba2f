//! The simulated Nav2's action server: the state its queryables and the
//! harness share, and the `send_goal`, `get_result` and `cancel_goal`
//! handlers (statuses, preemption, the faults that act on requests).
//!
//! It owns the goals and the answers to requests; it must not declare keys or
//! tokens or publish topics (the parent's `Nav2Sim` does) nor move the robot.

use firmware_agent::robot::ros2::msgs::{self, Time, Uuid, status};
use firmware_agent::robot::ros2::wire::{Attachment, Dialect};
use std::time::Instant;

use zenoh::Wait;
use zenoh::query::Query;

use super::Nav2Counters;
use super::fault::Active;

#[derive(Clone, Copy, Debug)]
pub(super) struct GoalRec {
    pub(super) id: Uuid,
    pub(super) x: f32,
    pub(super) y: f32,
    pub(super) status: i8,
    pub(super) stamp: Time,
    pub(super) accepted_s: f64,
    /// When the robot reached it (a slow result is held from then).
    pub(super) reached_s: Option<f64>,
}

/// State the queryables and the harness share.
pub(super) struct ServerState {
    pub(super) dialect: Dialect,
    pub(super) goals: Vec<GoalRec>,
    /// Index in `goals` of the executing goal.
    pub(super) executing: Option<usize>,
    /// get_result queries waiting for their goal to end, and since when.
    pub(super) waiting: Vec<(Uuid, Query, Instant)>,
    pub(super) faults: Active,
    pub(super) now_s: f64,
    pub(super) counters: Nav2Counters,
    pub(super) status_changed: bool,
    pub(super) seq: i64,
    /// When a goal last succeeded (fleet seconds).
    pub(super) last_success_s: Option<f64>,
}

impl ServerState {
    pub(super) fn stamp(&self) -> Time {
        Time::from_secs(self.now_s)
    }

    /// Ends goal `i` with `s`, answering its waiting get_result queries.
    pub(super) fn finish(&mut self, i: usize, s: i8) {
        let Some(g) = self.goals.get_mut(i) else {
            return;
        };
        if status::is_terminal(g.status) {
            return;
        }
        g.status = s;
        let id = g.id;
        match s {
            status::SUCCEEDED => {
                self.counters.goals_succeeded += 1;
                self.last_success_s = Some(self.now_s);
            }
            status::ABORTED => self.counters.goals_aborted += 1,
            status::CANCELED => self.counters.goals_canceled += 1,
            _ => {}
        }
        if self.executing == Some(i) {
            self.executing = None;
        }
        self.status_changed = true;
        let (ready, rest): (Vec<_>, Vec<_>) = std::mem::take(&mut self.waiting)
            .into_iter()
            .partition(|(gid, _, _)| *gid == id);
        self.waiting = rest;
        for (_, q, since) in ready {
            self.reply_result(&q, s);
            let waited = u64::try_from(since.elapsed().as_millis()).unwrap_or(u64::MAX);
            let longest = &mut self.counters.longest_result_wait_ms;
            *longest = (*longest).max(waited);
        }
    }

    pub(super) fn reply_result(&mut self, q: &Query, s: i8) {
        let mut buf = [0u8; 256];
        let (code, msg) = match s {
            status::ABORTED => (9000u16, "aborted by the simulated Nav2"),
            _ => (0, ""),
        };
        if let Ok(bytes) = msgs::write_get_result_response(&mut buf, s, code, msg) {
            let bytes = bytes.to_vec();
            self.reply(q, bytes);
        }
    }

    /// Replies to `q`, echoing its attachment's sequence number and GID
    /// (unless the no-attachment fault is on).
    pub(super) fn reply(&mut self, q: &Query, payload: Vec<u8>) {
        let r = q.reply(q.key_expr().clone(), payload);
        let att = (self.dialect == Dialect::RmwZenoh && !self.faults.no_attachment)
            .then(|| request_attachment(q))
            .flatten();
        let r = match att {
            Some(mut a) => {
                a.source_timestamp_ns = unix_ns();
                r.attachment(a.encode().to_vec())
            }
            None => r,
        };
        let _ = r.wait();
    }

    pub(super) fn check_request(&mut self, q: &Query) -> bool {
        if self.faults.router_down || self.faults.wrong_hash {
            // Down, or under another key: as if no server matched.
            return false;
        }
        if self.dialect == Dialect::RmwZenoh && request_attachment(q).is_none() {
            self.counters.requests_without_attachment += 1;
            return false;
        }
        true
    }

    pub(super) fn on_send_goal(&mut self, q: Query) {
        if !self.check_request(&q) {
            return;
        }
        let Some(payload) = q.payload().map(|p| p.to_bytes().into_owned()) else {
            self.counters.malformed_requests += 1;
            return;
        };
        let Ok((id, goal, _bt)) = msgs::read_send_goal_request(&payload) else {
            self.counters.malformed_requests += 1;
            return;
        };
        self.counters.goals_received += 1;
        let stamp = self.stamp();
        let accepted = !self.faults.reject;
        let mut buf = [0u8; 64];
        if let Ok(bytes) = msgs::write_send_goal_response(&mut buf, accepted, stamp) {
            let bytes = bytes.to_vec();
            self.reply(&q, bytes);
        }
        if !accepted {
            self.counters.goals_rejected += 1;
            return;
        }
        self.counters.goals_accepted += 1;
        if let Some(prev) = self.executing {
            self.counters.goals_preempted += 1;
            self.finish(prev, status::ABORTED);
        }
        self.goals.push(GoalRec {
            id,
            x: goal.x as f32,
            y: goal.y as f32,
            status: status::EXECUTING,
            stamp,
            accepted_s: self.now_s,
            reached_s: None,
        });
        // Keep the history short (the status array lists recent goals).
        if self.goals.len() > 16 {
            self.goals.remove(0);
            self.executing = None;
        }
        self.executing = Some(self.goals.len() - 1);
        self.status_changed = true;
    }

    pub(super) fn on_get_result(&mut self, q: Query) {
        if !self.check_request(&q) {
            return;
        }
        let Some(id) = q
            .payload()
            .and_then(|p| msgs::read_goal_id_request(&p.to_bytes()).ok())
        else {
            self.counters.malformed_requests += 1;
            return;
        };
        match self.goals.iter().find(|g| g.id == id) {
            Some(g) if status::is_terminal(g.status) => {
                let s = g.status;
                self.reply_result(&q, s);
            }
            Some(_) => self.waiting.push((id, q, Instant::now())),
            // Unknown goal: rclcpp answers with status UNKNOWN.
            None => self.reply_result(&q, status::UNKNOWN),
        }
    }

    pub(super) fn on_cancel(&mut self, q: Query) {
        if !self.check_request(&q) {
            return;
        }
        let Some((id, _)) = q
            .payload()
            .and_then(|p| msgs::read_cancel_request(&p.to_bytes()).ok())
        else {
            self.counters.malformed_requests += 1;
            return;
        };
        let found = self
            .goals
            .iter()
            .position(|g| g.id == id && !status::is_terminal(g.status));
        let mut buf = [0u8; 128];
        let reply = match found {
            Some(i) => {
                let stamp = self.goals[i].stamp;
                self.finish(i, status::CANCELED);
                msgs::write_cancel_response(&mut buf, 0, &[(id, stamp)])
            }
            // ERROR_UNKNOWN_GOAL_ID.
            None => msgs::write_cancel_response(&mut buf, 2, &[]),
        };
        if let Ok(bytes) = reply {
            let bytes = bytes.to_vec();
            self.reply(&q, bytes);
        }
    }
}

fn request_attachment(q: &Query) -> Option<Attachment> {
    let a = q.attachment()?;
    Attachment::decode(&a.to_bytes()).ok()
}

pub(super) fn unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}
