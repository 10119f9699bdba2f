//! The patrolling_sim `.graph` format: reader and writer.
//!
//! The file is a whitespace-separated token stream (the C++ reader uses
//! `fscanf`, so line breaks carry no meaning):
//!
//! ```text
//! N W H resolution offset_x offset_y          (header; legacy files omit the offsets)
//! id x y k  (neighbour direction cost) × k    (N records, ids 0..N-1 in order)
//! ```
//!
//! Coordinates are pixels; metres are `pixel × resolution + offset`, converted
//! here, once. The integer `cost` is read (it must be a number) and ignored:
//! edge lengths are Euclidean in metres, as in the MAGEC reference.
//!
//! Neighbour order follows the reference's networkx semantics: edges are
//! inserted record by record, each insertion appending to *both* ends' lists
//! unless already present. So node `i` first lists the earlier nodes that
//! named it, then its own list (skipping those already present). Parallel
//! edges (`example.graph` lists 8–12 twice) collapse into one.
//!
//! It works on bytes and text only and must not touch the file system: reading
//! a path, or a shipped map by name, is `shipped`'s, and the graph's checks are
//! the map's own (`validate`).

use nalgebra::Point2;
use proto::NodeId;

use super::{MAX_DEGREE, MAX_NODES, Map, StructureError, validate};

/// A `.graph` file that cannot be loaded: which file, which line, what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {kind}")]
pub struct ParseError {
    pub file: String,
    /// 1-based line number.
    pub line: usize,
    pub kind: ParseErrorKind,
}

/// What is wrong with a `.graph` file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParseErrorKind {
    #[error("the file is not text (invalid UTF-8)")]
    NotText,
    #[error("the file ends where {expected} was expected")]
    MissingToken { expected: &'static str },
    #[error("{what} must be a number, found {token:?}")]
    NotANumber { what: &'static str, token: String },
    #[error("{what} must be a whole number ≥ 0, found {token:?}")]
    NotAnInteger { what: &'static str, token: String },
    #[error("the node count {count} is outside 1..={MAX_NODES}")]
    NodeCount { count: u64 },
    #[error(
        "the resolution must be a positive number of metres per pixel (within f32's normal range), found {value}"
    )]
    Resolution { value: f64 },
    #[error("expected the record of node {expected}, found node id {found}")]
    NodeOutOfOrder { expected: usize, found: u64 },
    #[error("node {node} declares {count} neighbours, more than the limit of {MAX_DEGREE}")]
    TooManyNeighbours { node: usize, count: u64 },
    #[error("unexpected {token:?} after the last node record")]
    TrailingData { token: String },
    #[error("{0}")]
    Structure(StructureError),
}

#[derive(Clone, Copy)]
struct Token<'a> {
    text: &'a str,
    line: usize,
}

struct Tokens<'a> {
    file: &'a str,
    items: Vec<Token<'a>>,
    pos: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(file: &'a str, text: &'a str) -> Tokens<'a> {
        let mut items = Vec::new();
        let mut last_line = 1;
        for (i, line) in text.lines().enumerate() {
            last_line = i + 1;
            items.extend(line.split_whitespace().map(|t| Token {
                text: t,
                line: i + 1,
            }));
        }
        Tokens {
            file,
            items,
            pos: 0,
            last_line,
        }
    }

    fn error(&self, line: usize, kind: ParseErrorKind) -> ParseError {
        ParseError {
            file: self.file.to_string(),
            line,
            kind,
        }
    }

    fn next(&mut self, expected: &'static str) -> Result<Token<'a>, ParseError> {
        let t = self.items.get(self.pos).copied();
        self.pos += 1;
        t.ok_or_else(|| self.error(self.last_line, ParseErrorKind::MissingToken { expected }))
    }

    fn number(&mut self, what: &'static str) -> Result<(f64, usize), ParseError> {
        let t = self.next(what)?;
        match t.text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok((v, t.line)),
            _ => Err(self.error(t.line, not_a(what, t.text, false))),
        }
    }

    fn integer(&mut self, what: &'static str) -> Result<(u64, usize), ParseError> {
        let t = self.next(what)?;
        t.text
            .parse::<u64>()
            .map(|v| (v, t.line))
            .map_err(|_| self.error(t.line, not_a(what, t.text, true)))
    }
}

fn not_a(what: &'static str, token: &str, integer: bool) -> ParseErrorKind {
    let token: String = token.chars().take(40).collect();
    if integer {
        ParseErrorKind::NotAnInteger { what, token }
    } else {
        ParseErrorKind::NotANumber { what, token }
    }
}

/// One neighbour entry as written in the file.
struct Entry {
    neighbour: u64,
    line: usize,
}

struct Records {
    resolution: f64,
    nodes: Vec<Record>,
}

struct Record {
    line: usize,
    position: Point2<f32>,
    entries: Vec<Entry>,
}

/// Parses a `.graph` file. `file` names it in errors; the map takes its name
/// from the file stem. Never panics, whatever the bytes.
pub fn parse_graph(file: &str, bytes: &[u8]) -> Result<Map, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = 1 + bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count();
        ParseError {
            file: file.to_string(),
            line,
            kind: ParseErrorKind::NotText,
        }
    })?;
    // Current files have six header numbers; files from before 2016 have four
    // (no offsets). Try the current layout first and report its error.
    let records = match read_records(file, text, true) {
        Ok(r) => r,
        Err(first) => read_records(file, text, false).map_err(|_| first)?,
    };
    build(file, records)
}

fn read_records(file: &str, text: &str, with_offsets: bool) -> Result<Records, ParseError> {
    let mut t = Tokens::new(file, text);
    let (count, count_line) = t.integer("the node count")?;
    if count == 0 || count > MAX_NODES as u64 {
        return Err(t.error(count_line, ParseErrorKind::NodeCount { count }));
    }
    t.number("the map width in pixels")?;
    t.number("the map height in pixels")?;
    let (resolution, res_line) = t.number("the resolution (metres per pixel)")?;
    // The map keeps it as an f32, which must not round it to 0 or ∞.
    if resolution <= 0.0 || !(resolution as f32).is_normal() {
        return Err(t.error(res_line, ParseErrorKind::Resolution { value: resolution }));
    }
    let (offset_x, offset_y) = if with_offsets {
        (
            t.number("the x offset in metres")?.0,
            t.number("the y offset in metres")?.0,
        )
    } else {
        (0.0, 0.0)
    };
    let mut records = Vec::with_capacity(count as usize);
    for expected in 0..count as usize {
        let (id, line) = t.integer("a node id")?;
        if id != expected as u64 {
            return Err(t.error(
                line,
                ParseErrorKind::NodeOutOfOrder {
                    expected,
                    found: id,
                },
            ));
        }
        let x = t.number("the node's x pixel coordinate")?.0;
        let y = t.number("the node's y pixel coordinate")?.0;
        let (k, k_line) = t.integer("the node's neighbour count")?;
        if k > MAX_DEGREE as u64 {
            return Err(t.error(
                k_line,
                ParseErrorKind::TooManyNeighbours {
                    node: expected,
                    count: k,
                },
            ));
        }
        let mut entries = Vec::with_capacity(k as usize);
        for _ in 0..k {
            let (neighbour, line) = t.integer("a neighbour id")?;
            t.next("a neighbour direction (N, NE, …)")?;
            t.number("an edge cost")?;
            entries.push(Entry { neighbour, line });
        }
        let position = Point2::new(
            (x * resolution + offset_x) as f32,
            (y * resolution + offset_y) as f32,
        );
        records.push(Record {
            line,
            position,
            entries,
        });
    }
    if let Some(extra) = t.items.get(t.pos) {
        let token = extra.text.chars().take(40).collect();
        return Err(t.error(extra.line, ParseErrorKind::TrailingData { token }));
    }
    Ok(Records {
        resolution,
        nodes: records,
    })
}

fn build(file: &str, records: Records) -> Result<Map, ParseError> {
    let resolution = records.resolution as f32;
    let records = records.nodes;
    let n = records.len();
    let err = |line: usize, e: StructureError| ParseError {
        file: file.to_string(),
        line,
        kind: ParseErrorKind::Structure(e),
    };
    // Per-entry checks first, so the error names the offending entry's line.
    for (u, r) in records.iter().enumerate() {
        for e in &r.entries {
            let v = e.neighbour as usize;
            if e.neighbour >= n as u64 {
                return Err(err(
                    e.line,
                    StructureError::UnknownNeighbour {
                        node: u,
                        neighbour: e.neighbour.min(usize::MAX as u64) as usize,
                    },
                ));
            }
            if v == u {
                return Err(err(e.line, StructureError::SelfLoop { node: u }));
            }
            if !records[v].entries.iter().any(|b| b.neighbour == u as u64) {
                return Err(err(
                    e.line,
                    StructureError::OneSidedEdge {
                        node: u,
                        neighbour: v,
                    },
                ));
            }
        }
    }
    // networkx insertion order (see the module docs).
    let mut neighbours: Vec<Vec<NodeId>> = vec![Vec::new(); n];
    for (a, r) in records.iter().enumerate() {
        for e in &r.entries {
            let b = e.neighbour as usize;
            if !neighbours[a].contains(&(b as NodeId)) {
                neighbours[a].push(b as NodeId);
            }
            if !neighbours[b].contains(&(a as NodeId)) {
                neighbours[b].push(a as NodeId);
            }
        }
    }
    let positions: Vec<_> = records.iter().map(|r| r.position).collect();
    validate(&positions, &neighbours).map_err(|e| {
        let node = match &e {
            StructureError::DegreeTooHigh { node, .. }
            | StructureError::ZeroLengthEdge { node, .. }
            | StructureError::Disconnected { node }
            | StructureError::BadPosition { node }
            | StructureError::SelfLoop { node }
            | StructureError::UnknownNeighbour { node, .. }
            | StructureError::OneSidedEdge { node, .. } => *node,
            StructureError::Empty | StructureError::TooManyNodes { .. } => 0,
        };
        err(records.get(node).map_or(1, |r| r.line), e)
    })?;
    let name = std::path::Path::new(file)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or(file);
    Map::new(name, positions, &neighbours)
        .map(|m| m.with_resolution(resolution))
        .map_err(|e| err(1, e))
}

/// Writes `map` in the `.graph` format, readable by this reader and by the
/// stricter line-based Python reader of the reference (integer pixels, one
/// token per line), at the map's own resolution: a loaded map comes back
/// exactly, a generated one quantised to its resolution (1 cm by default).
/// Costs are the Euclidean lengths in pixels.
pub fn to_graph_format(map: &Map) -> String {
    use std::fmt::Write;
    let res = map.resolution_m_per_px();
    let px = |v: f32| (f64::from(v) / f64::from(res)).round();
    // Pixel coordinates are integers unless an offset made them fractional
    // (ctcv); then they are written with three decimals, which this reader
    // takes and the strict Python one does not.
    let coord = |v: f32| {
        let p = f64::from(v) / f64::from(res);
        if (p - p.round()).abs() < 1e-3 {
            whole(p.round())
        } else {
            format!("{p:.3}")
        }
    };
    let max = |of: fn(&Point2<f32>) -> f32| {
        map.positions()
            .iter()
            .map(|p| px(of(p)))
            .fold(0.0, f64::max)
    };
    let (max_x, max_y) = (max(|p| p.x), max(|p| p.y));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}\n{}\n{}\n{res}\n0\n0",
        map.node_count(),
        whole(max_x + 1.0),
        whole(max_y + 1.0)
    );
    for u in 0..map.node_count() as NodeId {
        let p = map.position(u);
        let _ = writeln!(
            s,
            "\n{u}\n{}\n{}\n{}",
            coord(p.x),
            coord(p.y),
            map.degree(u)
        );
        for (&v, &len) in map.neighbours(u).iter().zip(map.neighbour_lengths(u)) {
            let d = map.position(v) - p;
            let _ = writeln!(s, "{v}\n{}\n{}", compass(d.x, d.y), whole(px(len)));
        }
    }
    s
}

/// A whole number of pixels as the file writes it: every digit, however
/// large (a valid map may lie 10²⁵ pixels out, past any integer type), and
/// no sign on zero.
fn whole(p: f64) -> String {
    format!("{}", p + 0.0)
}

/// Compass label of a direction (the format's informative `dir` field; y grows north).
fn compass(dx: f32, dy: f32) -> &'static str {
    const LABELS: [&str; 8] = ["E", "NE", "N", "NW", "W", "SW", "S", "SE"];
    let octant = (dy.atan2(dx) / std::f32::consts::FRAC_PI_4).round() as i32;
    LABELS[octant.rem_euclid(8) as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRIANGLE: &str = "3\n100\n100\n0.5\n1\n2\n\n0\n0\n0\n2\n1\nE\n10\n2\nN\n10\n\n1\n10\n0\n2\n0\nW\n10\n2\nNW\n14\n\n2\n0\n10\n2\n1\nSE\n14\n0\nS\n10\n";

    fn kind(text: &str) -> (usize, ParseErrorKind) {
        let e = parse_graph("t.graph", text.as_bytes()).unwrap_err();
        assert_eq!(e.file, "t.graph");
        (e.line, e.kind)
    }

    #[test]
    fn reads_metres_and_neighbour_order() {
        let m = parse_graph("maps/tri.graph", TRIANGLE.as_bytes()).unwrap();
        assert_eq!(m.name(), "tri");
        assert_eq!(m.position(1), Point2::new(6.0, 2.0));
        assert_eq!(m.position(2), Point2::new(1.0, 7.0));
        // Node 2 is named by nodes 0 and 1 before its own record: order 0, 1.
        assert_eq!(m.neighbours(2), &[0, 1]);
        // Node 1 lists 0 then 2 and was named by 0 first: order 0, 2.
        assert_eq!(m.neighbours(1), &[0, 2]);
        assert!((m.edge_length(0, 1).unwrap() - 5.0).abs() < 1e-6);
    }

    #[test]
    fn insertion_order_differs_from_listed_order() {
        // Node 2 lists 1 before 0, but node 0 named it first: order is 0, 1.
        let text = "3 0 0 1 0 0  0 0 0 1 2 E 1  1 5 0 1 2 E 1  2 9 9 2 1 N 1 0 N 1";
        let m = parse_graph("t.graph", text.as_bytes()).unwrap();
        assert_eq!(m.neighbours(2), &[0, 1]);
    }

    #[test]
    fn legacy_header_without_offsets() {
        let text = "2 10 10 1  0 0 0 1 1 E 3  1 3 4 1 0 W 3";
        let m = parse_graph("t.graph", text.as_bytes()).unwrap();
        assert_eq!(m.position(1), Point2::new(3.0, 4.0));
    }

    #[test]
    fn errors_name_the_line_and_problem() {
        let (line, k) = kind("3\n100\n100\n0.5\n1\n2\n\n0\n0\n0\n2\n1\nE\n10\n2\nN\n");
        assert!(matches!(k, ParseErrorKind::MissingToken { .. }), "{k:?}");
        assert_eq!(line, 16);
        let (line, k) = kind(&TRIANGLE.replacen("\n10\n0\n2", "\nten\n0\n2", 1));
        assert!(matches!(k, ParseErrorKind::NotANumber { .. }), "{k:?}");
        assert_eq!(line, 20);
        let (line, k) = kind(&TRIANGLE.replacen("1\nE\n10", "7\nE\n10", 1));
        assert_eq!(
            k,
            ParseErrorKind::Structure(StructureError::UnknownNeighbour {
                node: 0,
                neighbour: 7
            })
        );
        assert_eq!(line, 12);
        let (_, k) = kind("1 0 0 1 0 0  0 0 0 16");
        assert_eq!(k, ParseErrorKind::TooManyNeighbours { node: 0, count: 16 });
        // Node 0 lists 2, but node 2 does not list 0.
        let (line, k) =
            kind("3 0 0 1 0 0  0 0 0 2 1 E 1 2 E 1  1 5 0 2 0 W 1 2 N 1  2 9 9 1 1 N 1");
        assert_eq!(
            k,
            ParseErrorKind::Structure(StructureError::OneSidedEdge {
                node: 0,
                neighbour: 2
            })
        );
        assert_eq!(line, 1);
        let (_, k) =
            kind("4 0 0 1 0 0  0 0 0 1 1 E 1  1 5 0 1 0 W 1  2 9 9 1 3 N 1  3 9 20 1 2 S 1");
        assert_eq!(
            k,
            ParseErrorKind::Structure(StructureError::Disconnected { node: 2 })
        );
        let (_, k) = kind("2 0 0 1 0 0  1 0 0 0  0 0 0 0");
        assert_eq!(
            k,
            ParseErrorKind::NodeOutOfOrder {
                expected: 0,
                found: 1
            }
        );
        let (_, k) = kind("0 0 0 1 0 0");
        assert_eq!(k, ParseErrorKind::NodeCount { count: 0 });
        let (_, k) = kind(&format!("{TRIANGLE} 9"));
        assert!(matches!(k, ParseErrorKind::TrailingData { .. }));
        let e = parse_graph("t.graph", b"3\n\xff\xfe").unwrap_err();
        assert_eq!((e.line, e.kind), (2, ParseErrorKind::NotText));
        let text = format!("{}", parse_graph("t.graph", b"x").unwrap_err());
        assert!(
            text.starts_with("t.graph:1: the node count must be"),
            "{text}"
        );
    }

    #[test]
    fn resolution_must_survive_as_f32() {
        // 1e-50 m/px is positive as f64 but 0 as f32: every pixel would be
        // at the origin, every length 0 px (found by review of the fuzz
        // target's invariants; fuzz/regressions/map_parse/).
        for res in ["1e-50", "1e-40", "1e39"] {
            let text = format!("2 0 0 {res} 0 0  0 0 0 1 1 E 1  1 1e48 0 1 0 W 1");
            let (_, k) = kind(&text);
            assert!(
                matches!(k, ParseErrorKind::Resolution { .. }),
                "{res}: {k:?}"
            );
        }
    }

    #[test]
    fn writer_takes_coordinates_past_i64() {
        // A node 10²⁵ px out: the writer used to convert pixels to i64
        // (saturating) and add 1 for the width, which overflowed (cargo
        // fuzz, map_parse; fuzz/regressions/map_parse/).
        let text = "2 0 0 1e-16 0 0  0 0 0 1 1 E 1  1 1e25 0 1 0 W 1";
        let m = parse_graph("t.graph", text.as_bytes()).unwrap();
        let written = to_graph_format(&m);
        let back = parse_graph("t.graph", written.as_bytes()).unwrap();
        assert_eq!(back.position(1), m.position(1), "{written}");
        assert!(written.lines().nth(1).unwrap().len() > 20, "{written}");
    }

    #[test]
    fn coordinates_are_bounded() {
        // 10²⁵ m: the f32 edge length (a squared norm) would be infinite.
        let (line, k) = kind("2 0 0 1 0 0  0 0 0 1 1 E 1  1 1e25 0 1 0 W 1");
        assert_eq!(
            (line, k),
            (
                1,
                ParseErrorKind::Structure(StructureError::BadPosition { node: 1 })
            )
        );
    }

    #[test]
    fn writer_round_trips() {
        let m = parse_graph("t.graph", TRIANGLE.as_bytes()).unwrap();
        let text = to_graph_format(&m);
        let back = parse_graph("t.graph", text.as_bytes()).unwrap();
        assert_eq!(back.node_count(), 3);
        for u in 0..3 {
            assert_eq!(back.neighbours(u), m.neighbours(u));
            assert!((back.position(u) - m.position(u)).norm() < 0.01);
        }
    }
}
