//! imfloco's bottom crate: what every crate above needs and none of them owns — files written
//! atomically, and the FNV-1a content hash that identifies a file (a checkpoint's content, the
//! robot model a policy was trained on).

use std::path::{Path, PathBuf};

/// A file that could not be written: its path and the operating system's reason.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {cause}", path.display())]
pub struct WriteError {
    pub path: PathBuf,
    pub cause: std::io::Error,
}

/// Writes `bytes` to `path` atomically: into `path` with `.partial` appended to its extension,
/// then renamed, so a reader never sees half a file; a failed write (a full disk) leaves no
/// partial file behind. The error names the path.
pub fn write_atomic(path: &Path, bytes: impl AsRef<[u8]>) -> Result<(), WriteError> {
    let ext = path.extension().map_or("partial".to_string(), |e| format!("{}.partial", e.to_string_lossy()));
    let tmp = path.with_extension(ext);
    let failed = |at: &Path, cause| {
        let _ = std::fs::remove_file(&tmp);
        WriteError { path: at.to_path_buf(), cause }
    };
    std::fs::write(&tmp, bytes).map_err(|e| failed(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| failed(path, e))
}

/// A name that is not one of a fixed set (a terrain, a gait): what it names, the name, the
/// choices.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} '{name}' ({choices})")]
pub struct UnknownName {
    pub what: &'static str,
    pub name: String,
    pub choices: &'static str,
}

/// FNV-1a, 64 bit: a content hash that identifies a file (the robot model a policy was
/// trained on, a checkpoint's tensors) and detects damage, not tampering.
#[derive(Debug, Clone, Copy)]
pub struct Fnv1a64(u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv1a64 {
    pub fn update(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }

    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// The FNV-1a hash of `bytes`, hex.
pub fn fnv1a64_hex(bytes: &[u8]) -> String {
    let mut h = Fnv1a64::default();
    h.update(bytes);
    h.hex()
}
