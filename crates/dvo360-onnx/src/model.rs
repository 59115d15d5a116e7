//! A model folder: `model.json`, `encoder.onnx`, `update.onnx`, and the checks that they fit the contract of
//! `export/README.md` before any session is built.
//!
//! The channel widths are the model's own: `model.json`'s `dims` ([`ModelInfo::dims`]) says them, and the
//! graphs' declared inputs and outputs must agree with it ([`encoder_outputs`], [`update_inputs`],
//! [`update_outputs`]).

use std::path::{Path, PathBuf};

use dvo360_core::net::{CORR_DIM, ModelDims, STEM_TAPS};
use ort::value::TensorElementType;
use serde_json::Value;

use crate::error::{OnnxError, Result};

/// The ONNX opset every dvo360 model is written in.
pub const OPSET: i64 = 18;
/// The newest ONNX IR version onnxruntime 1.31 reads.
pub const MAX_IR_VERSION: i64 = 13;
/// `model.json`'s `format` value.
pub const FORMAT: &str = "dvo360-model";
/// The `model.json` format version this runtime reads.
pub const FORMAT_VERSION: i64 = 1;

/// One dimension of a declared tensor: fixed by the contract, set by the model's `dims`, or symbolic (any
/// size at run time).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dim {
    /// Exactly this size, for every model.
    Fixed(i64),
    /// Exactly `size`, the model's width `dims.<field>` in `model.json`.
    Model {
        /// The `dims` field that sets it: `fmap`, `imap` or `hidden`.
        field: &'static str,
        /// Its value.
        size: i64,
    },
    /// A symbolic dimension (`-1` in onnxruntime's view).
    Dynamic,
}

/// A tensor the contract requires: name, element type and shape.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    /// Input or output name.
    pub name: &'static str,
    /// Element type.
    pub ty: TensorElementType,
    /// Shape.
    pub shape: Vec<Dim>,
}

const D: Dim = Dim::Dynamic;
const F32: TensorElementType = TensorElementType::Float32;
const I64: TensorElementType = TensorElementType::Int64;

fn spec(name: &'static str, ty: TensorElementType, shape: &[Dim]) -> TensorSpec {
    TensorSpec {
        name,
        ty,
        shape: shape.to_vec(),
    }
}

fn fixed(n: usize) -> Dim {
    Dim::Fixed(n as i64)
}

/// The width `dims.<field>` as a dimension.
fn width(field: &'static str, size: usize) -> Dim {
    Dim::Model {
        field,
        size: size as i64,
    }
}

/// Inputs of `encoder.onnx`, in order (the same for every model).
#[must_use]
pub fn encoder_inputs() -> Vec<TensorSpec> {
    vec![
        spec("image", F32, &[D, Dim::Fixed(3), D, D]),
        spec("stem_index", TensorElementType::Int32, &[fixed(STEM_TAPS), D, D]),
    ]
}

/// Outputs of `encoder.onnx` for a model of widths `dims`, in order.
#[must_use]
pub fn encoder_outputs(dims: ModelDims) -> Vec<TensorSpec> {
    vec![
        spec("fmap", F32, &[D, width("fmap", dims.fmap), D, D]),
        spec("imap", F32, &[D, width("imap", dims.imap), D, D]),
    ]
}

/// Inputs of `update.onnx` for a model of widths `dims`, in order.
#[must_use]
pub fn update_inputs(dims: ModelDims) -> Vec<TensorSpec> {
    vec![
        spec("net", F32, &[D, width("hidden", dims.hidden)]),
        spec("inp", F32, &[D, width("imap", dims.imap)]),
        spec("corr", F32, &[D, fixed(CORR_DIM)]),
        spec("ix", I64, &[D]),
        spec("jx", I64, &[D]),
        spec("ix_mask", F32, &[D, Dim::Fixed(1)]),
        spec("jx_mask", F32, &[D, Dim::Fixed(1)]),
        spec("kk_group", I64, &[D]),
        spec("kk_members", I64, &[D, D]),
        spec("kk_member_mask", F32, &[D, D, Dim::Fixed(1)]),
        spec("ij_group", I64, &[D]),
        spec("ij_members", I64, &[D, D]),
        spec("ij_member_mask", F32, &[D, D, Dim::Fixed(1)]),
    ]
}

/// Outputs of `update.onnx` for a model of widths `dims`, in order.
#[must_use]
pub fn update_outputs(dims: ModelDims) -> Vec<TensorSpec> {
    vec![
        spec("net_out", F32, &[D, width("hidden", dims.hidden)]),
        spec("delta", F32, &[D, Dim::Fixed(2)]),
        spec("weight", F32, &[D, Dim::Fixed(2)]),
    ]
}

/// What `model.json` says about a model, after checking it against this runtime.
#[derive(Debug, Clone)]
pub struct ModelInfo {
    /// The model folder.
    pub dir: PathBuf,
    /// `name`.
    pub name: String,
    /// `kind`: `learned` or `classic`.
    pub kind: String,
    /// `description`.
    pub description: String,
    /// `dims`: the widths of the maps and of the hidden state.
    pub dims: ModelDims,
    /// Path of the encoder graph.
    pub encoder: PathBuf,
    /// Path of the update graph.
    pub update: PathBuf,
    /// Path of the 8-bit encoder graph (`graphs.encoder_int8`), if the model has one; the same interface as
    /// the encoder.
    pub encoder_int8: Option<PathBuf>,
    /// Path of the 8-bit update graph (`graphs.update_int8`), if the model has one; the same interface as the
    /// update.
    pub update_int8: Option<PathBuf>,
}

/// Values `model.json` must hold, as (JSON pointer, expected value).
fn required_values() -> Vec<(&'static str, Value)> {
    vec![
        ("/format", Value::from(FORMAT)),
        ("/format_version", Value::from(FORMAT_VERSION)),
        ("/dims/corr", Value::from(CORR_DIM)),
        ("/patch_size", Value::from(3)),
        ("/feature_stride", Value::from(4)),
        ("/correlation/radius", Value::from(3)),
        ("/correlation/levels", Value::from(2)),
        ("/input/channel_order", Value::from("BGR")),
        ("/input/normalisation", Value::from("2*I/255 - 0.5")),
        ("/onnx/opset", Value::from(OPSET)),
        ("/graphs/encoder/opset/ai.onnx", Value::from(OPSET)),
        ("/graphs/update/opset/ai.onnx", Value::from(OPSET)),
    ]
}

impl ModelInfo {
    /// Reads and checks `dir/model.json`: the contract's fixed values, and `dims` whose widths are positive
    /// integers with `imap == hidden` (the update adds `inp` to `net`).
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join("model.json");
        let text = std::fs::read_to_string(&path).map_err(|source| OnnxError::Read {
            path: path.clone(),
            source,
        })?;
        let json: Value = serde_json::from_str(&text).map_err(|source| OnnxError::Json {
            path: path.clone(),
            source,
        })?;
        for (pointer, expected) in required_values() {
            let found = json.pointer(pointer);
            if found != Some(&expected) {
                return Err(OnnxError::Mismatch {
                    path,
                    field: pointer.trim_start_matches('/').replace('/', "."),
                    expected: expected.to_string(),
                    found: found.map_or_else(|| "nothing".to_string(), Value::to_string),
                });
            }
        }
        let text_field = |pointer: &str| -> Result<String> {
            json.pointer(pointer)
                .and_then(Value::as_str)
                .map(str::to_string)
                .ok_or_else(|| OnnxError::Mismatch {
                    path: path.clone(),
                    field: pointer.trim_start_matches('/').replace('/', "."),
                    expected: "a string".to_string(),
                    found: json
                        .pointer(pointer)
                        .map_or_else(|| "nothing".to_string(), Value::to_string),
                })
        };
        let dims = read_dims(&json, &path)?;
        let optional_file = |graph: &str| -> Result<Option<PathBuf>> {
            match json.pointer(&format!("/graphs/{graph}")) {
                None => Ok(None),
                Some(_) => Ok(Some(dir.join(text_field(&format!("/graphs/{graph}/file"))?))),
            }
        };
        let encoder_int8 = optional_file("encoder_int8")?;
        let update_int8 = optional_file("update_int8")?;
        Ok(Self {
            dir: dir.to_path_buf(),
            name: text_field("/name")?,
            kind: text_field("/kind")?,
            description: text_field("/description")?,
            dims,
            encoder: dir.join(text_field("/graphs/encoder/file")?),
            update: dir.join(text_field("/graphs/update/file")?),
            encoder_int8,
            update_int8,
        })
    }
}

/// `dims.fmap`, `dims.imap`, `dims.hidden` of `model.json` (at `path`), checked.
fn read_dims(json: &Value, path: &Path) -> Result<ModelDims> {
    let mismatch = |field: &str, expected: String, found: Option<&Value>| OnnxError::Mismatch {
        path: path.to_path_buf(),
        field: format!("dims.{field}"),
        expected,
        found: found.map_or_else(|| "nothing".to_string(), Value::to_string),
    };
    let read = |field: &str| -> Result<usize> {
        let value = json.pointer(&format!("/dims/{field}"));
        value
            .and_then(Value::as_u64)
            .filter(|&v| v > 0)
            .and_then(|v| usize::try_from(v).ok())
            .ok_or_else(|| mismatch(field, "a positive integer".to_string(), value))
    };
    let dims = ModelDims {
        fmap: read("fmap")?,
        imap: read("imap")?,
        hidden: read("hidden")?,
    };
    if dims.imap != dims.hidden {
        return Err(mismatch(
            "imap",
            format!(
                "dims.hidden = {} (the update adds inp to net, so they must be equal)",
                dims.hidden
            ),
            json.pointer("/dims/imap"),
        ));
    }
    Ok(dims)
}

/// Reads an ONNX file and checks its header: IR version at most [`MAX_IR_VERSION`], default-domain opset
/// exactly [`OPSET`]. Returns the file's bytes.
pub fn read_onnx(path: &Path) -> Result<Vec<u8>> {
    let bytes = std::fs::read(path).map_err(|source| OnnxError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let corrupt = |message: &str| OnnxError::Corrupt {
        path: path.to_path_buf(),
        message: message.to_string(),
    };
    let header = parse_header(&bytes).map_err(corrupt)?;
    let mismatch = |field: &str, expected: String, found: String| OnnxError::Mismatch {
        path: path.to_path_buf(),
        field: field.to_string(),
        expected,
        found,
    };
    let ir = header.ir_version.ok_or_else(|| corrupt("no ir_version"))?;
    if !(1..=MAX_IR_VERSION).contains(&ir) {
        return Err(mismatch(
            "ir_version",
            format!("1..={MAX_IR_VERSION}"),
            ir.to_string(),
        ));
    }
    let opset = header
        .opsets
        .iter()
        .find(|(domain, _)| domain.is_empty() || domain == "ai.onnx")
        .map(|&(_, version)| version);
    if opset != Some(OPSET) {
        return Err(mismatch(
            "opset (ai.onnx)",
            OPSET.to_string(),
            opset.map_or_else(|| "none".to_string(), |v| v.to_string()),
        ));
    }
    Ok(bytes)
}

/// The top-level fields of an ONNX `ModelProto` that the checks need.
#[derive(Debug, Default)]
struct Header {
    ir_version: Option<i64>,
    /// `(domain, version)` of each `opset_import`.
    opsets: Vec<(String, i64)>,
}

/// Protobuf wire types.
const VARINT: u64 = 0;
const FIXED64: u64 = 1;
const LENGTH_DELIMITED: u64 = 2;
const FIXED32: u64 = 5;
/// `ModelProto` field numbers.
const MODEL_IR_VERSION: u64 = 1;
const MODEL_GRAPH: u64 = 7;
const MODEL_OPSET_IMPORT: u64 = 8;
/// `OperatorSetIdProto` field numbers.
const OPSET_DOMAIN: u64 = 1;
const OPSET_VERSION: u64 = 2;

/// Walks the top level of a serialized `ModelProto` (and its `opset_import` messages).
///
/// Hand-written on purpose: the crates that read ONNX (`onnx-protobuf`, `tract-onnx`, `prost` with the
/// generated `onnx.proto` types) decode the whole message, graph and weight initialisers included, and pull in
/// a protobuf code generator or runtime; this needs three scalar fields of the top level, read in place
/// without copying the weights, and skips the rest by wire type.
fn parse_header(bytes: &[u8]) -> std::result::Result<Header, &'static str> {
    let mut header = Header::default();
    let mut graph = false;
    for field in Fields::new(bytes) {
        let (number, value) = field?;
        match (number, value) {
            (MODEL_IR_VERSION, FieldValue::Varint(v)) => header.ir_version = Some(v as i64),
            (MODEL_GRAPH, FieldValue::Bytes(_)) => graph = true,
            (MODEL_OPSET_IMPORT, FieldValue::Bytes(inner)) => {
                let (mut domain, mut version) = (String::new(), 0_i64);
                for field in Fields::new(inner) {
                    match field? {
                        (OPSET_DOMAIN, FieldValue::Bytes(d)) => {
                            domain = std::str::from_utf8(d)
                                .map_err(|_| "opset domain is not UTF-8")?
                                .to_string();
                        }
                        (OPSET_VERSION, FieldValue::Varint(v)) => version = v as i64,
                        _ => {}
                    }
                }
                header.opsets.push((domain, version));
            }
            _ => {}
        }
    }
    if !graph {
        return Err("no graph");
    }
    Ok(header)
}

enum FieldValue<'a> {
    Varint(u64),
    Bytes(&'a [u8]),
    Fixed,
}

/// Iterator over `(field number, value)` of one protobuf message.
struct Fields<'a> {
    bytes: &'a [u8],
    failed: bool,
}

impl<'a> Fields<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, failed: false }
    }

    fn varint(&mut self) -> std::result::Result<u64, &'static str> {
        let mut value = 0_u64;
        for shift in (0..64).step_by(7) {
            let (&byte, rest) = self.bytes.split_first().ok_or("truncated varint")?;
            self.bytes = rest;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err("varint longer than 10 bytes")
    }

    fn take(&mut self, len: usize) -> std::result::Result<&'a [u8], &'static str> {
        if len > self.bytes.len() {
            return Err("truncated field");
        }
        let (head, rest) = self.bytes.split_at(len);
        self.bytes = rest;
        Ok(head)
    }

    fn field(&mut self) -> std::result::Result<(u64, FieldValue<'a>), &'static str> {
        let key = self.varint()?;
        let value = match key & 7 {
            VARINT => FieldValue::Varint(self.varint()?),
            FIXED64 => {
                self.take(8)?;
                FieldValue::Fixed
            }
            LENGTH_DELIMITED => {
                let len = usize::try_from(self.varint()?).map_err(|_| "field too long")?;
                FieldValue::Bytes(self.take(len)?)
            }
            FIXED32 => {
                self.take(4)?;
                FieldValue::Fixed
            }
            _ => return Err("unknown protobuf wire type"),
        };
        Ok((key >> 3, value))
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = std::result::Result<(u64, FieldValue<'a>), &'static str>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.bytes.is_empty() {
            return None;
        }
        let field = self.field();
        self.failed = field.is_err();
        Some(field)
    }
}

/// Checks a session's declared tensors against `specs`, in order: names, element types and shapes.
pub fn check_tensors(
    path: &Path,
    side: &str,
    declared: &[ort::value::Outlet],
    specs: &[TensorSpec],
) -> Result<()> {
    let names: Vec<&str> = declared.iter().map(ort::value::Outlet::name).collect();
    let wanted: Vec<&str> = specs.iter().map(|s| s.name).collect();
    if names != wanted {
        return Err(OnnxError::Mismatch {
            path: path.to_path_buf(),
            field: format!("{side} names"),
            expected: format!("{wanted:?}"),
            found: format!("{names:?}"),
        });
    }
    for (outlet, spec) in declared.iter().zip(specs) {
        let mismatch = |expected: String, found: String| OnnxError::Mismatch {
            path: path.to_path_buf(),
            field: format!("{side} {}", spec.name),
            expected,
            found,
        };
        let ty = outlet.dtype().tensor_type();
        if ty != Some(spec.ty) {
            return Err(mismatch(
                format!("element type {}", spec.ty),
                ty.map_or_else(|| "not a tensor".to_string(), |t| format!("element type {t}")),
            ));
        }
        let shape: Vec<i64> = outlet
            .dtype()
            .tensor_shape()
            .map(|s| s.to_vec())
            .unwrap_or_default();
        let fits = shape.len() == spec.shape.len()
            && shape.iter().zip(&spec.shape).all(|(&d, s)| match *s {
                Dim::Fixed(v) | Dim::Model { size: v, .. } => d == v,
                Dim::Dynamic => d < 0,
            });
        if !fits {
            return Err(mismatch(
                format!("shape {}", render_shape(&spec.shape)),
                format!("shape {}", render_found(&shape)),
            ));
        }
    }
    Ok(())
}

/// `[?, 64, ?, ?]`, followed by where each model width comes from: ` (dims.fmap = 64 in model.json)`.
fn render_shape(shape: &[Dim]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|d| match d {
            Dim::Fixed(v) | Dim::Model { size: v, .. } => v.to_string(),
            Dim::Dynamic => "?".to_string(),
        })
        .collect();
    let sources: Vec<String> = shape
        .iter()
        .filter_map(|d| match d {
            Dim::Model { field, size } => Some(format!("dims.{field} = {size}")),
            Dim::Fixed(_) | Dim::Dynamic => None,
        })
        .collect();
    if sources.is_empty() {
        format!("[{}]", dims.join(", "))
    } else {
        format!("[{}] ({} in model.json)", dims.join(", "), sources.join(", "))
    }
}

fn render_found(shape: &[i64]) -> String {
    let dims: Vec<String> = shape
        .iter()
        .map(|&d| if d < 0 { "?".to_string() } else { d.to_string() })
        .collect();
    format!("[{}]", dims.join(", "))
}
