//! The robot's pose in the map frame, from what a Nav2 robot publishes:
//! TF first (`map → odom` from the localiser composed with `odom →
//! base_link` from odometry; a direct `map → base_link` works too), then
//! AMCL's `amcl_pose` and the action feedback's `current_pose` as
//! fallbacks while TF is missing or stale. Planar: x, y and yaw.
//!
//! Why this order: AMCL publishes `amcl_pose` only when its filter updates
//! (sparse, and only where AMCL is the localiser), the feedback only while
//! a goal runs; TF's odometry part comes at the controller's rate whatever
//! localiser is used. Stamps are not compared across transforms (no TF
//! buffer): the latest of each is composed, which at patrol speeds is
//! within centimetres of a time-exact lookup.
//!
//! It owns the latest pose of each source; it must not decode messages (`msgs`
//! does, and the loop hands it poses with their wall time) nor judge arrival:
//! the agent does, from the pose.

use crate::robot_status::PoseSource;

/// A planar pose: metres and radians in the frame it was given in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

impl Pose2 {
    /// `self ∘ child`: the child pose expressed in this pose's parent frame.
    pub fn compose(&self, child: &Pose2) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 {
            x: self.x + c * child.x - s * child.y,
            y: self.y + s * child.x + c * child.y,
            yaw: wrap(self.yaw + child.yaw),
        }
    }

    /// `self⁻¹`.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 {
            x: -(c * self.x + s * self.y),
            y: s * self.x - c * self.y,
            yaw: wrap(-self.yaw),
        }
    }
}

/// An angle in (−π, π].
pub fn wrap(a: f64) -> f64 {
    let t = a.rem_euclid(std::f64::consts::TAU);
    if t > std::f64::consts::PI {
        t - std::f64::consts::TAU
    } else {
        t
    }
}

/// The frame names (`robot.frames` in the configuration).
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frames {
    /// The fixed frame the patrol graph's coordinates are in.
    #[serde(default = "map")]
    pub map: String,
    #[serde(default = "odom")]
    pub odom: String,
    #[serde(default = "base")]
    pub base: String,
}

fn map() -> String {
    "map".to_owned()
}
fn odom() -> String {
    "odom".to_owned()
}
fn base() -> String {
    "base_link".to_owned()
}

impl Default for Frames {
    fn default() -> Self {
        Frames {
            map: map(),
            odom: odom(),
            base: base(),
        }
    }
}

/// TF frame ids may carry tf1's leading `/`.
fn same_frame(a: &str, b: &str) -> bool {
    a.trim_start_matches('/') == b.trim_start_matches('/')
}

/// The latest of each source, with the wall time it came.
#[derive(Clone, Debug)]
pub struct PoseEstimator {
    frames: Frames,
    map_odom: Option<Pose2>,
    odom_base: Option<(Pose2, f64)>,
    map_base: Option<(Pose2, f64)>,
    amcl: Option<(Pose2, f64)>,
    feedback: Option<(Pose2, f64)>,
    /// Poses in a frame other than the map frame, ignored.
    pub wrong_frame: u64,
}

impl PoseEstimator {
    pub fn new(frames: Frames) -> PoseEstimator {
        PoseEstimator {
            frames,
            map_odom: None,
            odom_base: None,
            map_base: None,
            amcl: None,
            feedback: None,
            wrong_frame: 0,
        }
    }

    /// One transform of a TF message; returns whether it was one of ours.
    pub fn on_transform(&mut self, parent: &str, child: &str, p: Pose2, wall: f64) -> bool {
        let f = &self.frames;
        if same_frame(parent, &f.map) && same_frame(child, &f.odom) {
            self.map_odom = Some(p);
        } else if same_frame(parent, &f.odom) && same_frame(child, &f.base) {
            self.odom_base = Some((p, wall));
        } else if same_frame(parent, &f.map) && same_frame(child, &f.base) {
            self.map_base = Some((p, wall));
        } else {
            return false;
        }
        true
    }

    fn in_map(&mut self, frame: &str) -> bool {
        let ok = same_frame(frame, &self.frames.map);
        if !ok {
            self.wrong_frame += 1;
        }
        ok
    }

    /// AMCL's pose (must be in the map frame).
    pub fn on_amcl(&mut self, frame: &str, p: Pose2, wall: f64) {
        if self.in_map(frame) {
            self.amcl = Some((p, wall));
        }
    }

    /// The action feedback's `current_pose` (must be in the map frame).
    pub fn on_feedback(&mut self, frame: &str, p: Pose2, wall: f64) {
        if self.in_map(frame) {
            self.feedback = Some((p, wall));
        }
    }

    /// The best pose no older than `max_age_s` (wall seconds), and its
    /// source.
    pub fn best(&self, wall: f64, max_age_s: f64) -> Option<(Pose2, PoseSource, f64)> {
        let fresh = |s: Option<(Pose2, f64)>| s.filter(|(_, t)| wall - t <= max_age_s);
        let tf = match (self.map_odom, fresh(self.odom_base), fresh(self.map_base)) {
            (_, _, Some((p, t))) => Some((p, t)),
            (Some(mo), Some((ob, t)), None) => Some((mo.compose(&ob), t)),
            _ => None,
        };
        if let Some((p, t)) = tf {
            return Some((p, PoseSource::Tf, t));
        }
        if let Some((p, t)) = fresh(self.feedback) {
            return Some((p, PoseSource::Feedback, t));
        }
        fresh(self.amcl).map(|(p, t)| (p, PoseSource::AmclPose, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tf_composes_map_odom_and_odom_base() {
        let mut e = PoseEstimator::new(Frames::default());
        let mo = Pose2 {
            x: 1.5,
            y: -2.0,
            yaw: 0.2,
        };
        let truth = Pose2 {
            x: 20.0,
            y: 7.0,
            yaw: -1.0,
        };
        let ob = mo.inverse().compose(&truth);
        assert!(e.on_transform("map", "odom", mo, 0.0));
        assert!(e.on_transform("/odom", "base_link", ob, 0.0));
        assert!(!e.on_transform("base_link", "laser", ob, 0.0));
        let (p, src, _) = e.best(0.5, 1.0).unwrap();
        assert_eq!(src, PoseSource::Tf);
        assert!((p.x - truth.x).abs() < 1e-9 && (p.y - truth.y).abs() < 1e-9);
        assert!((p.yaw - truth.yaw).abs() < 1e-9);
        // Stale TF: the feedback, then AMCL.
        e.on_amcl("map", truth, 5.0);
        assert_eq!(e.best(5.5, 1.0).unwrap().1, PoseSource::AmclPose);
        e.on_feedback("map", truth, 5.2);
        assert_eq!(e.best(5.5, 1.0).unwrap().1, PoseSource::Feedback);
        e.on_feedback("odom", truth, 5.3);
        assert_eq!(e.wrong_frame, 1);
        assert!(e.best(100.0, 1.0).is_none());
    }
}
