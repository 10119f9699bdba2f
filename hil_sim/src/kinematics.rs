//! The kinematic robot model of the software-in-the-loop harness.
//!
//! The event-driven world in [`crate::world`] moves robots along edges at a
//! constant speed, which is exact and fast but hides what a real base does:
//! it has to turn towards its goal, it cannot change speed instantly, and the
//! pose its localisation reports is not quite the true one. This module is the
//! model the SIL harness drives instead: a unicycle (position, heading, forward
//! speed) with speed, turn-rate and acceleration limits, a goal tolerance and
//! Gaussian pose noise, advanced in fixed time steps.
//!
//! Units are SI throughout: metres, seconds, radians. Headings are measured
//! anticlockwise from the +x axis and kept in (-π, π].
//!
//! It moves one body towards a point; it must not know the graph, nodes or
//! visits (the SIL's robots give it their goals and count the visits) and owns
//! no random stream (the caller passes its own).

use std::f32::consts::PI;

use nalgebra::{Point2, Vector2};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

/// Distances below this are "at the goal": the bearing to a point this close
/// is numerically meaningless, so the robot neither turns nor moves for it.
const AT_GOAL_M: f32 = 1e-6;

/// Why a set of [`KinematicLimits`] cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// A limit is zero, negative, infinite or NaN. A zero limit would freeze
    /// the robot (or, for the tolerance, make goals unreachable in floating
    /// point), so every limit must be strictly positive and finite.
    #[error("{field} must be finite and greater than 0, got {value}")]
    NotPositive { field: &'static str, value: f32 },
}

/// What the robot base can do.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct KinematicLimits {
    /// Top forward speed, m/s. The robot never reverses.
    pub max_speed_mps: f32,
    /// Top turn rate, rad/s, either way.
    pub max_turn_rate_rps: f32,
    /// Top acceleration and deceleration, m/s².
    pub max_accel_mps2: f32,
    /// A goal counts as reached within this distance, metres.
    pub goal_tolerance_m: f32,
}

impl KinematicLimits {
    /// Limits for a base with top speed `speed_mps` and the harness's default
    /// figures for the rest: 1.5 rad/s turn rate, 0.5 m/s² acceleration,
    /// 0.3 m goal tolerance (what a small differential-drive base such as a
    /// TurtleBot manages; the patrol speed of the reference runs, 0.52 m/s,
    /// is then reached in about a second).
    pub fn for_speed(speed_mps: f32) -> KinematicLimits {
        KinematicLimits {
            max_speed_mps: speed_mps,
            max_turn_rate_rps: 1.5,
            max_accel_mps2: 0.5,
            goal_tolerance_m: 0.3,
        }
    }

    /// Checks every limit is finite and strictly positive; the error names
    /// the first field that is not.
    pub fn validate(&self) -> Result<(), KinematicsError> {
        let fields = [
            ("max_speed_mps", self.max_speed_mps),
            ("max_turn_rate_rps", self.max_turn_rate_rps),
            ("max_accel_mps2", self.max_accel_mps2),
            ("goal_tolerance_m", self.goal_tolerance_m),
        ];
        for (field, value) in fields {
            if !value.is_finite() || value <= 0.0 {
                return Err(KinematicsError::NotPositive { field, value });
            }
        }
        Ok(())
    }
}

/// How far a localisation system's reported pose strays from the truth:
/// independent zero-mean Gaussian errors on x, y and the heading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseNoise {
    /// Standard deviation of each position coordinate, metres.
    pub position_sd_m: f32,
    /// Standard deviation of the heading, radians.
    pub heading_sd_rad: f32,
}

impl Default for PoseNoise {
    /// 2 cm and 0.01 rad (about 0.6°): the order of what AMCL on a good map
    /// reports for an indoor robot.
    fn default() -> Self {
        PoseNoise {
            position_sd_m: 0.02,
            heading_sd_rad: 0.01,
        }
    }
}

/// The true state of one robot base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Unicycle {
    /// Metres, in the map frame.
    pub position: Point2<f32>,
    /// Radians, anticlockwise from +x, in (-π, π].
    pub heading_rad: f32,
    /// Forward speed, m/s, never negative.
    pub speed_mps: f32,
}

impl Unicycle {
    /// A robot at rest at `position`, facing `heading_rad` (wrapped to
    /// (-π, π]).
    pub fn at(position: Point2<f32>, heading_rad: f32) -> Unicycle {
        Unicycle {
            position,
            heading_rad: wrap_angle(heading_rad),
            speed_mps: 0.0,
        }
    }

    /// Advances `dt` seconds towards `goal` (None = brake to a stop along
    /// the current heading) and returns the distance travelled, metres.
    ///
    /// In order:
    /// 1. turn towards the goal by at most `max_turn_rate · dt`;
    /// 2. command a speed: `max_speed` times the cosine of the heading error
    ///    left after the turn, clamped to ≥ 0 (so a robot facing away turns
    ///    on the spot instead of driving off), and no more than the speed
    ///    from which it can still stop at the goal;
    /// 3. move the actual speed towards the command by at most
    ///    `max_accel · dt`;
    /// 4. move `speed · dt` along the new heading (explicit Euler: the speed
    ///    that was reached is the one held over the step).
    ///
    /// The stopping speed is the discrete form of `v ≤ √(2 a d)`:
    /// `v = −a·dt/2 + √((a·dt/2)² + 2 a d)`, the largest speed from which
    /// braking by `a·dt` per step covers at most `d`. The continuous formula
    /// asks for slightly more than `a·dt` of braking per step, so with the
    /// acceleration clamp the robot would always arrive a little too fast.
    ///
    /// The robot never overshoots the goal point: if the step is at least
    /// as long as the distance to the goal, it lands on the goal and the
    /// distance to it is what it travelled. It keeps the speed it had; with
    /// nothing left to travel, the next steps brake it to rest on the spot.
    ///
    /// A `dt` that is not a positive finite number changes nothing and
    /// travels 0 m.
    pub fn step(&mut self, goal: Option<Point2<f32>>, limits: &KinematicLimits, dt: f32) -> f32 {
        if !dt.is_finite() || dt <= 0.0 {
            return 0.0;
        }
        let accel_step = limits.max_accel_mps2 * dt;
        let (command, to_goal) = match goal {
            None => (0.0, None),
            Some(goal) => {
                let offset = goal - self.position;
                let distance = offset.norm();
                if distance < AT_GOAL_M {
                    (0.0, Some(distance))
                } else {
                    let bearing = offset.y.atan2(offset.x);
                    let error = wrap_angle(bearing - self.heading_rad);
                    let max_turn = limits.max_turn_rate_rps * dt;
                    let turn = error.clamp(-max_turn, max_turn);
                    self.heading_rad = wrap_angle(self.heading_rad + turn);
                    let aligned = (error - turn).cos().max(0.0);
                    let half = accel_step / 2.0;
                    let stopping =
                        (half * half + 2.0 * limits.max_accel_mps2 * distance).sqrt() - half;
                    let command = (limits.max_speed_mps * aligned).min(stopping);
                    (command, Some(distance))
                }
            }
        };
        self.speed_mps = command
            .clamp(self.speed_mps - accel_step, self.speed_mps + accel_step)
            .max(0.0);
        let length = self.speed_mps * dt;
        match (goal, to_goal) {
            (Some(goal), Some(distance)) if length >= distance => {
                self.position = goal;
                distance
            }
            _ => {
                let direction = Vector2::new(self.heading_rad.cos(), self.heading_rad.sin());
                self.position += direction * length;
                length
            }
        }
    }

    /// Whether the robot is within the goal tolerance of `goal`.
    pub fn reached(&self, goal: Point2<f32>, limits: &KinematicLimits) -> bool {
        (goal - self.position).norm() <= limits.goal_tolerance_m
    }

    /// The pose a localisation system would report: the true pose plus
    /// independent Gaussian noise on x, y and the heading, drawn from `rng`
    /// (seeded by the caller, so a run's noise is reproducible and separate
    /// from its other random streams). The heading is wrapped to (-π, π].
    /// A negative standard deviation acts as its absolute value.
    pub fn measured(&self, noise: &PoseNoise, rng: &mut ChaCha8Rng) -> (Point2<f32>, f32) {
        let dx: f32 = rng.sample(StandardNormal);
        let dy: f32 = rng.sample(StandardNormal);
        let dh: f32 = rng.sample(StandardNormal);
        let position = self.position + Vector2::new(dx, dy) * noise.position_sd_m;
        let heading = wrap_angle(self.heading_rad + dh * noise.heading_sd_rad);
        (position, heading)
    }
}

/// `angle` wrapped to (-π, π]. Non-finite input stays non-finite.
fn wrap_angle(angle: f32) -> f32 {
    // rem_euclid gives [0, 2π] (2π itself when a tiny negative rounds up);
    // both ends fold correctly below.
    let r = angle.rem_euclid(2.0 * PI);
    if r > PI { r - 2.0 * PI } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    const DT: f32 = 0.05;

    fn limits() -> KinematicLimits {
        KinematicLimits::for_speed(0.52)
    }

    /// Steps towards `goal` until the robot sits on it at rest (or `max_s`
    /// runs out), checking the limits on every step; returns the time taken
    /// and the total distance travelled.
    fn drive(
        robot: &mut Unicycle,
        goal: Point2<f32>,
        limits: &KinematicLimits,
        max_s: f32,
    ) -> (f32, f32) {
        let mut t = 0.0;
        let mut travelled = 0.0;
        while t < max_s {
            let before = *robot;
            let d = robot.step(Some(goal), limits, DT);
            t += DT;
            travelled += d;
            assert!(d >= 0.0);
            assert!(robot.speed_mps >= 0.0);
            assert!(
                robot.speed_mps <= limits.max_speed_mps + 1e-6,
                "speed {}",
                robot.speed_mps
            );
            let dv = (robot.speed_mps - before.speed_mps).abs();
            assert!(dv <= limits.max_accel_mps2 * DT + 1e-5, "speed change {dv}");
            let turn = wrap_angle(robot.heading_rad - before.heading_rad).abs();
            assert!(turn <= limits.max_turn_rate_rps * DT + 1e-5, "turn {turn}");
            assert!(
                robot.heading_rad > -PI && robot.heading_rad <= PI,
                "heading {}",
                robot.heading_rad
            );
            // Never further from the goal than the step allows, never past it.
            assert!((robot.position - before.position).norm() <= d + 1e-5);
            if robot.position == goal && robot.speed_mps == 0.0 {
                break;
            }
        }
        (t, travelled)
    }

    #[test]
    fn reaches_a_goal_and_stops_within_tolerance() {
        let limits = limits();
        let goal = Point2::new(6.0, 8.0); // 10 m away, off the initial heading
        let mut robot = Unicycle::at(Point2::origin(), 0.0);
        let (t, travelled) = drive(&mut robot, goal, &limits, 120.0);
        assert!(t < 120.0, "did not arrive");
        assert!(robot.reached(goal, &limits));
        assert_eq!(robot.speed_mps, 0.0);
        assert!(travelled >= 10.0 - 1e-3, "travelled {travelled}");
        // Staying put once there.
        let d = robot.step(Some(goal), &limits, DT);
        assert_eq!(d, 0.0);
        assert_eq!(robot.position, goal);
    }

    #[test]
    fn reached_uses_the_tolerance() {
        let limits = limits();
        let robot = Unicycle::at(Point2::new(0.0, 0.29), 0.0);
        assert!(robot.reached(Point2::origin(), &limits));
        assert!(!robot.reached(Point2::new(0.0, -0.02), &limits));
    }

    #[test]
    fn a_robot_facing_away_turns_on_the_spot_first() {
        let limits = limits();
        let goal = Point2::new(5.0, 0.0);
        let mut robot = Unicycle::at(Point2::origin(), PI);
        // Beyond 90° of error the commanded speed is 0; it takes about
        // (π/2) / 1.5 s ≈ 1.05 s of turning to get inside it.
        for _ in 0..20 {
            let d = robot.step(Some(goal), &limits, DT);
            assert_eq!(d, 0.0);
            assert_eq!(robot.position, Point2::origin());
        }
        let (t, _) = drive(&mut robot, goal, &limits, 60.0);
        assert!(t < 60.0);
        assert_eq!(robot.position, goal);
    }

    #[test]
    fn braking_without_a_goal_stops_along_the_heading() {
        let limits = limits();
        let mut robot = Unicycle {
            position: Point2::origin(),
            heading_rad: PI / 2.0,
            speed_mps: 0.5,
        };
        let mut travelled = 0.0;
        for _ in 0..100 {
            travelled += robot.step(None, &limits, DT);
        }
        assert_eq!(robot.speed_mps, 0.0);
        assert!(robot.position.x.abs() < 1e-5);
        assert!((robot.position.y - travelled).abs() < 1e-4);
        // v²/2a = 0.25 m, less v·dt/2: the first step already brakes.
        assert!((travelled - 0.2375).abs() < 1e-4, "travelled {travelled}");
    }

    #[test]
    fn straight_edge_travel_time_matches_the_acceleration_profile() {
        let limits = limits();
        let (v, a, length) = (limits.max_speed_mps, limits.max_accel_mps2, 20.0);
        // Accelerating to v and braking from it each take v/a seconds and
        // cover v²/2a metres, half the distance cruising at v would in that
        // time, so the overhead over length/v is v/a.
        let expected = length / v + v / a;
        let goal = Point2::new(length, 0.0);
        let mut robot = Unicycle::at(Point2::origin(), 0.0);
        let (t, travelled) = drive(&mut robot, goal, &limits, 100.0);
        assert_eq!(robot.position, goal);
        assert!((travelled - length).abs() < 1e-3, "travelled {travelled}");
        let relative = (t - expected).abs() / expected;
        assert!(relative < 0.05, "took {t} s, expected about {expected} s");
    }

    #[test]
    fn measured_poses_are_reproducible_and_have_the_configured_spread() {
        let robot = Unicycle::at(Point2::new(3.0, -2.0), 3.135);
        let noise = PoseNoise::default();
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..1000)
                .map(|_| robot.measured(&noise, &mut rng))
                .collect::<Vec<_>>()
        };
        let a = draw(7);
        assert_eq!(a, draw(7));
        assert_ne!(a, draw(8));

        let sd = |errors: &[f32]| {
            let n = errors.len() as f32;
            let mean = errors.iter().sum::<f32>() / n;
            (errors.iter().map(|e| (e - mean).powi(2)).sum::<f32>() / (n - 1.0)).sqrt()
        };
        let ex: Vec<f32> = a.iter().map(|(p, _)| p.x - robot.position.x).collect();
        let ey: Vec<f32> = a.iter().map(|(p, _)| p.y - robot.position.y).collect();
        let eh: Vec<f32> = a
            .iter()
            .map(|(_, h)| wrap_angle(h - robot.heading_rad))
            .collect();
        for (name, errors, want) in [
            ("x", &ex, noise.position_sd_m),
            ("y", &ey, noise.position_sd_m),
            ("heading", &eh, noise.heading_sd_rad),
        ] {
            let got = sd(errors);
            assert!(
                (got - want).abs() <= 0.15 * want,
                "{name}: sd {got}, want {want}"
            );
        }
        // Heading 3.135 plus noise crosses π: the report must still be wrapped.
        assert!(a.iter().all(|(_, h)| *h > -PI && *h <= PI));
        assert!(a.iter().any(|(_, h)| *h < 0.0));
    }

    #[test]
    fn validate_names_the_bad_field() {
        assert_eq!(limits().validate(), Ok(()));
        let mut l = limits();
        l.max_speed_mps = 0.0;
        let err = l.validate().unwrap_err();
        assert!(matches!(
            err,
            KinematicsError::NotPositive {
                field: "max_speed_mps",
                ..
            }
        ));
        assert!(err.to_string().contains("max_speed_mps"), "{err}");

        let mut l = limits();
        l.max_turn_rate_rps = f32::NAN;
        let err = l.validate().unwrap_err();
        assert!(err.to_string().contains("max_turn_rate_rps"), "{err}");

        let mut l = limits();
        l.max_accel_mps2 = -1.0;
        assert!(
            l.validate()
                .unwrap_err()
                .to_string()
                .contains("max_accel_mps2")
        );

        let mut l = limits();
        l.goal_tolerance_m = f32::INFINITY;
        assert!(
            l.validate()
                .unwrap_err()
                .to_string()
                .contains("goal_tolerance_m")
        );
    }

    #[test]
    fn headings_wrap_to_the_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-6);
        assert!((wrap_angle(-7.0 * PI / 2.0) - PI / 2.0).abs() < 1e-5);
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(Unicycle::at(Point2::origin(), -PI).heading_rad, PI);
    }

    #[test]
    fn a_non_positive_step_changes_nothing() {
        let limits = limits();
        let mut robot = Unicycle::at(Point2::origin(), 0.0);
        let before = robot;
        for dt in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert_eq!(robot.step(Some(Point2::new(1.0, 0.0)), &limits, dt), 0.0);
            assert_eq!(robot, before);
        }
    }
}
