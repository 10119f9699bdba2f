//! A robot's Nav2 side written with hiroz, a pure-Rust implementation of
//! ROS 2 over rmw_zenoh that shares no code with the agent: the
//! `navigate_to_pose` action server (hiroz's own goal handling, statuses,
//! feedback, result replies, attachments and liveliness tokens) and TF
//! (`map → odom → base_link`) of a kinematic robot that drives to the goal
//! it executes. `tests/agent_drives_hiroz_nav2.rs` puts a real
//! `firmware-agent` process in front of it.
//!
//! - [`msgs`]: the ROS messages, declared for hiroz's CDR and type hashes;
//! - [`Nav2`] (here): the action server, the robot's motion and its TF.

pub mod msgs;

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use hiroz::Builder;
use hiroz::action::server::{Executing, GoalHandle, ZActionServer};
use hiroz::context::ZContext;
use hiroz::node::ZNode;

use self::msgs::{
    Header, NavigateToPose, NavigateToPoseFeedback, NavigateToPoseResult, Pose, PoseStamped,
    Quaternion, TfMessage, Time, Transform, TransformStamped, Vector3,
};

/// The robot's speed, m/s (a fast robot keeps the test short).
pub const SPEED_MPS: f64 = 5.0;

/// A goal succeeds within this distance of the robot, metres (Nav2's
/// default goal checker: 0.25 m).
pub const GOAL_TOLERANCE_M: f64 = 0.25;

/// The localiser's `map → odom` offset (x, y): not zero, so the agent
/// really composes the two transforms.
pub const MAP_TO_ODOM: (f64, f64) = (1.5, -2.0);

/// Motion, TF and goal checks run at this period.
const TICK: Duration = Duration::from_millis(50);

/// What the action server did, for the test's assertions.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub goals_executed: u64,
    pub goals_succeeded: u64,
    pub goals_canceled: u64,
    /// Aborted because a newer goal took the robot (Nav2 preempts).
    pub goals_preempted: u64,
    pub tf_published: u64,
}

#[derive(Debug, Default)]
struct State {
    /// The robot in the map frame: x, y (metres), yaw (radians).
    x: f64,
    y: f64,
    yaw: f64,
    /// The executing goal: its number and where it goes.
    target: Option<(u64, f64, f64)>,
    goals: u64,
    counters: Counters,
}

/// The Nav2 stand-in, alive while this is held.
pub struct Nav2 {
    state: Arc<Mutex<State>>,
    _server: ZActionServer<NavigateToPose>,
    _tf: tokio::task::JoinHandle<()>,
    _node: ZNode,
}

fn lock(state: &Mutex<State>) -> MutexGuard<'_, State> {
    state.lock().unwrap_or_else(|p| p.into_inner())
}

impl Nav2 {
    /// A `bt_navigator` node in `namespace` on `ctx` with the action server
    /// `navigate_to_pose` and a TF publisher on `tf`; the robot starts at
    /// `start` (map frame). Must be called within a Tokio runtime.
    pub fn start(ctx: &ZContext, namespace: &str, start: (f64, f64)) -> zenoh::Result<Nav2> {
        let node = ctx
            .create_node("bt_navigator")
            .with_namespace(namespace)
            .build()?;
        let state = Arc::new(Mutex::new(State {
            x: start.0,
            y: start.1,
            ..State::default()
        }));
        let tf = node.create_pub::<TfMessage>("tf").build()?;
        let st = Arc::clone(&state);
        let server = node
            .create_action_server::<NavigateToPose>("navigate_to_pose")
            .build()?
            .with_handler(move |goal| execute(Arc::clone(&st), goal));
        let st = Arc::clone(&state);
        let tf = tokio::spawn(async move {
            let mut tick = tokio::time::interval(TICK);
            loop {
                tick.tick().await;
                let msg = drive(&st);
                if tf.publish(&msg).is_ok() {
                    lock(&st).counters.tf_published += 1;
                }
            }
        });
        Ok(Nav2 {
            state,
            _server: server,
            _tf: tf,
            _node: node,
        })
    }

    pub fn counters(&self) -> Counters {
        lock(&self.state).counters
    }
}

/// One tick of the robot: a step towards the executing goal, and its TF.
fn drive(state: &Mutex<State>) -> TfMessage {
    let mut s = lock(state);
    if let Some((_, gx, gy)) = s.target {
        let (dx, dy) = (gx - s.x, gy - s.y);
        let d = dx.hypot(dy);
        let step = SPEED_MPS * TICK.as_secs_f64();
        if d > 1e-9 {
            let k = (step / d).min(1.0);
            s.x += dx * k;
            s.y += dy * k;
            s.yaw = dy.atan2(dx);
        }
    }
    let stamp = Time::now();
    let header = |frame: &str| Header {
        stamp,
        frame_id: frame.to_owned(),
    };
    let (ox, oy) = MAP_TO_ODOM;
    TfMessage {
        transforms: vec![
            TransformStamped {
                header: header("map"),
                child_frame_id: "odom".into(),
                transform: Transform {
                    translation: Vector3 {
                        x: ox,
                        y: oy,
                        z: 0.0,
                    },
                    rotation: Quaternion::from_yaw(0.0),
                },
            },
            TransformStamped {
                header: header("odom"),
                child_frame_id: "base_link".into(),
                transform: Transform {
                    translation: Vector3 {
                        x: s.x - ox,
                        y: s.y - oy,
                        z: 0.0,
                    },
                    rotation: Quaternion::from_yaw(s.yaw),
                },
            },
        ],
    }
}

/// Executes one accepted goal as Nav2's navigator does: the robot drives to
/// it (feedback on the way); it succeeds at the goal, is cancelled when the
/// client asks, and is aborted when a newer goal takes the robot.
async fn execute(state: Arc<Mutex<State>>, goal: GoalHandle<NavigateToPose, Executing>) {
    let p = goal.goal.pose.pose.position;
    let me = {
        let mut s = lock(&state);
        s.goals += 1;
        s.counters.goals_executed += 1;
        let me = s.goals;
        s.target = Some((me, p.x, p.y));
        me
    };
    let mut tick = tokio::time::interval(TICK);
    loop {
        tick.tick().await;
        if goal.is_cancel_requested() {
            let mut s = lock(&state);
            s.counters.goals_canceled += 1;
            if s.target.is_some_and(|t| t.0 == me) {
                s.target = None;
            }
            drop(s);
            let _ = goal.canceled(NavigateToPoseResult::default());
            return;
        }
        let (x, y, yaw, mine) = {
            let s = lock(&state);
            (s.x, s.y, s.yaw, s.target.is_some_and(|t| t.0 == me))
        };
        if !mine {
            lock(&state).counters.goals_preempted += 1;
            let _ = goal.abort(NavigateToPoseResult {
                error_code: 1,
                error_msg: "preempted by a newer goal".into(),
            });
            return;
        }
        let remaining = (p.x - x).hypot(p.y - y);
        if remaining <= GOAL_TOLERANCE_M {
            let mut s = lock(&state);
            s.target = None;
            s.counters.goals_succeeded += 1;
            drop(s);
            let _ = goal.succeed(NavigateToPoseResult::default());
            return;
        }
        let _ = goal.publish_feedback(NavigateToPoseFeedback {
            current_pose: PoseStamped {
                header: Header {
                    stamp: Time::now(),
                    frame_id: "map".into(),
                },
                pose: Pose {
                    position: msgs::Point { x, y, z: 0.0 },
                    orientation: Quaternion::from_yaw(yaw),
                },
            },
            distance_remaining: remaining as f32,
            ..NavigateToPoseFeedback::default()
        });
    }
}
