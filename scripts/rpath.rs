//! Shared build script: bakes MuJoCo's library directory into binaries, tests and doc-tests as an
//! rpath. `cargo::rustc-link-arg` does not reach dependents, so every crate that links libmujoco
//! (through bc3-envs) and has a binary or test names this file as its `build`.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    println!("cargo::rerun-if-changed=../scripts/rpath.rs");
    match std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        Ok(dir) => println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}"),
        Err(_) => println!(
            "cargo::warning=MUJOCO_DYNAMIC_LINK_DIR is unset: run scripts/bootstrap.sh (the project's .cargo/config.toml sets it)"
        ),
    }
}
