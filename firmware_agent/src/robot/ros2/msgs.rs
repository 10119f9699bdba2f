//! The ROS 2 messages the bridge speaks, written into and read from fixed
//! buffers with [`super::cdr`]: Nav2's `navigate_to_pose` action (its
//! send_goal, get_result and cancel_goal services, feedback and status
//! topics), TF, `amcl_pose` and odometry. Field order and types follow the
//! Jazzy interface definitions (`nav2_msgs/action/NavigateToPose.action`
//! 1.3.1 and later, `action_msgs`, `geometry_msgs`, `tf2_msgs`,
//! `nav_msgs`); `firmware_agent/tests/ros2_wire.rs` checks every writer
//! against bytes from an independent serialiser.
//!
//! Units are ROS's own (REP 103: metres, radians, seconds), which are
//! also the agent's; the only conversion at this edge is the planar pose
//! (x, y, yaw) to and from a position and a quaternion.
//!
//! It only turns messages into bytes and back, in the caller's buffers; it must
//! not touch Zenoh: keys and attachments are `wire`'s, and what to do on a
//! reply or a status is `nav`'s.

use super::cdr::{CdrError, CdrReader, CdrWriter};

/// A goal id (`unique_identifier_msgs/UUID`).
pub type Uuid = [u8; 16];

/// `builtin_interfaces/Time` (and `Duration`, same layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From seconds (negative or non-finite: zero, which ROS reads as "latest").
    pub fn from_secs(s: f64) -> Time {
        if !(s.is_finite() && s >= 0.0) {
            return Time::default();
        }
        let sec = s.floor().min(f64::from(i32::MAX));
        let nanosec = ((s - sec) * 1e9).round().clamp(0.0, 999_999_999.0);
        Time {
            sec: sec as i32,
            nanosec: nanosec as u32,
        }
    }

    pub fn as_secs(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `geometry_msgs/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quat {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quat {
    /// A rotation by `yaw` radians about z.
    pub fn from_yaw(yaw: f64) -> Quat {
        let h = 0.5 * yaw;
        Quat {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }
    }

    /// The rotation's heading about z (roll and pitch ignored: a ground
    /// robot's).
    pub fn yaw(&self) -> f64 {
        let (x, y, z, w) = (self.x, self.y, self.z, self.w);
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// A pose (or a transform) with its header: `geometry_msgs/PoseStamped`,
/// one `geometry_msgs/TransformStamped` (then `child` is its
/// `child_frame_id`), the pose of `PoseWithCovarianceStamped`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamped<'a> {
    pub stamp: Time,
    pub frame_id: &'a str,
    /// The child frame of a transform (empty for a pose).
    pub child: &'a str,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub q: Quat,
}

/// One entry of `action_msgs/GoalStatusArray`; statuses are
/// `action_msgs/GoalStatus`'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GoalStatus {
    pub goal_id: Uuid,
    pub stamp: Time,
    pub status: i8,
}

/// `action_msgs/GoalStatus` values.
pub mod status {
    pub const UNKNOWN: i8 = 0;
    pub const ACCEPTED: i8 = 1;
    pub const EXECUTING: i8 = 2;
    pub const CANCELING: i8 = 3;
    pub const SUCCEEDED: i8 = 4;
    pub const CANCELED: i8 = 5;
    pub const ABORTED: i8 = 6;

    /// Whether a goal in this status is over.
    pub fn is_terminal(s: i8) -> bool {
        matches!(s, SUCCEEDED | CANCELED | ABORTED)
    }
}

/// Writes `body` as one CDR message into `buf`.
fn message(
    buf: &mut [u8],
    body: impl FnOnce(&mut CdrWriter) -> Result<(), CdrError>,
) -> Result<&[u8], CdrError> {
    let mut w = CdrWriter::new(buf)?;
    body(&mut w)?;
    Ok(w.finish())
}

fn time(w: &mut CdrWriter, t: Time) -> Result<(), CdrError> {
    w.i32(t.sec)?;
    w.u32(t.nanosec)
}

fn header(w: &mut CdrWriter, stamp: Time, frame: &str) -> Result<(), CdrError> {
    time(w, stamp)?;
    w.string(frame)
}

fn pose(w: &mut CdrWriter, p: &Stamped) -> Result<(), CdrError> {
    for v in [p.x, p.y, p.z, p.q.x, p.q.y, p.q.z, p.q.w] {
        w.f64(v)?;
    }
    Ok(())
}

fn pose_stamped(w: &mut CdrWriter, p: &Stamped) -> Result<(), CdrError> {
    header(w, p.stamp, p.frame_id)?;
    pose(w, p)
}

fn read_time(r: &mut CdrReader) -> Result<Time, CdrError> {
    Ok(Time {
        sec: r.i32()?,
        nanosec: r.u32()?,
    })
}

fn read_pose<'a>(
    r: &mut CdrReader<'a>,
    stamp: Time,
    frame_id: &'a str,
    child: &'a str,
) -> Result<Stamped<'a>, CdrError> {
    let (x, y, z) = (r.f64()?, r.f64()?, r.f64()?);
    let q = Quat {
        x: r.f64()?,
        y: r.f64()?,
        z: r.f64()?,
        w: r.f64()?,
    };
    Ok(Stamped {
        stamp,
        frame_id,
        child,
        x,
        y,
        z,
        q,
    })
}

fn read_pose_stamped<'a>(r: &mut CdrReader<'a>) -> Result<Stamped<'a>, CdrError> {
    let stamp = read_time(r)?;
    let frame = r.string()?;
    read_pose(r, stamp, frame, "")
}

/// `NavigateToPose_SendGoal_Request`: the goal id, the goal pose, the
/// behaviour tree (empty: Nav2's default).
pub fn write_send_goal_request<'b>(
    buf: &'b mut [u8],
    goal_id: &Uuid,
    goal: &Stamped,
    behavior_tree: &str,
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.octets(goal_id)?;
        pose_stamped(w, goal)?;
        w.string(behavior_tree)
    })
}

/// Reads a `NavigateToPose_SendGoal_Request`: (goal id, pose, behaviour tree).
pub fn read_send_goal_request(data: &[u8]) -> Result<(Uuid, Stamped<'_>, &str), CdrError> {
    let mut r = CdrReader::new(data)?;
    let id = r.octets()?;
    let p = read_pose_stamped(&mut r)?;
    let bt = r.string()?;
    Ok((id, p, bt))
}

/// `NavigateToPose_SendGoal_Response`.
pub fn write_send_goal_response(
    buf: &mut [u8],
    accepted: bool,
    stamp: Time,
) -> Result<&[u8], CdrError> {
    message(buf, |w| {
        w.bool(accepted)?;
        time(w, stamp)
    })
}

/// Reads a `NavigateToPose_SendGoal_Response`: (accepted, stamp).
pub fn read_send_goal_response(data: &[u8]) -> Result<(bool, Time), CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok((r.bool()?, read_time(&mut r)?))
}

/// `NavigateToPose_GetResult_Request` (and any request that is a goal id only).
pub fn write_goal_id_request<'b>(buf: &'b mut [u8], goal_id: &Uuid) -> Result<&'b [u8], CdrError> {
    message(buf, |w| w.octets(goal_id))
}

/// Reads a `NavigateToPose_GetResult_Request`.
pub fn read_goal_id_request(data: &[u8]) -> Result<Uuid, CdrError> {
    CdrReader::new(data)?.octets()
}

/// `NavigateToPose_GetResult_Response` with Jazzy's result (error code and
/// message).
pub fn write_get_result_response<'b>(
    buf: &'b mut [u8],
    status: i8,
    error_code: u16,
    error_msg: &str,
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.i8(status)?;
        w.u16(error_code)?;
        w.string(error_msg)
    })
}

/// A goal's end: its status, and Nav2's error code and message when the
/// result carries them.
pub type GoalEnd<'a> = (i8, Option<(u16, &'a str)>);

/// Reads a `NavigateToPose_GetResult_Response`: the status, and Jazzy's
/// error code and message when the result has them (Humble's result is
/// empty: `None`).
pub fn read_get_result_response(data: &[u8]) -> Result<GoalEnd<'_>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let status = r.i8()?;
    let mut rest = r.clone();
    let error = match (rest.u16(), rest.string()) {
        (Ok(code), Ok(msg)) => Some((code, msg)),
        _ => None,
    };
    Ok((status, error))
}

/// `NavigateToPose_FeedbackMessage`.
#[allow(clippy::too_many_arguments)]
pub fn write_feedback<'b>(
    buf: &'b mut [u8],
    goal_id: &Uuid,
    current: &Stamped,
    navigation_time: Time,
    estimated_time_remaining: Time,
    number_of_recoveries: i16,
    distance_remaining: f32,
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.octets(goal_id)?;
        pose_stamped(w, current)?;
        time(w, navigation_time)?;
        time(w, estimated_time_remaining)?;
        w.i16(number_of_recoveries)?;
        w.f32(distance_remaining)
    })
}

/// Reads a `NavigateToPose_FeedbackMessage`: the goal id, `current_pose`
/// and `distance_remaining`.
pub fn read_feedback(data: &[u8]) -> Result<(Uuid, Stamped<'_>, f32), CdrError> {
    let mut r = CdrReader::new(data)?;
    let id = r.octets()?;
    let p = read_pose_stamped(&mut r)?;
    read_time(&mut r)?;
    read_time(&mut r)?;
    r.i16()?;
    Ok((id, p, r.f32()?))
}

/// `action_msgs/CancelGoal_Request` for one goal (stamp zero: that goal only).
pub fn write_cancel_request<'b>(
    buf: &'b mut [u8],
    goal_id: &Uuid,
    stamp: Time,
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.octets(goal_id)?;
        time(w, stamp)
    })
}

/// Reads an `action_msgs/CancelGoal_Request`: (goal id, stamp).
pub fn read_cancel_request(data: &[u8]) -> Result<(Uuid, Time), CdrError> {
    let mut r = CdrReader::new(data)?;
    Ok((r.octets()?, read_time(&mut r)?))
}

/// `action_msgs/CancelGoal_Response`: the return code and the goals
/// now canceling.
pub fn write_cancel_response<'b>(
    buf: &'b mut [u8],
    return_code: i8,
    canceling: &[(Uuid, Time)],
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.i8(return_code)?;
        w.count(canceling.len())?;
        for (id, stamp) in canceling {
            w.octets(id)?;
            time(w, *stamp)?;
        }
        Ok(())
    })
}

/// Reads an `action_msgs/CancelGoal_Response`: (return code, goals canceling).
pub fn read_cancel_response(data: &[u8]) -> Result<(i8, usize), CdrError> {
    let mut r = CdrReader::new(data)?;
    let code = r.i8()?;
    let n = r.count(24)?;
    Ok((code, n))
}

/// `action_msgs/GoalStatusArray`.
pub fn write_status_array<'b>(
    buf: &'b mut [u8],
    statuses: &[GoalStatus],
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.count(statuses.len())?;
        for s in statuses {
            w.octets(&s.goal_id)?;
            time(w, s.stamp)?;
            w.i8(s.status)?;
        }
        Ok(())
    })
}

/// Calls `f` for every entry of an `action_msgs/GoalStatusArray`.
pub fn for_each_status(data: &[u8], mut f: impl FnMut(GoalStatus)) -> Result<(), CdrError> {
    let mut r = CdrReader::new(data)?;
    let n = r.count(25)?;
    for _ in 0..n {
        let goal_id = r.octets()?;
        let stamp = read_time(&mut r)?;
        let status = r.i8()?;
        f(GoalStatus {
            goal_id,
            stamp,
            status,
        });
    }
    Ok(())
}

/// `tf2_msgs/TFMessage`.
pub fn write_tf<'b>(buf: &'b mut [u8], transforms: &[Stamped]) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        w.count(transforms.len())?;
        for t in transforms {
            header(w, t.stamp, t.frame_id)?;
            w.string(t.child)?;
            pose(w, t)?;
        }
        Ok(())
    })
}

/// Calls `f` for every transform of a `tf2_msgs/TFMessage` (`frame_id`:
/// the parent frame, `child`: the child frame).
pub fn for_each_transform<'a>(
    data: &'a [u8],
    mut f: impl FnMut(Stamped<'a>),
) -> Result<(), CdrError> {
    let mut r = CdrReader::new(data)?;
    // Smallest TransformStamped: stamp, two empty strings, seven f64.
    let n = r.count(8 + 5 + 5 + 56)?;
    for _ in 0..n {
        let stamp = read_time(&mut r)?;
        let parent = r.string()?;
        let child = r.string()?;
        f(read_pose(&mut r, stamp, parent, child)?);
    }
    Ok(())
}

/// `geometry_msgs/PoseStamped`.
pub fn write_pose_stamped<'b>(buf: &'b mut [u8], p: &Stamped) -> Result<&'b [u8], CdrError> {
    message(buf, |w| pose_stamped(w, p))
}

/// Reads a `geometry_msgs/PoseStamped`.
pub fn read_pose_stamped_msg(data: &[u8]) -> Result<Stamped<'_>, CdrError> {
    read_pose_stamped(&mut CdrReader::new(data)?)
}

/// `geometry_msgs/PoseWithCovarianceStamped` (what AMCL publishes).
pub fn write_pose_with_covariance<'b>(
    buf: &'b mut [u8],
    p: &Stamped,
    covariance: &[f64; 36],
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        pose_stamped(w, p)?;
        for v in covariance {
            w.f64(*v)?;
        }
        Ok(())
    })
}

/// Reads a `geometry_msgs/PoseWithCovarianceStamped` (the covariance is
/// skipped).
pub fn read_pose_with_covariance(data: &[u8]) -> Result<Stamped<'_>, CdrError> {
    let mut r = CdrReader::new(data)?;
    let p = read_pose_stamped(&mut r)?;
    r.skip_f64(36)?;
    Ok(p)
}

/// `nav_msgs/Odometry`: the pose (`frame_id` to `child`) and the twist in
/// the child frame (linear x, y, z; angular x, y, z).
pub fn write_odometry<'b>(
    buf: &'b mut [u8],
    p: &Stamped,
    pose_covariance: &[f64; 36],
    twist: [f64; 6],
    twist_covariance: &[f64; 36],
) -> Result<&'b [u8], CdrError> {
    message(buf, |w| {
        header(w, p.stamp, p.frame_id)?;
        w.string(p.child)?;
        pose(w, p)?;
        for v in pose_covariance {
            w.f64(*v)?;
        }
        for v in twist {
            w.f64(v)?;
        }
        for v in twist_covariance {
            w.f64(*v)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_survives_the_quaternion() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((Quat::from_yaw(yaw).yaw() - yaw).abs() < 1e-12);
        }
        assert_eq!(
            Time::from_secs(12.25),
            Time {
                sec: 12,
                nanosec: 250_000_000
            }
        );
        assert_eq!(Time::from_secs(f64::NAN), Time::default());
    }

    #[test]
    fn truncated_messages_are_errors() {
        let mut buf = [0u8; 256];
        let p = Stamped {
            stamp: Time::default(),
            frame_id: "map",
            child: "",
            x: 1.0,
            y: 2.0,
            z: 0.0,
            q: Quat::from_yaw(0.0),
        };
        let full = write_send_goal_request(&mut buf, &[7; 16], &p, "")
            .unwrap()
            .to_vec();
        for cut in 0..full.len() {
            assert!(read_send_goal_request(&full[..cut]).is_err(), "{cut}");
        }
        let (id, back, bt) = read_send_goal_request(&full).unwrap();
        assert_eq!((id, back, bt), ([7; 16], p, ""));
    }
}
