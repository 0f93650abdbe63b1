//! Lets the extension module find MuJoCo where the PyPI wheel `mujoco==3.17.0` installs it:
//! the module is `site-packages/maple_rs/_native.*.so`, the library
//! `site-packages/mujoco/libmujoco.so.3.17.0`, so the rpath `$ORIGIN/../mujoco` reaches it
//! without `LD_LIBRARY_PATH` (the workspace's `.cargo/config.toml` rpath reaches
//! `third_party/mujoco/lib` only from `target/`).

fn main() {
    println!("cargo:rustc-link-arg-cdylib=-Wl,-rpath,$ORIGIN/../mujoco");
    println!("cargo:rerun-if-changed=build.rs");
}
