//! The faults of the simulated Nav2 (`hil-sim sil --nav2-fault`): what each
//! does is described in the parent module.
//!
//! It owns the faults' syntax and which are in force at a time; it must not
//! apply one: the server's handlers and the parent's step do, from `Active`.

use std::str::FromStr;

use proto::AgentId;
use serde::Serialize;

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Nav2FaultKind {
    Reject,
    Abort,
    SlowResult,
    NoAttachment,
    WrongHash,
    RouterDown,
}

impl Nav2FaultKind {
    pub const ALL: [Nav2FaultKind; 6] = [
        Nav2FaultKind::Reject,
        Nav2FaultKind::Abort,
        Nav2FaultKind::SlowResult,
        Nav2FaultKind::NoAttachment,
        Nav2FaultKind::WrongHash,
        Nav2FaultKind::RouterDown,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Nav2FaultKind::Reject => "reject",
            Nav2FaultKind::Abort => "abort",
            Nav2FaultKind::SlowResult => "slow-result",
            Nav2FaultKind::NoAttachment => "no-attachment",
            Nav2FaultKind::WrongHash => "wrong-hash",
            Nav2FaultKind::RouterDown => "router-down",
        }
    }
}

/// One fault window: `KIND@FROM:FOR` (all robots) or `KIND@FROM:FOR:ROBOT`,
/// simulated seconds, e.g. `reject@100:40` or `router-down@200:30:1`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Nav2Fault {
    pub kind: Nav2FaultKind,
    pub from_s: f64,
    pub for_s: f64,
    pub robot: Option<AgentId>,
}

impl Nav2Fault {
    pub(super) fn active(&self, robot: AgentId, t: f64) -> bool {
        self.robot.is_none_or(|r| r == robot) && t >= self.from_s && t < self.from_s + self.for_s
    }
}

impl FromStr for Nav2Fault {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let form = "KIND@FROM:FOR[:ROBOT] in simulated seconds, e.g. reject@100:40";
        let (kind, rest) = s
            .split_once('@')
            .ok_or_else(|| format!("{s:?}: expected {form}"))?;
        let kind = Nav2FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == kind)
            .ok_or_else(|| {
                let names: Vec<_> = Nav2FaultKind::ALL.iter().map(|k| k.name()).collect();
                format!(
                    "{s:?}: unknown fault {kind:?} (one of {})",
                    names.join(", ")
                )
            })?;
        let parts: Vec<&str> = rest.split(':').collect();
        let num = |p: &str, what: &str| -> Result<f64, String> {
            p.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("{s:?}: {what} {p:?} is not a time in seconds ({form})"))
        };
        let (from_s, for_s, robot) = match parts.as_slice() {
            [a, b] => (num(a, "FROM")?, num(b, "FOR")?, None),
            [a, b, r] => (
                num(a, "FROM")?,
                num(b, "FOR")?,
                Some(
                    r.parse::<AgentId>()
                        .map_err(|_| format!("{s:?}: ROBOT {r:?} is not a robot id"))?,
                ),
            ),
            _ => return Err(format!("{s:?}: expected {form}")),
        };
        Ok(Nav2Fault {
            kind,
            from_s,
            for_s,
            robot,
        })
    }
}

/// The faults in force at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Active {
    pub(super) reject: bool,
    pub(super) abort: bool,
    pub(super) slow: bool,
    pub(super) no_attachment: bool,
    pub(super) wrong_hash: bool,
    pub(super) router_down: bool,
}

impl Active {
    /// The faults of `faults` in force for `robot` at `t`.
    pub(super) fn at(faults: &[Nav2Fault], robot: AgentId, t: f64) -> Active {
        let mut a = Active::default();
        for f in faults.iter().filter(|f| f.active(robot, t)) {
            match f.kind {
                Nav2FaultKind::Reject => a.reject = true,
                Nav2FaultKind::Abort => a.abort = true,
                Nav2FaultKind::SlowResult => a.slow = true,
                Nav2FaultKind::NoAttachment => a.no_attachment = true,
                Nav2FaultKind::WrongHash => a.wrong_hash = true,
                Nav2FaultKind::RouterDown => a.router_down = true,
            }
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_windows_parse_and_bad_ones_say_what_is_wrong() {
        let f: Nav2Fault = "router-down@200:30:1".parse().unwrap();
        assert_eq!(
            f,
            Nav2Fault {
                kind: Nav2FaultKind::RouterDown,
                from_s: 200.0,
                for_s: 30.0,
                robot: Some(1),
            }
        );
        for k in Nav2FaultKind::ALL {
            let f: Nav2Fault = format!("{}@1:2", k.name()).parse().unwrap();
            assert_eq!((f.kind, f.robot), (k, None));
        }
        for (bad, says) in [
            ("reject", "expected KIND@FROM:FOR"),
            ("explode@1:2", "unknown fault \"explode\""),
            ("reject@-1:2", "FROM \"-1\""),
            ("reject@1:inf", "FOR \"inf\""),
            ("reject@1:2:x", "ROBOT \"x\""),
            ("reject@1:2:3:4", "expected KIND@FROM:FOR"),
        ] {
            let e = bad.parse::<Nav2Fault>().unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_window_is_in_force_from_its_start_for_its_length_for_its_robots() {
        let faults = [
            "reject@10:5".parse::<Nav2Fault>().unwrap(),
            "abort@12:10:1".parse().unwrap(),
        ];
        assert_eq!(Active::at(&faults, 0, 9.9), Active::default());
        let a = Active::at(&faults, 0, 12.0);
        assert!(a.reject && !a.abort);
        let b = Active::at(&faults, 1, 12.0);
        assert!(b.reject && b.abort);
        assert_eq!(Active::at(&faults, 0, 15.0), Active::default());
        assert!(Active::at(&faults, 1, 21.9).abort && !Active::at(&faults, 1, 22.0).abort);
    }
}
