//! The typed errors of checkpoint and policy files: each kind of damage is its own variant,
//! naming the file, with the message `imfloco` prints.

use learn::nn::{Tensor, TensorError, write_tensors};
use learn::runner::{CheckpointError, TensorFile, check_checkpoint};
use std::collections::HashMap;
use std::path::PathBuf;

fn temp(name: &str, bytes: &[u8]) -> PathBuf {
    let p = std::env::temp_dir().join(format!("imfloco-ckpt-{name}-{}.safetensors", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn each_kind_of_damage_is_its_own_error() {
    let missing = std::env::temp_dir().join("imfloco-no-such-checkpoint.safetensors");
    assert!(matches!(TensorFile::open(&missing), Err(CheckpointError::Io { .. })));

    let text = temp("text", b"not a safetensors file");
    let err = TensorFile::open(&text).err().unwrap();
    assert!(matches!(err, CheckpointError::Format { .. }), "{err:?}");
    assert!(err.to_string().starts_with(&text.display().to_string()), "{err}");

    // Written with its checksums, then one byte of a tensor flipped.
    let meta: HashMap<String, String> = [("iteration".to_string(), "7".to_string())].into();
    let mut bytes = write_tensors(&[Tensor::f32("w", vec![4], &[1.0, 2.0, 3.0, 4.0])], Some(meta)).unwrap();
    let good = temp("good", &bytes);
    let file = TensorFile::open(&good).unwrap();
    assert_eq!(file.parse::<u64>("iteration").unwrap(), 7);
    assert!(matches!(file.get("rng"), Err(CheckpointError::MissingKey { key, .. }) if key == "rng"));
    assert!(matches!(file.parse::<u64>("content_fnv1a64"), Err(CheckpointError::Format { .. })));
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    let damaged = temp("damaged", &bytes);
    let err = TensorFile::open(&damaged).err().unwrap();
    assert!(matches!(err, CheckpointError::Checksum { .. }), "{err:?}");
    assert!(err.to_string().contains("damaged"), "{err}");

    // Another tool's file (no checksums) with an infinity in a tensor.
    let mut raw = Vec::new();
    for v in [1.0f32, f32::INFINITY] {
        raw.extend_from_slice(&v.to_le_bytes());
    }
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2], &raw).unwrap();
    let inf = temp("inf", &safetensors::serialize(vec![("x".to_string(), view)], None).unwrap());
    let err = check_checkpoint(&inf).unwrap_err();
    assert!(
        matches!(&err, CheckpointError::Tensor { cause: TensorError::NonFinite { name, index: 1, .. }, .. } if name == "x"),
        "{err:?}"
    );
    for p in [text, good, damaged, inf] {
        let _ = std::fs::remove_file(p);
    }
}
