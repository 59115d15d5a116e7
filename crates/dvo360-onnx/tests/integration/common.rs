//! Paths and a minimal `.npy` reader for the fixtures of `python -m export.fixtures onnx_parity`.

use std::path::{Path, PathBuf};

use dvo360_onnx::{ExecutionProvider, GraphPrecision, OnnxConfig};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

pub fn data() -> PathBuf {
    root().join("tests/data/onnx_parity")
}

/// Deterministic settings: one intra-op thread on the CPU and the float32 graphs, as the fixtures were made.
pub fn config() -> OnnxConfig {
    OnnxConfig {
        intra_op_threads: 1,
        execution_provider: ExecutionProvider::Cpu,
        library: None,
        encoder_precision: GraphPrecision::F32,
        update_precision: GraphPrecision::F32,
    }
}

/// A `.npy` array: shape, `descr` (e.g. `<f4`) and raw little-endian bytes.
pub struct Npy {
    pub shape: Vec<usize>,
    pub descr: String,
    pub raw: Vec<u8>,
}

pub fn read_npy(path: &Path) -> Npy {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..6], b"\x93NUMPY", "{}", path.display());
    let (len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, 12)
    };
    let header = std::str::from_utf8(&bytes[start..start + len]).unwrap();
    assert!(header.contains("'fortran_order': False"), "{header}");
    let descr = header.split("'descr': '").nth(1).unwrap();
    let descr = descr[..descr.find('\'').unwrap()].to_string();
    let shape = header.split("'shape': (").nth(1).unwrap();
    let shape = shape[..shape.find(')').unwrap()]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    Npy {
        shape,
        descr,
        raw: bytes[start + len..].to_vec(),
    }
}

pub fn f32s(name: &str) -> (Vec<usize>, Vec<f32>) {
    let npy = read_npy(&data().join(name));
    assert_eq!(npy.descr, "<f4", "{name}");
    let values = npy
        .raw
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (npy.shape, values)
}

pub fn i64s(name: &str) -> Vec<i64> {
    let npy = read_npy(&data().join(name));
    assert_eq!(npy.descr, "<i8", "{name}");
    npy.raw
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

pub fn bytes_u8(name: &str) -> (Vec<usize>, Vec<u8>) {
    let npy = read_npy(&data().join(name));
    assert_eq!(npy.descr, "|u1", "{name}");
    (npy.shape, npy.raw)
}

/// `max |ours - reference| / max |reference|`.
pub fn relative_error(ours: &[f32], reference: &[f32]) -> f32 {
    assert_eq!(ours.len(), reference.len());
    let scale = reference.iter().fold(0.0_f32, |m, v| m.max(v.abs())).max(1e-12);
    let diff = ours
        .iter()
        .zip(reference)
        .fold(0.0_f32, |m, (a, b)| m.max((a - b).abs()));
    diff / scale
}
