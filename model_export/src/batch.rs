//! A batch of observations for the actor: several graphs laid side by side as
//! one disconnected graph (rows and edges concatenated, indices shifted), the
//! way graph networks batch. Host-side data; the model turns it into tensors.
//!
//! It must not build observations (`firmware_agent::observation` does) nor
//! check their indices: `model::validate_batch` checks a batch before the
//! networks run it.

use firmware_agent::map::MAX_DEGREE;
use firmware_agent::observation::{EDGE_FEATURES, NODE_FEATURES, Observation};

/// Observations of `graphs` decisions, concatenated.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObsBatch {
    pub graphs: usize,
    /// Total rows (all graphs).
    pub nodes: usize,
    /// `nodes × NODE_FEATURES`.
    pub node_features: Vec<f32>,
    /// Edge endpoints as rows of the whole batch.
    pub edge_source: Vec<i64>,
    pub edge_target: Vec<i64>,
    /// `edges × EDGE_FEATURES`.
    pub edge_features: Vec<f32>,
    /// `graphs × MAX_DEGREE` rows of the action targets (batch rows; padding
    /// slots point at the graph's first row and are masked).
    pub action_rows: Vec<i64>,
    /// `graphs × MAX_DEGREE`.
    pub action_mask: Vec<bool>,
}

impl ObsBatch {
    pub fn new() -> ObsBatch {
        ObsBatch::default()
    }

    /// Appends one observation as the next graph.
    pub fn push(&mut self, obs: &Observation) {
        let base = self.nodes as i64;
        self.node_features
            .extend_from_slice(&obs.node_features[..obs.nodes * NODE_FEATURES]);
        self.edge_source
            .extend(obs.edge_source[..obs.edges].iter().map(|s| s + base));
        self.edge_target
            .extend(obs.edge_target[..obs.edges].iter().map(|t| t + base));
        self.edge_features
            .extend_from_slice(&obs.edge_features[..obs.edges * EDGE_FEATURES]);
        for a in 0..MAX_DEGREE {
            self.action_rows.push(base + obs.action_rows[a]);
            self.action_mask.push(obs.action_mask[a]);
        }
        self.nodes += obs.nodes;
        self.graphs += 1;
    }

    /// Appends every graph of `other`.
    pub fn extend(&mut self, other: &ObsBatch) {
        let base = self.nodes as i64;
        self.node_features.extend_from_slice(&other.node_features);
        self.edge_source
            .extend(other.edge_source.iter().map(|s| s + base));
        self.edge_target
            .extend(other.edge_target.iter().map(|t| t + base));
        self.edge_features.extend_from_slice(&other.edge_features);
        self.action_rows
            .extend(other.action_rows.iter().map(|r| r + base));
        self.action_mask.extend_from_slice(&other.action_mask);
        self.nodes += other.nodes;
        self.graphs += other.graphs;
    }

    /// Number of directed edges.
    pub fn edges(&self) -> usize {
        self.edge_source.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_agent::belief::Belief;
    use firmware_agent::map::shipped;
    use firmware_agent::observation::ObservationLimits;

    #[test]
    fn graphs_are_shifted_into_one() {
        let m = shipped("cumberland").unwrap();
        let b = Belief::new(40);
        let mut o = Observation::new(ObservationLimits::default());
        let mut batch = ObsBatch::new();
        o.build(&m, &b, 1.0, 2, &[true; 40], &[]).unwrap();
        batch.push(&o);
        let (n0, e0) = (o.nodes, o.edges);
        o.build(&m, &b, 1.0, 5, &[true; 40], &[]).unwrap();
        batch.push(&o);
        assert_eq!(
            (batch.graphs, batch.nodes, batch.edges()),
            (2, n0 + o.nodes, e0 + o.edges)
        );
        assert_eq!(batch.edge_source[e0], o.edge_source[0] + n0 as i64);
        assert_eq!(batch.action_rows[MAX_DEGREE], n0 as i64 + o.action_rows[0]);
        let mut twice = batch.clone();
        twice.extend(&batch);
        assert_eq!(twice.graphs, 4);
        let last = batch.edges() - 1;
        assert_eq!(
            twice.edge_target[batch.edges() + last],
            batch.edge_target[last] + batch.nodes as i64
        );
        assert_eq!(
            twice.edge_target[batch.edges()],
            batch.edge_target[0] + batch.nodes as i64
        );
    }
}
