//! The standard maps shipped in `maps/`, compiled into the binary so an agent
//! or the simulator can load them by name wherever it runs, and the reference's
//! initial poses (`maps/initial_poses.txt`).
//!
//! It owns the names, the embedded texts and reading a path's bytes; it must
//! not parse a graph itself (`format` does) nor write maps (`hil-sim generate`
//! does, with `to_graph_format`).

use nalgebra::Point2;

use super::{Map, ParseError, parse_graph};

/// Names of the shipped maps (`maps/<name>.graph`), in listing order.
pub const SHIPPED_MAPS: &[&str] = &[
    "cumberland",
    "example",
    "grid",
    "DIAG_labs",
    "ctcv",
    "1r5",
    "move_base_arena",
    "4nodes",
];

/// Large generated maps (`hil-sim generate`, commands in
/// `maps/PROVENANCE.md`), test maps for the generalisation suite: loaded by
/// name like the standard maps, listed apart from them.
pub const SYNTHETIC_MAPS: &[&str] = &["office-120", "random-160", "lattice-200"];

const FILES: &[(&str, &str)] = &[
    (
        "office-120",
        include_str!("../../../maps/synthetic/office-120.graph"),
    ),
    (
        "random-160",
        include_str!("../../../maps/synthetic/random-160.graph"),
    ),
    (
        "lattice-200",
        include_str!("../../../maps/synthetic/lattice-200.graph"),
    ),
    ("cumberland", include_str!("../../../maps/cumberland.graph")),
    ("example", include_str!("../../../maps/example.graph")),
    ("grid", include_str!("../../../maps/grid.graph")),
    ("DIAG_labs", include_str!("../../../maps/DIAG_labs.graph")),
    ("ctcv", include_str!("../../../maps/ctcv.graph")),
    ("1r5", include_str!("../../../maps/1r5.graph")),
    (
        "move_base_arena",
        include_str!("../../../maps/move_base_arena.graph"),
    ),
    ("4nodes", include_str!("../../../maps/4nodes.graph")),
];

const INITIAL_POSES: &str = include_str!("../../../maps/initial_poses.txt");

/// Why a map could not be loaded by name or path.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("unknown map {name:?}: shipped maps are {}; or give a path to a .graph file", SHIPPED_MAPS.join(", "))]
    Unknown { name: String },
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Parse(#[from] ParseError),
}

/// A shipped map by name, if there is one of that name.
pub fn shipped(name: &str) -> Option<Map> {
    let (_, text) = FILES.iter().find(|(n, _)| *n == name)?;
    // The shipped files are validated by the tests; a failure here is a build defect.
    Some(parse_graph(&format!("maps/{name}.graph"), text.as_bytes()).expect("shipped map is valid"))
}

/// Loads a map given a shipped name or a path to a `.graph` file.
pub fn load(name_or_path: &str) -> Result<Map, LoadError> {
    if let Some(m) = shipped(name_or_path) {
        return Ok(m);
    }
    let looks_like_path = name_or_path.contains('/') || name_or_path.ends_with(".graph");
    if !looks_like_path {
        return Err(LoadError::Unknown {
            name: name_or_path.to_string(),
        });
    }
    let bytes = std::fs::read(name_or_path).map_err(|source| LoadError::Io {
        path: name_or_path.to_string(),
        source,
    })?;
    Ok(parse_graph(name_or_path, &bytes)?)
}

/// The reference's initial poses (metres) for `map` with `agents` robots
/// (key `<map>_<agents>` in `initial_poses.txt`), if listed.
pub fn initial_poses(map: &str, agents: usize) -> Option<Vec<Point2<f32>>> {
    let key = format!("{map}_{agents}");
    let line = INITIAL_POSES.lines().find_map(|l| {
        let (k, v) = l.split_once(':')?;
        (k.trim() == key).then_some(v)
    })?;
    let numbers: Vec<f32> = line
        .trim()
        .trim_start_matches('[')
        .trim_end_matches(']')
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .ok()?;
    if numbers.len() != 2 * agents {
        return None;
    }
    Some(numbers.chunks(2).map(|c| Point2::new(c[0], c[1])).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Node/edge counts, total edge length (m) and resolution-derived facts
    /// from `patrolling_sim.md` §2.2 and `anchors.md` §1.2.
    #[test]
    fn shipped_maps_load_with_the_documented_statistics() {
        let expected = [
            ("cumberland", 40, 44),
            ("example", 29, 34),
            ("grid", 25, 40),
            ("DIAG_labs", 27, 26),
            ("ctcv", 18, 17),
            ("1r5", 12, 11),
            ("move_base_arena", 14, 22),
            ("4nodes", 4, 3),
        ];
        assert_eq!(expected.len(), SHIPPED_MAPS.len());
        for (name, nodes, edges) in expected {
            let m = shipped(name).unwrap();
            assert_eq!((m.node_count(), m.edge_count()), (nodes, edges), "{name}");
        }
        let c = shipped("cumberland").unwrap();
        assert!(
            (c.total_edge_length() - 242.7).abs() < 0.1,
            "{}",
            c.total_edge_length()
        );
        assert!((c.diameter() - 66.7).abs() < 0.1, "{}", c.diameter());
        let g = shipped("grid").unwrap();
        assert!((g.total_edge_length() - 228.0).abs() < 0.1);
        let e = shipped("example").unwrap();
        assert!((e.total_edge_length() - 232.3).abs() < 0.1);
    }

    #[test]
    fn cumberland_neighbour_order_follows_the_file() {
        let c = shipped("cumberland").unwrap();
        // Node 2's record lists 0, 1, 4 (see maps/cumberland.graph); 0 and 1
        // named it earlier, so the order is 0, 1, 4.
        assert_eq!(c.neighbours(2), &[0, 1, 4]);
        assert_eq!(c.neighbours(0), &[2]);
    }

    #[test]
    fn initial_poses_are_read() {
        let p = initial_poses("cumberland", 6).unwrap();
        assert_eq!(p.len(), 6);
        assert_eq!(p[0], Point2::new(38.625, 16.5));
        assert!(initial_poses("cumberland", 7).is_none());
        assert!(initial_poses("nowhere", 1).is_none());
    }

    #[test]
    fn unknown_names_and_missing_files_are_errors() {
        assert!(matches!(load("atlantis"), Err(LoadError::Unknown { .. })));
        assert!(matches!(
            load("/nonexistent/x.graph"),
            Err(LoadError::Io { .. })
        ));
        assert_eq!(load("grid").unwrap().node_count(), 25);
    }
}
