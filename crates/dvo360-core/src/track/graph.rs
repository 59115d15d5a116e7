//! The patch graph: edges `(i, j, k)` with their hidden states, the neighbour links of spec §6.2 and the
//! SoftAgg groups.

/// Edges and their per-edge hidden state, in insertion order (the reference's `ii`, `jj`, `kk`, `net`).
#[derive(Clone, Debug, Default)]
pub struct PatchGraph {
    /// Source keyframe of each edge.
    pub ii: Vec<usize>,
    /// Target keyframe of each edge.
    pub jj: Vec<usize>,
    /// Patch of each edge (`i · M + m`).
    pub kk: Vec<usize>,
    /// Hidden state, `len · hidden` values.
    pub net: Vec<f32>,
    /// Width of the hidden state.
    pub hidden: usize,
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
        self.kk.len()
    }

    /// Whether there are no edges.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.kk.is_empty()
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
                self.ii.push(k / patches_per_frame);
                self.jj.push(j);
                self.kk.push(k);
            }
        }
        self.net.resize(self.kk.len() * self.hidden, 0.0);
    }

    /// Keeps the edges for which `keep(i, j, k)` holds, with their hidden states, in order.
    pub fn retain(&mut self, mut keep: impl FnMut(usize, usize, usize) -> bool) {
        let mut w = 0;
        for r in 0..self.len() {
            if keep(self.ii[r], self.jj[r], self.kk[r]) {
                if w != r {
                    self.ii[w] = self.ii[r];
                    self.jj[w] = self.jj[r];
                    self.kk[w] = self.kk[r];
                    self.net
                        .copy_within(r * self.hidden..(r + 1) * self.hidden, w * self.hidden);
                }
                w += 1;
            }
        }
        self.ii.truncate(w);
        self.jj.truncate(w);
        self.kk.truncate(w);
        self.net.truncate(w * self.hidden);
    }

    /// Removes keyframe `k`: drops its edges and renumbers later keyframes and their patches down by one.
    pub fn remove_keyframe(&mut self, k: usize, patches_per_frame: usize) {
        self.retain(|i, j, _| i != k && j != k);
        for e in 0..self.len() {
            if self.ii[e] > k {
                self.ii[e] -= 1;
                self.kk[e] -= patches_per_frame;
            }
            if self.jj[e] > k {
                self.jj[e] -= 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn removing_a_keyframe_renumbers_the_rest() {
        let m = 2;
        let mut g = PatchGraph::new(1);
        g.add(0..6, 0..3, m);
        for (e, v) in g.net.iter_mut().enumerate() {
            *v = e as f32;
        }
        g.remove_keyframe(1, m);
        // Patches 2, 3 (keyframe 1) and target 1 are gone; keyframe 2 became 1.
        assert_eq!(g.len(), 4 * 2);
        assert!(g.ii.iter().all(|&i| i < 2) && g.jj.iter().all(|&j| j < 2));
        assert_eq!(g.kk, vec![0, 0, 1, 1, 2, 2, 3, 3]);
        assert_eq!(g.jj, vec![0, 1, 0, 1, 0, 1, 0, 1]);
        // Hidden states travel with their edges: edge (k 4, j 2) was number 4·3 + 2.
        assert_eq!(g.net[5], 14.0);
    }
}
