//! Generates bindings over the installed MuJoCo headers, compiles the error-trapping C shim and
//! emits the link flags. Reads only the variables it declares with `rerun-if-env-changed`, and
//! writes only into `OUT_DIR`.

use std::env;
use std::path::PathBuf;

const DEFAULT_INCLUDE_DIR: &str = "/usr/include";

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-changed=csrc/shim.h");
    println!("cargo:rerun-if-changed=csrc/shim.c");
    println!("cargo:rerun-if-changed=csrc/egl.c");

    // MUJOCO_INCLUDE_DIR points at the folder holding `mujoco/mujoco.h` or at that `mujoco`
    // folder itself; both spellings are accepted because both appear in the wild.
    let include_root = match env::var("MUJOCO_INCLUDE_DIR") {
        Ok(dir) => {
            let dir = PathBuf::from(dir);
            if dir.join("mujoco.h").is_file() {
                dir.parent().map(PathBuf::from).unwrap_or(dir)
            } else {
                dir
            }
        }
        Err(_) => PathBuf::from(DEFAULT_INCLUDE_DIR),
    };
    let header = include_root.join("mujoco").join("mujoco.h");
    if !header.is_file() {
        panic!(
            "MuJoCo headers not found at {}: install Debian's libmujoco-dev \
             (`apt-get install libmujoco-dev`) or set MUJOCO_INCLUDE_DIR",
            header.display()
        );
    }

    if let Ok(lib_dir) = env::var("MUJOCO_LIB_DIR") {
        println!("cargo:rustc-link-search=native={lib_dir}");
    }
    println!("cargo:rustc-link-lib=dylib=mujoco");
    let render = env::var_os("CARGO_FEATURE_EGL").is_some();
    if render {
        println!("cargo:rustc-link-lib=dylib=EGL");
    }

    let mut shim = cc::Build::new();
    shim.file("csrc/shim.c")
        .include(&include_root)
        .include("csrc")
        .flag_if_supported("-std=c11")
        .warnings(true);
    if render {
        shim.file("csrc/egl.c");
    }
    shim.compile("csa_mujoco_shim");

    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let bindings = bindgen::Builder::default()
        .header("csrc/shim.h")
        .clang_arg(format!("-I{}", include_root.display()))
        .allowlist_function("mj.*")
        .allowlist_function("mju_.*")
        .allowlist_function("mjv_.*")
        .allowlist_function("mjr_.*")
        .allowlist_function("csa_.*")
        .allowlist_type("mj.*")
        .allowlist_type("csa_.*")
        .allowlist_var("mj.*")
        .allowlist_var("mju_.*")
        .blocklist_function("mju_error.*")
        .blocklist_function("mju_warning.*")
        .size_t_is_usize(true)
        .derive_default(true)
        .layout_tests(false)
        .generate_comments(false)
        .generate()
        .unwrap_or_else(|err| {
            panic!(
                "bindgen failed on {}: {err}; it needs libclang and clang's builtin headers \
                 (`apt-get install libclang-dev`)",
                header.display()
            )
        });
    bindings
        .write_to_file(out.join("bindings.rs"))
        .expect("write bindings into OUT_DIR");
}
