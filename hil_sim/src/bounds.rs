//! Reference figures for a map and a fleet size, in the time-averaged
//! idleness the experiments plot (`anchors.md` §1.2):
//!
//! - the **ideal cyclic figure**: `r` robots spaced evenly along the optimal
//!   closed walk at speed `v`, in steady state, computed exactly from the walk
//!   (dead-end nodes are passed twice per lap, so a node's gaps are uneven);
//! - the **lower bound** no strategy can beat: a node whose mean gap is `ḡ`
//!   has time-averaged idleness ≥ `ḡ/2`, every arrival at node `n` costs at
//!   least its shortest edge `d_n`, and the team covers at most `r·v` metres
//!   per second, so `AI ≥ (Σ_n √d_n)² / (2·N·r·v)`.
//!
//! It computes from the map and the walk alone: it must not run a patrol or
//! read results (the experiment's report sets the bounds beside the measured
//! figures).

use std::collections::HashMap;

use firmware_agent::map::{self, Map};
use firmware_agent::tour::{DEFAULT_RESTARTS, FLEET_TOUR_SEED, Tour};
use serde::Serialize;

/// The two figures for one fleet size, seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Bounds {
    pub robots: usize,
    /// Steady-state time-averaged idleness of the ideal cyclic strategy.
    pub cyclic_s: f64,
    /// Lower bound on the time-averaged idleness of any strategy.
    pub lower_bound_s: f64,
}

/// Both figures for `robots` robots at `speed_mps` on `map`, whose optimal
/// walk is `tour`. `None` for an empty fleet, a non-positive speed or a walk
/// of length zero (a one-node map), where neither is defined.
pub fn bounds(map: &Map, tour: &Tour, robots: usize, speed_mps: f64) -> Option<Bounds> {
    if robots == 0 || speed_mps.is_nan() || speed_mps <= 0.0 || tour.length_m() <= 0.0 {
        return None;
    }
    Some(Bounds {
        robots,
        cyclic_s: cyclic_idleness_s(map, tour, robots, speed_mps),
        lower_bound_s: lower_bound_s(map, robots, speed_mps),
    })
}

/// Bounds for many settings: each map is loaded and its tour solved once.
#[derive(Default)]
pub struct BoundsCache {
    maps: HashMap<String, Option<(Map, Tour)>>,
}

impl BoundsCache {
    /// The bounds for `robots` at `speed_mps` on the map `name` (shipped
    /// name or path); `None` where the map does not load or they are not
    /// defined.
    pub fn get(&mut self, name: &str, robots: usize, speed_mps: f64) -> Option<Bounds> {
        let entry = self.maps.entry(name.to_string()).or_insert_with(|| {
            let m = map::load(name).ok()?;
            let tour = Tour::solve(&m, DEFAULT_RESTARTS, FLEET_TOUR_SEED);
            Some((m, tour))
        });
        let (m, tour) = entry.as_ref()?;
        bounds(m, tour, robots, speed_mps)
    }
}

/// With `r` robots spaced `L/r` apart on a walk of length `L`, each node's
/// visits repeat with period `P = L/r`, at its walk offsets taken modulo `P`.
/// A node with gaps `g_i` over the period has time-averaged idleness
/// `Σ g_i² / (2P)`.
fn cyclic_idleness_s(map: &Map, tour: &Tour, robots: usize, speed_mps: f64) -> f64 {
    let period = tour.length_m() / robots as f64;
    let mut phases: Vec<Vec<f64>> = vec![Vec::new(); map.node_count()];
    for (i, &u) in tour.walk().iter().enumerate() {
        phases[u as usize].push(tour.offset_m(i).rem_euclid(period));
    }
    let total: f64 = phases
        .iter_mut()
        .map(|q| {
            if q.is_empty() {
                // Not on the walk (cannot happen for a connected map): never visited.
                return f64::INFINITY;
            }
            q.sort_by(f64::total_cmp);
            let wrap = q[0] + period - q[q.len() - 1];
            let squares: f64 =
                q.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() + wrap * wrap;
            squares / (2.0 * period)
        })
        .sum();
    total / map.node_count() as f64 / speed_mps
}

fn lower_bound_s(map: &Map, robots: usize, speed_mps: f64) -> f64 {
    let n = map.node_count();
    let root_sum: f64 = (0..n)
        .filter_map(|u| {
            map.neighbour_lengths(u as proto::NodeId)
                .iter()
                .copied()
                .reduce(f32::min)
        })
        .map(|d| (d as f64).sqrt())
        .sum();
    root_sum * root_sum / (2.0 * n as f64 * robots as f64 * speed_mps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::map::shipped;

    /// `anchors.md` §1.2, Cumberland at 0.52 m/s: the table's cyclic and
    /// lower-bound columns (computed there independently, to 0.1 s).
    #[test]
    fn cumberland_matches_the_reference_table() {
        let map = shipped("cumberland").unwrap();
        let tour = Tour::solve(&map, DEFAULT_RESTARTS, FLEET_TOUR_SEED);
        for (r, cyclic, lb) in [
            (1, 321.0, 163.5),
            (2, 154.1, 81.8),
            (4, 73.7, 40.9),
            (6, 47.9, 27.3),
            (8, 36.6, 20.4),
            (12, 23.7, 13.6),
        ] {
            let b = bounds(&map, &tour, r, 0.52).unwrap();
            assert!(
                (b.cyclic_s - cyclic).abs() < 0.06,
                "{r} robots: cyclic {}",
                b.cyclic_s
            );
            assert!(
                (b.lower_bound_s - lb).abs() < 0.06,
                "{r} robots: bound {}",
                b.lower_bound_s
            );
        }
    }

    #[test]
    fn undefined_cases_give_none() {
        let map = shipped("grid").unwrap();
        let tour = Tour::solve(&map, 4, 0);
        assert!(bounds(&map, &tour, 0, 0.52).is_none());
        assert!(bounds(&map, &tour, 2, 0.0).is_none());
        assert!(bounds(&map, &tour, 2, f64::NAN).is_none());
        let mut cache = BoundsCache::default();
        assert!(cache.get("no-such-map", 2, 0.52).is_none());
        assert_eq!(
            cache.get("grid", 2, 0.52),
            bounds(
                &map,
                &Tour::solve(&map, DEFAULT_RESTARTS, FLEET_TOUR_SEED),
                2,
                0.52
            )
        );
    }
}
