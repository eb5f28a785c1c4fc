//! Atomic writes: a reader never sees half a file, and a failed write leaves no partial file.

#[test]
fn atomic_writes_leave_no_partial_file() {
    let dir = std::env::temp_dir().join(format!("imfloco-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("out.json");
    sim::write_atomic(&path, b"{}").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"{}");
    assert!(!dir.join("out.json.partial").exists());
    // The rename fails (the target is a non-empty folder): the partial file is removed and the
    // error names the path.
    let blocked = dir.join("blocked.json");
    std::fs::create_dir_all(blocked.join("inside")).unwrap();
    let err = sim::write_atomic(&blocked, b"data").unwrap_err();
    assert_eq!(err.path, blocked);
    assert!(err.to_string().contains("blocked.json"), "{err}");
    assert!(!dir.join("blocked.json.partial").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
