//! The one colour scale of idleness, shared by the live scene and the PNG
//! snapshot: green at 0 s through yellow to red at the scale's top and above.
//! A fixed top (not the run's worst) so that colours mean the same seconds in
//! every frame of a run and between runs.
//!
//! It maps seconds to colours only; it must not take its top from a run's
//! figures: the top is fixed before the run (`--idleness-scale-s`, default
//! `DEFAULT_SCALE_MAX_S`).

/// Idleness to colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IdlenessScale {
    /// Seconds drawn as full red (and anything above).
    pub max_s: f64,
}

/// The default top of the scale, seconds.
pub const DEFAULT_SCALE_MAX_S: f64 = 300.0;

impl Default for IdlenessScale {
    fn default() -> Self {
        IdlenessScale {
            max_s: DEFAULT_SCALE_MAX_S,
        }
    }
}

impl IdlenessScale {
    /// A scale topping out at `max_s`; `None` unless finite and positive.
    pub fn new(max_s: f64) -> Option<IdlenessScale> {
        (max_s.is_finite() && max_s > 0.0).then_some(IdlenessScale { max_s })
    }

    /// Red, green, blue in 0..=1.
    pub fn rgb(&self, idleness_s: f64) -> (f64, f64, f64) {
        let f = if idleness_s.is_finite() {
            (idleness_s / self.max_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        if f < 0.5 {
            (0.1 + 1.7 * f, 0.7 + 0.2 * f, 0.2 - 0.2 * f)
        } else {
            let g = 1.0 - f;
            (0.95, 0.2 + 1.2 * g, 0.2 * g)
        }
    }

    /// The legend's text.
    pub fn legend(&self) -> String {
        format!(
            "idleness: green 0 s → yellow {:.0} s → red ≥ {:.0} s",
            self.max_s / 2.0,
            self.max_s
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_runs_green_to_red_and_saturates() {
        let s = IdlenessScale::new(100.0).unwrap();
        let (r0, g0, _) = s.rgb(0.0);
        let (r1, g1, _) = s.rgb(100.0);
        assert!(g0 > r0 && r1 > g1);
        assert_eq!(s.rgb(100.0), s.rgb(1e9));
        assert_eq!(s.rgb(f64::NAN), s.rgb(1e9));
        assert!(s.rgb(-5.0) == s.rgb(0.0));
        // Continuous at the midpoint.
        let (a, b) = (s.rgb(49.999), s.rgb(50.0));
        assert!((a.0 - b.0).abs() < 1e-3 && (a.1 - b.1).abs() < 1e-3);
        assert!(IdlenessScale::new(0.0).is_none() && IdlenessScale::new(f64::INFINITY).is_none());
    }
}
