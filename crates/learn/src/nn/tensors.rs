//! Named tensors in safetensors files: reading with dtype and shape checks, writing with
//! the content and whole-file checksums, and what a loaded file's checksums cover.

use super::Real;

/// Element types a [`Tensor`] can hold.
pub trait IntoTensor: Real {
    fn tensor(name: String, shape: Vec<usize>, data: &[Self]) -> Tensor;
}

impl IntoTensor for f32 {
    fn tensor(name: String, shape: Vec<usize>, data: &[f32]) -> Tensor {
        Tensor::f32(name, shape, data)
    }
}

impl IntoTensor for f64 {
    fn tensor(name: String, shape: Vec<usize>, data: &[f64]) -> Tensor {
        Tensor::f64(name, shape, data)
    }
}

/// What is wrong with a tensor a loader asked for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TensorError {
    #[error("tensor '{0}' is missing")]
    Missing(String),
    #[error("tensor '{name}' has shape {found:?}, expected {expected:?}")]
    Shape { name: String, found: Vec<usize>, expected: Vec<usize> },
    #[error("tensor '{name}' has dtype {found}, expected {expected}")]
    Dtype { name: String, found: String, expected: String },
    /// A NaN or infinity: a diverged training's state.
    #[error("tensor '{name}' holds a non-finite value ({value}) at index {index}")]
    NonFinite { name: String, value: String, index: usize },
    /// A non-finite value in a tensor about to be written (a diverged training).
    #[error("tensor '{name}' holds a non-finite value at index {index} (training diverged); not written")]
    Diverged { name: String, index: usize },
    /// Bytes that are not safetensors, or a tensor safetensors cannot encode.
    #[error("{0}")]
    Format(String),
}

/// A file whose checksum does not match the one it was written with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChecksumError {
    #[error(
        "header checksum {got} does not match the {want} it was written with: its config or counters were changed"
    )]
    Header { got: String, want: String },
    #[error("content checksum {got} does not match the {want} it was written with: the file is damaged")]
    Content { got: String, want: String },
}

/// Reads tensor `name` into `target`, checking dtype and shape.
pub fn read_tensor<T: Real>(
    tensors: &safetensors::SafeTensors,
    name: &str,
    shape: &[usize],
    target: &mut [T],
) -> Result<(), TensorError> {
    let t = tensors.tensor(name).map_err(|_| TensorError::Missing(name.to_string()))?;
    if t.shape() != shape {
        return Err(TensorError::Shape {
            name: name.into(),
            found: t.shape().to_vec(),
            expected: shape.to_vec(),
        });
    }
    if t.dtype() != T::DTYPE {
        let (found, expected) = (format!("{:?}", t.dtype()), format!("{:?}", T::DTYPE));
        return Err(TensorError::Dtype { name: name.into(), found, expected });
    }
    let size = std::mem::size_of::<T>();
    for (index, (dst, chunk)) in target.iter_mut().zip(t.data().chunks_exact(size)).enumerate() {
        *dst = T::from_le_bytes(chunk);
        if !dst.to_f64().is_finite() {
            return Err(TensorError::NonFinite { name: name.into(), value: format!("{:?}", *dst), index });
        }
    }
    Ok(())
}

/// A tensor's values.
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// A named tensor, as saved in safetensors files.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: TensorData,
}

impl Tensor {
    pub fn f32(name: impl Into<String>, shape: Vec<usize>, data: &[f32]) -> Self {
        Self { name: name.into(), shape, data: TensorData::F32(data.to_vec()) }
    }

    pub fn f64(name: impl Into<String>, shape: Vec<usize>, data: &[f64]) -> Self {
        Self { name: name.into(), shape, data: TensorData::F64(data.to_vec()) }
    }
}

/// The metadata key of a file's content checksum.
pub const CHECKSUM_KEY: &str = "content_fnv1a64";

/// FNV-1a (64 bit) over every tensor's name and bytes, in name order: detects a file damaged
/// after it was written (not tampering).
fn content_checksum<'a>(named: impl Iterator<Item = (&'a str, &'a [u8])>) -> String {
    let mut h = util::Fnv1a64::default();
    for (name, bytes) in named {
        h.update(name.as_bytes());
        h.update(bytes);
    }
    h.hex()
}

/// The metadata key of the whole file's checksum: every other metadata entry (the config, the
/// counters, the content checksum, which covers every tensor) in key order.
pub const FILE_CHECKSUM_KEY: &str = "file_fnv1a64";

fn file_checksum(metadata: &std::collections::HashMap<String, String>) -> String {
    let mut entries: Vec<(&String, &String)> =
        metadata.iter().filter(|(k, _)| *k != FILE_CHECKSUM_KEY).collect();
    entries.sort();
    let mut h = util::Fnv1a64::default();
    for (k, v) in entries {
        h.update(k.as_bytes());
        h.update(&[0]);
        h.update(v.as_bytes());
        h.update(&[0]);
    }
    h.hex()
}

/// How much of a file its checksums cover.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrity {
    /// Header and tensors (files written from the header checksum on).
    Whole,
    /// The tensors only: the header (config, normaliser sizes, counters) is not checked.
    TensorsOnly,
    /// Nothing (files written before checksums existed).
    Unchecked,
}

impl Integrity {
    /// A warning for a file whose header is not covered, naming it; `None` for a whole one.
    pub fn warning(&self, path: &std::path::Path) -> Option<String> {
        let what = match self {
            Integrity::Whole => return None,
            Integrity::TensorsOnly => "its checksum covers the tensors, not the header",
            Integrity::Unchecked => "it has no checksum",
        };
        Some(format!(
            "warning: {}: written by an older imfloco, {what}: its config and counters are used unchecked",
            path.display()
        ))
    }
}

/// Checks a loaded file against the checksums it was written with: the whole file's (header
/// included) where it has one, the tensors' in any case where present.
pub fn verify_checksum(
    st: &safetensors::SafeTensors,
    metadata: &std::collections::HashMap<String, String>,
) -> Result<Integrity, ChecksumError> {
    if let Some(want) = metadata.get(FILE_CHECKSUM_KEY) {
        let got = file_checksum(metadata);
        if &got != want {
            return Err(ChecksumError::Header { got, want: want.clone() });
        }
    }
    let Some(want) = metadata.get(CHECKSUM_KEY) else { return Ok(Integrity::Unchecked) };
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    let views: Vec<(String, safetensors::tensor::TensorView)> =
        names.into_iter().filter_map(|n| st.tensor(&n).ok().map(|t| (n, t))).collect();
    let got = content_checksum(views.iter().map(|(n, t)| (n.as_str(), t.data())));
    if &got != want {
        return Err(ChecksumError::Content { got, want: want.clone() });
    }
    Ok(if metadata.contains_key(FILE_CHECKSUM_KEY) { Integrity::Whole } else { Integrity::TensorsOnly })
}

/// Writes tensors (and string metadata) to a safetensors buffer; with metadata, a content
/// checksum is added to it.
pub fn write_tensors(
    tensors: &[Tensor],
    metadata: Option<std::collections::HashMap<String, String>>,
) -> Result<Vec<u8>, TensorError> {
    for t in tensors {
        let bad = match &t.data {
            TensorData::F32(v) => v.iter().position(|x| !x.is_finite()),
            TensorData::F64(v) => v.iter().position(|x| !x.is_finite()),
        };
        if let Some(index) = bad {
            return Err(TensorError::Diverged { name: t.name.clone(), index });
        }
    }
    let encoded: Vec<(safetensors::Dtype, Vec<u8>)> = tensors
        .iter()
        .map(|t| {
            let mut b = Vec::new();
            match &t.data {
                TensorData::F32(v) => {
                    v.iter().for_each(|x| Real::to_le_bytes(*x, &mut b));
                    (safetensors::Dtype::F32, b)
                }
                TensorData::F64(v) => {
                    v.iter().for_each(|x| Real::to_le_bytes(*x, &mut b));
                    (safetensors::Dtype::F64, b)
                }
            }
        })
        .collect();
    let mut metadata = metadata;
    if let Some(m) = metadata.as_mut() {
        let mut named: Vec<(&str, &[u8])> =
            tensors.iter().zip(&encoded).map(|(t, (_, b))| (t.name.as_str(), b.as_slice())).collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        m.insert(CHECKSUM_KEY.into(), content_checksum(named.into_iter()));
        let whole = file_checksum(m);
        m.insert(FILE_CHECKSUM_KEY.into(), whole);
    }
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .zip(&encoded)
        .map(|(t, (dtype, b))| {
            safetensors::tensor::TensorView::new(*dtype, t.shape.clone(), b)
                .map(|v| (t.name.clone(), v))
                .map_err(|e| TensorError::Format(format!("tensor '{}': {e}", t.name)))
        })
        .collect::<Result<_, _>>()?;
    safetensors::serialize(views, metadata).map_err(|e| TensorError::Format(e.to_string()))
}
