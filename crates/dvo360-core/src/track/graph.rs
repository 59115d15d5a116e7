//! The patch graph: edges `(i, j, k)` with their hidden states, the neighbour links of docs/pipeline.md §6.2 and the
//! SoftAgg groups.
//!
//! One edge type, [`Edge`], runs from here through the update operator ([`EdgeGraph::from_edges`]) to the
//! bundle adjustment ([`crate::ba::Observations`]). The graph numbers keyframes as the tracker does (live
//! keyframes `0..n`) and patches as `i · M + m`; the optimisation stage hands the bundle adjustment the same
//! edges shifted to the window it optimises.

use crate::Result;
use crate::ba::Edge;
use crate::net::EdgeGraph;

/// Edges and their per-edge hidden state, in insertion order (the reference's `ii`, `jj`, `kk`, `net`).
#[derive(Clone, Debug, Default)]
pub struct PatchGraph {
    edges: Vec<Edge>,
    /// Hidden state, `len · hidden` values.
    net: Vec<f32>,
    hidden: usize,
    /// The update operator's view of `edges`, built on first use after the edges last changed.
    structure: Option<EdgeGraph>,
}

impl PatchGraph {
    /// An empty graph with hidden states of width `hidden`.
    #[must_use]
    pub fn new(hidden: usize) -> Self {
        Self {
            hidden,
            ..Self::default()
        }
    }

    /// Number of edges.
    #[must_use]
    pub fn len(&self) -> usize {
        self.edges.len()
    }

    /// Whether there are no edges.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.edges.is_empty()
    }

    /// The edges, in insertion order.
    #[must_use]
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The hidden states, `len · hidden` values in edge order.
    #[must_use]
    pub fn net(&self) -> &[f32] {
        &self.net
    }

    /// Replaces the hidden states with the update operator's new ones (`len · hidden` values).
    pub fn set_net(&mut self, net: &[f32]) {
        self.net.copy_from_slice(net);
    }

    /// The hidden states and the neighbours and groupings of the edges (§6.2, §6.3): the update operator's
    /// graph inputs. The structure is rebuilt only after the edges changed.
    pub fn update_inputs(&mut self) -> Result<(&[f32], &EdgeGraph)> {
        let structure = match &mut self.structure {
            Some(structure) => structure,
            empty => empty.insert(EdgeGraph::from_edges(&self.edges)?),
        };
        Ok((&self.net, structure))
    }

    /// Appends the edges `k × j` for `k` in `patches` and `j` in `targets` (k-major), with zero hidden states;
    /// the source of patch `k` is `k / patches_per_frame`.
    pub fn add(
        &mut self,
        patches: std::ops::Range<usize>,
        targets: std::ops::Range<usize>,
        patches_per_frame: usize,
    ) {
        for k in patches {
            for j in targets.clone() {
                self.edges.push(Edge {
                    source: index(k / patches_per_frame),
                    target: index(j),
                    patch: index(k),
                });
            }
        }
        self.net.resize(self.edges.len() * self.hidden, 0.0);
        self.structure = None;
    }

    /// Keeps the edges for which `keep(i, j, k)` holds, with their hidden states, in order.
    pub fn retain(&mut self, mut keep: impl FnMut(usize, usize, usize) -> bool) {
        let mut w = 0;
        for r in 0..self.len() {
            let e = self.edges[r];
            if keep(e.source as usize, e.target as usize, e.patch as usize) {
                if w != r {
                    self.edges[w] = e;
                    self.net
                        .copy_within(r * self.hidden..(r + 1) * self.hidden, w * self.hidden);
                }
                w += 1;
            }
        }
        if w != self.edges.len() {
            self.structure = None;
        }
        self.edges.truncate(w);
        self.net.truncate(w * self.hidden);
    }

    /// Removes keyframe `k`: drops its edges and renumbers later keyframes and their patches down by one.
    pub fn remove_keyframe(&mut self, k: usize, patches_per_frame: usize) {
        self.retain(|i, j, _| i != k && j != k);
        let k = index(k);
        let m = index(patches_per_frame);
        for e in &mut self.edges {
            if e.source > k {
                e.source -= 1;
                e.patch -= m;
            }
            if e.target > k {
                e.target -= 1;
            }
        }
        self.structure = None;
    }
}

/// A keyframe or patch number as an edge stores it. The tracker's numbers stay far below `u32::MAX`: live
/// keyframes times patches per frame.
fn index(value: usize) -> u32 {
    u32::try_from(value).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column(g: &PatchGraph, field: fn(&Edge) -> u32) -> Vec<u32> {
        g.edges().iter().map(field).collect()
    }

    #[test]
    fn removing_a_keyframe_renumbers_the_rest() {
        let m = 2;
        let mut g = PatchGraph::new(1);
        g.add(0..6, 0..3, m);
        let net: Vec<f32> = (0..g.len()).map(|e| e as f32).collect();
        g.set_net(&net);
        g.remove_keyframe(1, m);
        // Patches 2, 3 (keyframe 1) and target 1 are gone; keyframe 2 became 1.
        assert_eq!(g.len(), 4 * 2);
        assert!(g.edges().iter().all(|e| e.source < 2 && e.target < 2));
        assert_eq!(column(&g, |e| e.patch), vec![0, 0, 1, 1, 2, 2, 3, 3]);
        assert_eq!(column(&g, |e| e.target), vec![0, 1, 0, 1, 0, 1, 0, 1]);
        // Hidden states travel with their edges: edge (k 4, j 2) was number 4·3 + 2.
        assert_eq!(g.net()[5], 14.0);
    }

    #[test]
    fn the_structure_follows_every_change_of_the_edges() {
        let m = 2;
        let mut g = PatchGraph::new(1);
        g.add(0..4, 0..2, m);
        assert_eq!(g.update_inputs().unwrap().1.edges(), 8);
        g.add(4..6, 0..3, m);
        assert_eq!(g.update_inputs().unwrap().1.edges(), 14);
        g.retain(|i, _, _| i != 0);
        assert_eq!(g.update_inputs().unwrap().1.edges(), 10);
        g.remove_keyframe(2, m);
        let rebuilt = EdgeGraph::from_edges(g.edges()).unwrap();
        assert_eq!(g.update_inputs().unwrap().1, &rebuilt);
    }
}
