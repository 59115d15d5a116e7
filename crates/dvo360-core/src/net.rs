//! The learned networks' interface: what the tracking loop gives them and gets back (docs/pipeline.md §1.3, §3, §6).
//!
//! [`Networks`] is implemented by runtimes (the onnxruntime one lives in `dvo360-onnx`); this module holds the
//! plain-data inputs and outputs and the pure functions the runtime or the tracking loop computes before calling
//! a graph:
//!
//! - [`ModelDims`]: the channel widths of a model (the reference's 128/384/384, or those of a model trained at
//!   another width), which [`Networks::dims`] reports and the tracking loop sizes its buffers by;
//! - [`stem_index`]: the sphere-conv stem's sampling table, a pure function of the frame size (docs/pipeline.md §3.1);
//! - [`normalise_bgr`]: the reference's input normalisation $I_n = 2I/255 - 1/2$ in BGR channel order (§1.3);
//! - [`EdgeGraph`]: the update's neighbour indices and masks (§6.2) and the two SoftAgg groupings (§6.3), as
//!   dense group ids plus padded member tables.
//!
//! The layouts are those of the ONNX contract in `export/README.md`; `export/reference/graph.py` and
//! `export/nets/sphereconv.py` are the Python twins of these functions and `tests/data/onnx_parity` holds their
//! outputs.

use crate::ba::Edge;
use crate::{Error, Result};

/// Channels of the reference model's matching map `fmap` ([`ModelDims::REFERENCE`]).
pub const FMAP_DIM: usize = 128;
/// Channels of the reference model's context map `imap` ([`ModelDims::REFERENCE`]).
pub const IMAP_DIM: usize = 384;
/// Width of the reference model's update hidden state ([`ModelDims::REFERENCE`]).
pub const HIDDEN_DIM: usize = 384;
/// Width of an edge's correlation feature: 2 levels x 7x7 window x 3x3 patch pixels. Fixed by the patch size
/// and the correlation radius, so the same for every model.
pub const CORR_DIM: usize = 882;
/// Frame sides must be multiples of this (the reference crops to it).
pub const SIZE_MULTIPLE: usize = 16;
/// Feature maps are this many times smaller than the frame on each side.
pub const FEATURE_STRIDE: usize = 4;
/// Taps of the 7x7 sphere-conv kernel.
pub const STEM_TAPS: usize = STEM_KERNEL * STEM_KERNEL;
/// The reference's (source, target) frame-pair key is `ii * PAIR_HASH + jj`.
pub const PAIR_HASH: i64 = 12345;

const STEM_KERNEL: usize = 7;
const STEM_HALF: i32 = 3;
/// The reference overwrites the kernel centre's tangent-plane radius with this to avoid 0/0.
const STEM_CENTRE_RHO: f64 = 1e-8;

/// The channel widths of a model's tensors: `fmap` `[fmap, h, w]`, `imap` `[imap, h, w]`, the update's hidden
/// state `[E, hidden]` (the correlation feature is always [`CORR_DIM`] wide).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ModelDims {
    /// Channels of the matching map `fmap`; the correlation's dot products run over them.
    pub fmap: usize,
    /// Channels of the context map `imap`, the update's `inp`.
    pub imap: usize,
    /// Width of the update's hidden state `net`.
    pub hidden: usize,
}

impl ModelDims {
    /// The reference model's widths: `fmap` 128, `imap` 384, hidden 384.
    pub const REFERENCE: Self = Self {
        fmap: FMAP_DIM,
        imap: IMAP_DIM,
        hidden: HIDDEN_DIM,
    };

    /// Checks that the widths can run: all non-zero, and `imap == hidden`, since the update adds its `inp`
    /// to its hidden state. `model` names the model in the error.
    pub fn validate(&self, model: &str) -> Result<()> {
        let problem = if self.fmap == 0 || self.imap == 0 || self.hidden == 0 {
            "every width must be at least 1"
        } else if self.imap != self.hidden {
            "imap must equal hidden (the update adds inp to net)"
        } else {
            return Ok(());
        };
        Err(Error::Backend {
            backend: "networks",
            source: format!("{model}: model widths {self}: {problem}").into(),
        })
    }
}

impl Default for ModelDims {
    fn default() -> Self {
        Self::REFERENCE
    }
}

impl std::fmt::Display for ModelDims {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "fmap {}, imap {}, hidden {}",
            self.fmap, self.imap, self.hidden
        )
    }
}

/// One frame as it comes from a frame source: RGB `u8`, row-major HWC.
#[derive(Debug, Clone, Copy)]
pub struct FrameRgb<'a> {
    /// Width in pixels, a multiple of [`SIZE_MULTIPLE`].
    pub width: usize,
    /// Height in pixels, a multiple of [`SIZE_MULTIPLE`].
    pub height: usize,
    /// `height * width * 3` bytes, `R G B` per pixel.
    pub data: &'a [u8],
}

impl FrameRgb<'_> {
    /// Checks the size rules and the buffer length.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0
            || self.height == 0
            || !self.width.is_multiple_of(SIZE_MULTIPLE)
            || !self.height.is_multiple_of(SIZE_MULTIPLE)
        {
            return Err(Error::InvalidImageSize {
                width: self.width,
                height: self.height,
                expected: "non-zero multiples of 16 on both sides",
            });
        }
        let expected = self.width * self.height * 3;
        if self.data.len() != expected {
            return Err(Error::LengthMismatch {
                what: "frame bytes (height * width * 3)",
                expected,
                found: self.data.len(),
            });
        }
        Ok(())
    }
}

/// The encoder's output for one frame, row-major CHW, both maps already divided by 4 (docs/pipeline.md §3.4).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeatureMaps {
    /// Feature-map height `H / 4`.
    pub height: usize,
    /// Feature-map width `W / 4`.
    pub width: usize,
    /// Matching map, `[dims.fmap, height, width]` ([`ModelDims`]).
    pub fmap: Vec<f32>,
    /// Context map, `[dims.imap, height, width]`.
    pub imap: Vec<f32>,
}

/// The update operator's inputs for `E` edges: dense per-edge features and the edge structure.
#[derive(Debug, Clone, Copy)]
pub struct UpdateInput<'a> {
    /// Hidden state, `[E, dims.hidden]` (zeros for new edges; [`ModelDims`]).
    pub net: &'a [f32],
    /// Context `imap` of each edge's patch, `[E, dims.imap]`.
    pub inp: &'a [f32],
    /// Correlation features, `[E, CORR_DIM]`, flat index `(((α*7+β)*3+p)*3+q)*2+level` (docs/pipeline.md §5.3).
    pub corr: &'a [f32],
    /// Neighbours and groupings of the same `E` edges ([`EdgeGraph::from_edges`]).
    pub graph: &'a EdgeGraph,
}

impl UpdateInput<'_> {
    /// Number of edges, after checking that every array has one row of its width in `dims` per edge of
    /// `graph`.
    pub fn validate(&self, dims: ModelDims) -> Result<usize> {
        let edges = self.graph.edges();
        for (what, len, dim) in [
            ("update net", self.net.len(), dims.hidden),
            ("update inp", self.inp.len(), dims.imap),
            ("update corr", self.corr.len(), CORR_DIM),
        ] {
            if len != edges * dim {
                return Err(Error::LengthMismatch {
                    what,
                    expected: edges * dim,
                    found: len,
                });
            }
        }
        Ok(edges)
    }
}

/// The update operator's outputs for `E` edges.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateOutput {
    /// New hidden state, `[E, dims.hidden]`.
    pub net: Vec<f32>,
    /// `(x, y)` correction of each patch centre's reprojection in feature pixels, `[E, 2]`.
    pub delta: Vec<f32>,
    /// Confidence per axis in `(0, 1)`, `[E, 2]`.
    pub weight: Vec<f32>,
}

/// The learned networks: the DAS-Feat encoder and the update operator.
///
/// Implementations build their sessions once and reuse their buffers; `out` arguments are resized as needed,
/// so a caller that keeps them across frames does not reallocate.
pub trait Networks {
    /// The implementation's error; core validation errors convert into it.
    type Error: std::error::Error + From<Error> + Send + Sync + 'static;

    /// The widths of the model's maps and hidden state; the tracking loop sizes its buffers by them and
    /// expects [`Networks::encode`] and [`Networks::update`] to follow them.
    fn dims(&self) -> ModelDims {
        ModelDims::REFERENCE
    }

    /// Encodes one frame (sides multiples of 16) into its matching and context maps at 1/4 resolution, after
    /// the reference normalisation in BGR order ([`normalise_bgr`]).
    fn encode(&mut self, frame: &FrameRgb<'_>, out: &mut FeatureMaps) -> Result<(), Self::Error>;

    /// Runs the update operator on `input.graph.edges()` edges.
    fn update(&mut self, input: &UpdateInput<'_>, out: &mut UpdateOutput) -> Result<(), Self::Error>;
}

/// Writes the encoder input of `frame` into `out`: CHW `f32` in BGR order, `2 * I / 255 - 0.5` (docs/pipeline.md §1.3).
pub fn normalise_bgr(frame: &FrameRgb<'_>, out: &mut Vec<f32>) -> Result<()> {
    frame.validate()?;
    let plane = frame.width * frame.height;
    out.clear();
    out.resize(3 * plane, 0.0);
    let (blue, rest) = out.split_at_mut(plane);
    let (green, red) = rest.split_at_mut(plane);
    for (i, rgb) in frame.data.chunks_exact(3).enumerate() {
        red[i] = normalise_byte(rgb[0]);
        green[i] = normalise_byte(rgb[1]);
        blue[i] = normalise_byte(rgb[2]);
    }
    Ok(())
}

fn normalise_byte(value: u8) -> f32 {
    // As the reference: 2 * (I / 255) - 0.5, in float32.
    2.0 * (f32::from(value) / 255.0) - 0.5
}

/// Size `(h1, w1)` of the stride-2 stem for a `height x width` frame: `(ceil(H/2), ceil(W/2))`.
pub fn stem_size(height: usize, width: usize) -> (usize, usize) {
    (height.div_ceil(2), width.div_ceil(2))
}

/// The encoder's `stem_index` input for a `height x width` frame: `int32 [49, h1, w1]`, row-major.
///
/// Entry `[(r+3)*7 + (c+3), a, b]` is `row * W + col` of the pixel that the reference's
/// `grid_sample(mode='nearest', align_corners=True)` reads for kernel tap `(r, c)` of stem output `(a, b)`
/// (docs/pipeline.md §3.1, quirks included): the grid in `f64` exactly as `GridGenerator` orders its operations, cast to
/// `f32`, then un-normalised by `size - 1` and rounded half to even in `f32`. It is a port of
/// `export.nets.sphereconv.flat_stem_index` and reproduces it bit for bit.
pub fn stem_index(height: usize, width: usize) -> Result<Vec<i32>> {
    if height == 0 || width == 0 || height.saturating_mul(width) > i32::MAX as usize {
        return Err(Error::InvalidImageSize {
            width,
            height,
            expected: "a non-empty frame with fewer than 2^31 pixels",
        });
    }
    let (h1, w1) = stem_size(height, width);
    let (hf, wf) = (height as f64, width as f64);
    let d_lat = std::f64::consts::PI / hf;
    let d_lon = 2.0 * std::f64::consts::PI / wf;
    let offsets: Vec<f64> = (-STEM_HALF..=STEM_HALF).map(f64::from).collect();
    let ker_x: Vec<f64> = offsets.iter().map(|&c| (c * d_lon).tan()).collect();
    let ker_y: Vec<f64> = offsets
        .iter()
        .map(|&r| (r * d_lat).tan() / (r * d_lon).cos())
        .collect();

    // Per tap (r, c): U, V, rho, cos(nu), sin(nu).
    let mut taps = Vec::with_capacity(STEM_TAPS);
    for (ri, &v) in ker_y.iter().enumerate() {
        for (ci, &u) in ker_x.iter().enumerate() {
            let centre = ri == STEM_KERNEL / 2 && ci == STEM_KERNEL / 2;
            let rho = if centre {
                STEM_CENTRE_RHO
            } else {
                (u * u + v * v).sqrt()
            };
            let nu = rho.atan();
            taps.push((u, v, rho, nu.cos(), nu.sin()));
        }
    }
    let lon_centre: Vec<f64> = (0..w1)
        .map(|b| (((2 * b) as f64 / wf) - 0.5) * (2.0 * std::f64::consts::PI))
        .collect();

    let plane = h1 * w1;
    let mut table = vec![0_i32; STEM_TAPS * plane];
    let half_rows = (height - 1) as f32 * 0.5;
    let half_cols = (width - 1) as f32 * 0.5;
    for a in 0..h1 {
        let lat_c = (((2 * a) as f64 / hf) - 0.5) * std::f64::consts::PI;
        let (sin_c, cos_c) = (lat_c.sin(), lat_c.cos());
        for (t, &(u, v, rho, cos_nu, sin_nu)) in taps.iter().enumerate() {
            let lat = (cos_nu * sin_c + v * sin_nu * cos_c / rho).asin();
            let lon_off = (u * sin_nu / (rho * cos_c * cos_nu - v * sin_c * sin_nu)).atan();
            let p_y = (lat / std::f64::consts::PI + 0.5) * hf;
            let row = source_index((p_y / hf) * 2.0 - 1.0, half_rows);
            let out = &mut table[t * plane + a * w1..t * plane + (a + 1) * w1];
            for (slot, &lon_c) in out.iter_mut().zip(&lon_centre) {
                let lon = lon_off + lon_c;
                let p_x = float_mod((lon / (2.0 * std::f64::consts::PI) + 0.5) * wf, wf);
                let col = source_index((p_x / wf) * 2.0 - 1.0, half_cols);
                // In range by construction; the table holds i32 because the graph reads int32.
                *slot = (row * width as i64 + col) as i32;
            }
        }
    }
    Ok(table)
}

/// `grid_sample`'s nearest source index with align corners: the grid value cast to `f32`, then
/// `rint((g + 1) * (size - 1) / 2)` in `f32`, rounding half to even.
fn source_index(grid: f64, half_size_minus_one: f32) -> i64 {
    let g = grid as f32;
    ((g + 1.0) * half_size_minus_one).round_ties_even() as i64
}

/// numpy's floating `%`: the result has the divisor's sign (here: in `[0, divisor]`).
fn float_mod(value: f64, divisor: f64) -> f64 {
    let m = value % divisor;
    if m != 0.0 && m < 0.0 { m + divisor } else { m }
}

/// `fastba.neighbors(kk, jj)` (docs/pipeline.md §6.2): for each edge, the edge of the same patch whose target frame comes
/// just before (`ix`) and just after (`jx`) its own, or `-1`.
pub fn neighbors(kk: &[i64], jj: &[i64]) -> Result<(Vec<i64>, Vec<i64>)> {
    if kk.len() != jj.len() {
        return Err(Error::LengthMismatch {
            what: "neighbors jj",
            expected: kk.len(),
            found: jj.len(),
        });
    }
    let mut order: Vec<usize> = (0..kk.len()).collect();
    order.sort_by_key(|&e| (kk[e], jj[e])); // stable, like numpy's lexsort
    let mut ix = vec![-1_i64; kk.len()];
    let mut jx = vec![-1_i64; kk.len()];
    for pair in order.windows(2) {
        let (prev, next) = (pair[0], pair[1]);
        if kk[prev] == kk[next] {
            ix[next] = prev as i64;
            jx[prev] = next as i64;
        }
    }
    Ok((ix, jx))
}

/// Dense ids `0..G` of `labels`, numbered in increasing label order (`torch.unique(.., return_inverse=True)`).
pub fn group_ids(labels: &[i64]) -> Vec<i64> {
    let mut distinct = labels.to_vec();
    distinct.sort_unstable();
    distinct.dedup();
    labels
        .iter()
        .map(|label| distinct.partition_point(|d| d < label) as i64)
        .collect()
}

/// One SoftAgg grouping of the edges: dense ids and the padded member table the update graph reads.
#[derive(Debug, Clone, PartialEq)]
pub struct Grouping {
    group: Vec<i64>,
    groups: usize,
    max_size: usize,
    members: Vec<i64>,
    member_mask: Vec<f32>,
}

impl Grouping {
    /// The grouping of edges by equal `labels`; `labels` must not be empty.
    pub fn from_labels(labels: &[i64]) -> Result<Self> {
        if labels.is_empty() {
            return Err(Error::LengthMismatch {
                what: "group labels (at least one edge)",
                expected: 1,
                found: 0,
            });
        }
        let group = group_ids(labels);
        let groups = group.iter().max().map_or(0, |&g| g as usize + 1);
        let mut sizes = vec![0_usize; groups];
        for &g in &group {
            sizes[g as usize] += 1;
        }
        let max_size = sizes.iter().copied().max().unwrap_or(0);
        let mut members = vec![-1_i64; groups * max_size];
        let mut member_mask = vec![0.0_f32; groups * max_size];
        let mut filled = vec![0_usize; groups];
        for (edge, &g) in group.iter().enumerate() {
            let g = g as usize;
            let slot = g * max_size + filled[g];
            members[slot] = edge as i64;
            member_mask[slot] = 1.0;
            filled[g] += 1;
        }
        for g in 0..groups {
            let first = members[g * max_size];
            for slot in &mut members[g * max_size + sizes[g]..(g + 1) * max_size] {
                *slot = first;
            }
        }
        Ok(Self {
            group,
            groups,
            max_size,
            members,
            member_mask,
        })
    }

    /// Dense group id of each edge, `[E]`.
    pub fn group(&self) -> &[i64] {
        &self.group
    }

    /// Number of groups `G`.
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// Size `L` of the largest group.
    pub fn max_size(&self) -> usize {
        self.max_size
    }

    /// `[G, L]`: the edges of each group in increasing order, padded with the group's first edge.
    pub fn members(&self) -> &[i64] {
        &self.members
    }

    /// `[G, L, 1]`: 1 for a real member, 0 for padding.
    pub fn member_mask(&self) -> &[f32] {
        &self.member_mask
    }
}

/// The edge structure the update operator needs for edges `(ii, jj, kk)` (source frame, target frame, patch).
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeGraph {
    ix: Vec<i64>,
    jx: Vec<i64>,
    ix_mask: Vec<f32>,
    jx_mask: Vec<f32>,
    kk: Grouping,
    ij: Grouping,
}

impl EdgeGraph {
    /// Neighbours (docs/pipeline.md §6.2) and groupings by patch and by `ii * 12345 + jj` (§6.3) of at least one edge.
    ///
    /// A missing neighbour is mapped to the last edge (the row the reference reads before masking it out) with
    /// mask 0.
    pub fn from_edges(edges: &[Edge]) -> Result<Self> {
        // The ONNX contract's index tensors are int64.
        let column =
            |field: fn(&Edge) -> u32| -> Vec<i64> { edges.iter().map(|e| i64::from(field(e))).collect() };
        let (ii, jj, kk) = (column(|e| e.source), column(|e| e.target), column(|e| e.patch));
        let (ii, jj, kk) = (ii.as_slice(), jj.as_slice(), kk.as_slice());
        let (ix, jx) = neighbors(kk, jj)?;
        let last = ii.len() as i64 - 1;
        let mapped = |v: &[i64]| -> (Vec<i64>, Vec<f32>) {
            v.iter()
                .map(|&n| if n >= 0 { (n, 1.0) } else { (last, 0.0) })
                .unzip()
        };
        let (ix, ix_mask) = mapped(&ix);
        let (jx, jx_mask) = mapped(&jx);
        let pairs: Vec<i64> = ii
            .iter()
            .zip(jj)
            .map(|(&i, &j)| i.wrapping_mul(PAIR_HASH).wrapping_add(j))
            .collect();
        Ok(Self {
            ix,
            jx,
            ix_mask,
            jx_mask,
            kk: Grouping::from_labels(kk)?,
            ij: Grouping::from_labels(&pairs)?,
        })
    }

    /// Number of edges `E`.
    pub fn edges(&self) -> usize {
        self.ix.len()
    }

    /// Previous-target neighbour of each edge, `[E]`, always a valid row.
    pub fn ix(&self) -> &[i64] {
        &self.ix
    }

    /// Next-target neighbour of each edge, `[E]`, always a valid row.
    pub fn jx(&self) -> &[i64] {
        &self.jx
    }

    /// 1 where the previous-target neighbour exists, `[E, 1]`.
    pub fn ix_mask(&self) -> &[f32] {
        &self.ix_mask
    }

    /// 1 where the next-target neighbour exists, `[E, 1]`.
    pub fn jx_mask(&self) -> &[f32] {
        &self.jx_mask
    }

    /// Grouping by patch `kk`.
    pub fn kk(&self) -> &Grouping {
        &self.kk
    }

    /// Grouping by (source, target) frame pair.
    pub fn ij(&self) -> &Grouping {
        &self.ij
    }
}

#[cfg(test)]
mod tests {
    //! Fixtures: `tests/data/onnx_parity`, written by `python -m export.fixtures onnx_parity`; integer tables must match
    //! exactly.

    use super::*;
    use std::path::PathBuf;

    fn data_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/onnx_parity")
    }

    /// A minimal `.npy` reader: little-endian `<i4`, `<i8` or `<f4`, C order. Returns shape and raw bytes.
    fn read_npy(name: &str) -> (Vec<usize>, String, Vec<u8>) {
        let bytes = std::fs::read(data_dir().join(name)).unwrap();
        assert_eq!(&bytes[..6], b"\x93NUMPY");
        let (header_len, start) = if bytes[6] == 1 {
            (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
        } else {
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        };
        let header = std::str::from_utf8(&bytes[start..start + header_len]).unwrap();
        assert!(header.contains("'fortran_order': False"), "{header}");
        let descr = header.split("'descr': '").nth(1).unwrap();
        let descr = descr[..descr.find('\'').unwrap()].to_string();
        let shape = header.split("'shape': (").nth(1).unwrap();
        let shape: Vec<usize> = shape[..shape.find(')').unwrap()]
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| s.trim().parse().unwrap())
            .collect();
        (shape, descr, bytes[start + header_len..].to_vec())
    }

    fn npy_i64(name: &str) -> Vec<i64> {
        let (_, descr, raw) = read_npy(name);
        assert_eq!(descr, "<i8", "{name}");
        raw.chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn npy_f32(name: &str) -> Vec<f32> {
        let (_, descr, raw) = read_npy(name);
        assert_eq!(descr, "<f4", "{name}");
        raw.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn manifest() -> String {
        std::fs::read_to_string(data_dir().join("manifest.json")).unwrap()
    }

    /// The integer after `"key": ` in the manifest's text, after the first occurrence of `after`.
    fn manifest_number(text: &str, after: &str, key: &str) -> u64 {
        let rest = &text[text.find(after).unwrap()..];
        let rest = &rest[rest.find(&format!("\"{key}\": ")).unwrap() + key.len() + 4..];
        rest[..rest.find(|c: char| !c.is_ascii_digit()).unwrap()]
            .parse()
            .unwrap()
    }

    #[test]
    fn stem_index_reproduces_the_spec_test_vector() {
        let (h1, w1) = stem_size(16, 32);
        let table = stem_index(16, 32).unwrap();
        let (a, b) = (4, 0);
        let rows = [
            [5, 4, 4, 4, 4, 4, 5],
            [6, 6, 6, 5, 6, 6, 6],
            [7; 7],
            [8; 7],
            [8; 7],
            [9, 9, 9, 10, 9, 9, 9],
            [10, 11, 11, 11, 11, 11, 10],
        ];
        let cols = [28, 29, 30, 0, 1, 2, 3];
        for (r, row) in rows.iter().enumerate() {
            for (c, &col) in cols.iter().enumerate() {
                let value = table[(r * 7 + c) * h1 * w1 + a * w1 + b];
                assert_eq!(value, row[c] * 32 + col, "tap ({r}, {c})");
            }
        }
    }

    #[test]
    fn stem_index_matches_the_python_table_at_32x64() {
        let (shape, descr, raw) = read_npy("stem_index_32x64.npy");
        assert_eq!((shape, descr.as_str()), (vec![49, 16, 32], "<i4"));
        let expected: Vec<i32> = raw
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(stem_index(32, 64).unwrap(), expected);
    }

    #[test]
    fn stem_index_matches_the_python_checksums_at_512x1024_and_960x1920() {
        let text = manifest();
        for (height, width) in [(512, 1024), (960, 1920)] {
            let table = stem_index(height, width).unwrap();
            let key = format!("\"{height}x{width}\"");
            let sum: u64 = table.iter().map(|&v| v as u64).sum();
            let weighted = table.iter().enumerate().fold(0_u64, |acc, (i, &v)| {
                acc.wrapping_add((v as u64).wrapping_mul(i as u64 + 1))
            });
            assert_eq!(sum, manifest_number(&text, &key, "sum"), "{key}");
            assert_eq!(weighted, manifest_number(&text, &key, "weighted"), "{key}");
            assert!(table.iter().all(|&v| v >= 0 && (v as usize) < height * width));
        }
    }

    #[test]
    fn neighbors_follow_the_spec_example() {
        // Edges 10, 11, 12 of patch 7 target frames 3, 5, 4.
        let mut kk = vec![0_i64; 10];
        kk.extend([7, 7, 7]);
        let mut jj: Vec<i64> = (0..10).collect();
        jj.extend([3, 5, 4]);
        let (ix, jx) = neighbors(&kk, &jj).unwrap();
        assert_eq!(&ix[10..], &[-1, 12, 10]);
        assert_eq!(&jx[10..], &[12, -1, 11]);
    }

    #[test]
    fn edge_graphs_match_the_python_fixtures() {
        for case in ["update0", "update1", "update2"] {
            let load = |name: &str| npy_i64(&format!("{case}_{name}.npy"));
            let edges = Edge::from_columns(&load("ii"), &load("jj"), &load("kk")).unwrap();
            let graph = EdgeGraph::from_edges(&edges).unwrap();
            assert_eq!(graph.ix(), load("ix").as_slice(), "{case} ix");
            assert_eq!(graph.jx(), load("jx").as_slice(), "{case} jx");
            assert_eq!(graph.ix_mask(), npy_f32(&format!("{case}_ix_mask.npy")));
            assert_eq!(graph.jx_mask(), npy_f32(&format!("{case}_jx_mask.npy")));
            for (name, grouping) in [("kk", graph.kk()), ("ij", graph.ij())] {
                assert_eq!(grouping.group(), load(&format!("{name}_group")), "{case} {name}");
                let (shape, _, _) = read_npy(&format!("{case}_{name}_members.npy"));
                assert_eq!(shape, vec![grouping.groups(), grouping.max_size()]);
                assert_eq!(grouping.members(), load(&format!("{name}_members")));
                let mask = npy_f32(&format!("{case}_{name}_member_mask.npy"));
                assert_eq!(grouping.member_mask(), mask.as_slice(), "{case} {name}");
            }
        }
    }

    #[test]
    fn group_ids_are_dense_in_label_order() {
        assert_eq!(group_ids(&[40, 7, 40, -3, 7]), vec![2, 1, 2, 0, 1]);
        let grouping = Grouping::from_labels(&[5, 1, 5, 3, 5, 1]).unwrap();
        assert_eq!((grouping.groups(), grouping.max_size()), (3, 3));
        assert_eq!(grouping.members(), &[1, 5, 1, 3, 3, 3, 0, 2, 4]);
        assert_eq!(grouping.member_mask(), &[1., 1., 0., 1., 0., 0., 1., 1., 1.]);
        assert!(Grouping::from_labels(&[]).is_err());
    }

    #[test]
    fn lonely_edges_point_at_the_last_row_with_a_zero_mask() {
        let edges = Edge::from_columns(&[0, 1, 2], &[1, 2, 0], &[0, 5, 9]).unwrap();
        let graph = EdgeGraph::from_edges(&edges).unwrap();
        assert_eq!(graph.ix(), &[2, 2, 2]);
        assert_eq!(graph.ix_mask(), &[0.0; 3]);
        assert_eq!(graph.kk().group(), &[0, 1, 2]);
        assert!(EdgeGraph::from_edges(&[]).is_err());
        assert!(Edge::from_columns(&[0, 1], &[1], &[0, 1]).is_err());
        assert!(Edge::from_columns(&[0], &[-1], &[0]).is_err());
    }

    #[test]
    fn normalisation_is_bgr_planar_and_checks_the_size() {
        let mut data = vec![0_u8; 16 * 16 * 3];
        data[..3].copy_from_slice(&[255, 0, 51]); // pixel 0: R 255, G 0, B 51
        let frame = FrameRgb {
            width: 16,
            height: 16,
            data: &data,
        };
        let mut out = Vec::new();
        normalise_bgr(&frame, &mut out).unwrap();
        assert_eq!(out.len(), 3 * 256);
        assert!((out[0] - (2.0 * 51.0 / 255.0 - 0.5)).abs() < 1e-7); // blue plane first
        assert_eq!(out[256], -0.5);
        assert_eq!(out[512], 1.5);
        let bad = FrameRgb {
            width: 20,
            height: 16,
            data: &data,
        };
        assert!(matches!(
            normalise_bgr(&bad, &mut out),
            Err(Error::InvalidImageSize { width: 20, .. })
        ));
        let short = FrameRgb {
            width: 16,
            height: 16,
            data: &data[1..],
        };
        assert!(matches!(short.validate(), Err(Error::LengthMismatch { .. })));
    }

    #[test]
    fn update_input_checks_every_row_count() {
        let edges = Edge::from_columns(&[0, 0], &[1, 2], &[0, 0]).unwrap();
        let graph = EdgeGraph::from_edges(&edges).unwrap();
        let net = vec![0.0; 2 * HIDDEN_DIM];
        let corr = vec![0.0; 2 * CORR_DIM];
        let good = UpdateInput {
            net: &net,
            inp: &net,
            corr: &corr,
            graph: &graph,
        };
        assert_eq!(good.validate(ModelDims::REFERENCE).unwrap(), 2);
        // A narrower model: its own widths pass, the reference's rows are refused.
        let narrow = ModelDims {
            fmap: 32,
            imap: 64,
            hidden: 64,
        };
        let small = vec![0.0; 2 * 64];
        let fits = UpdateInput {
            net: &small,
            inp: &small,
            ..good
        };
        assert_eq!(fits.validate(narrow).unwrap(), 2);
        assert!(matches!(
            good.validate(narrow),
            Err(Error::LengthMismatch {
                what: "update net",
                expected: 128,
                found: 768,
            })
        ));
        let bad = UpdateInput {
            corr: &corr[1..],
            ..good
        };
        assert!(matches!(
            bad.validate(ModelDims::REFERENCE),
            Err(Error::LengthMismatch {
                what: "update corr",
                ..
            })
        ));
    }

    #[test]
    fn model_dims_need_imap_equal_to_hidden() {
        assert_eq!(ModelDims::default(), ModelDims::REFERENCE);
        assert_eq!((ModelDims::REFERENCE.fmap, ModelDims::REFERENCE.imap), (128, 384));
        ModelDims::REFERENCE.validate("reference").unwrap();
        let trained = ModelDims {
            fmap: 96,
            imap: 128,
            hidden: 128,
        };
        trained.validate("trained").unwrap();
        let mismatched = ModelDims { imap: 256, ..trained };
        let err = mismatched.validate("models/narrow").unwrap_err();
        let message = crate::ErrorChain(&err).to_string();
        assert!(
            message.contains(
                "models/narrow: model widths fmap 96, imap 256, hidden 128: imap must equal hidden"
            ),
            "{message}"
        );
        let empty = ModelDims { fmap: 0, ..trained };
        assert!(
            crate::ErrorChain(&empty.validate("empty").unwrap_err())
                .to_string()
                .contains("at least 1")
        );
    }
}
