//! With the `mujoco` feature: refuse to build without MuJoCo's library, saying how to get it,
//! and give the binaries an rpath to it so they run without LD_LIBRARY_PATH.

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or_default();
    let lib = std::path::Path::new(&dir).join("libmujoco.so");
    if dir.is_empty() || !lib.exists() {
        panic!(
            "the `mujoco` feature needs MuJoCo 3.17's library at {}: run scripts/mujoco-lib.sh \
             (it installs PyPI's mujoco==3.17.0 wheel into target/mujoco), or set \
             MUJOCO_DYNAMIC_LINK_DIR to a folder holding libmujoco.so of MuJoCo 3.17.0",
            lib.display()
        );
    }
    let dir = std::fs::canonicalize(&dir).unwrap_or_else(|_| dir.into());
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}
