// The extension finds libmujoco.so.3.17.0 in the `mujoco` wheel installed beside it
// (site-packages/mujoco/, a dependency of the package) and, in a development build, in the
// runtime scripts/setup_mujoco.sh unpacked.
fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
