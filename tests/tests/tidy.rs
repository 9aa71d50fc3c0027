//! The workspace's invariants as tests (rust-analyzer's `tidy.rs`): they read the sources and
//! manifests, so a rule in ARCHITECTURE.md or DESIGN §2 cannot drift from the code.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests lives in the workspace root")
        .to_path_buf()
}

/// The workspace members, from the root manifest.
fn members() -> Vec<String> {
    let manifest: toml::Table =
        toml::from_str(&std::fs::read_to_string(root().join("Cargo.toml")).unwrap()).unwrap();
    manifest["workspace"]["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap().to_string())
        .collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries {
        let path = entry.unwrap().path();
        if path.is_dir() {
            if path.file_name().is_some_and(|n| n == "target") {
                continue;
            }
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a Rust file without its comments (line comments and doc comments; no block
/// comments are used in this workspace) and without string literals' contents, so a rule
/// named in prose is not mistaken for code that breaks it.
fn code_of(text: &str) -> String {
    let mut out = String::new();
    for line in text.lines() {
        let mut in_str = false;
        let mut prev = ' ';
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            if !in_str && c == '/' && chars.peek() == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' {
                in_str = !in_str;
                out.push(c);
            } else if !in_str {
                out.push(c);
            }
            prev = c;
        }
        out.push('\n');
    }
    out
}

fn words(code: &str) -> BTreeSet<&str> {
    code.split(|c: char| !(c.is_alphanumeric() || c == '_'))
        .filter(|w| !w.is_empty())
        .collect()
}

/// Crates of ours that each crate's manifest names, in any dependency table.
fn our_dependencies(member: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let text = std::fs::read_to_string(root().join(member).join("Cargo.toml")).unwrap();
    let manifest: toml::Table = toml::from_str(&text).unwrap();
    let ours: BTreeSet<String> = members()
        .iter()
        .map(|m| package_name(m))
        .collect::<BTreeSet<_>>();
    let mut deps = BTreeSet::new();
    let mut all = BTreeSet::new();
    for table in ["dependencies", "dev-dependencies", "build-dependencies"] {
        if let Some(t) = manifest.get(table).and_then(|t| t.as_table()) {
            for name in t.keys() {
                all.insert(name.clone());
                if ours.contains(name) {
                    deps.insert(name.clone());
                }
            }
        }
    }
    (deps, all)
}

fn package_name(member: &str) -> String {
    let text = std::fs::read_to_string(root().join(member).join("Cargo.toml")).unwrap();
    let manifest: toml::Table = toml::from_str(&text).unwrap();
    manifest["package"]["name"].as_str().unwrap().to_string()
}

/// DESIGN §2's table: which crates of ours each folder may depend on.
#[test]
fn every_manifest_keeps_the_dependency_rules_of_design_section_2() {
    let may: &[(&str, &[&str])] = &[
        ("mujoco-sys", &[]),
        ("mujoco", &["mujoco-sys"]),
        ("csa-core", &[]),
        ("tasks", &["mujoco", "csa-core"]),
        ("vision", &["mujoco", "csa-core"]),
        ("models", &["csa-core"]),
        ("eval", &["mujoco", "csa-core", "tasks", "vision", "models"]),
        (
            "tests",
            &["mujoco", "csa-core", "tasks", "vision", "models", "eval"],
        ),
        ("xtask", &[]),
    ];
    let listed: BTreeSet<&str> = may.iter().map(|(m, _)| *m).collect();
    for member in members() {
        assert!(
            listed.contains(member.as_str()),
            "{member} is a workspace member that DESIGN §2 (and this test) does not list"
        );
    }
    for (member, allowed) in may {
        let (deps, _) = our_dependencies(member);
        for dep in &deps {
            assert!(
                allowed.contains(&dep.as_str()),
                "{member}/Cargo.toml depends on {dep}; DESIGN §2 allows only {allowed:?}"
            );
        }
        if *member != "mujoco" {
            assert!(
                !deps.contains("mujoco-sys"),
                "{member} uses mujoco-sys; only mujoco may"
            );
        }
    }
    // csa-core: numeric crates and plumbing only, and nothing that reaches C.
    let (_, all) = our_dependencies("csa-core");
    for dep in &all {
        assert!(
            [
                "faer",
                "nalgebra",
                "rand",
                "rand_chacha",
                "rustfft",
                "serde",
                "thiserror",
                "toml",
                "approx",
                "criterion",
                "proptest",
            ]
            .contains(&dep.as_str()),
            "csa-core depends on {dep}: DESIGN §2 allows numeric crates only (and serde, toml, \
             thiserror for its specs and errors)"
        );
    }
}

#[test]
fn every_crate_inherits_the_workspace_lints() {
    for member in members() {
        let text = std::fs::read_to_string(root().join(&member).join("Cargo.toml")).unwrap();
        let manifest: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(
            manifest
                .get("lints")
                .and_then(|l| l.get("workspace"))
                .and_then(|w| w.as_bool()),
            Some(true),
            "{member}/Cargo.toml lacks `[lints] workspace = true`"
        );
    }
    let manifest: toml::Table =
        toml::from_str(&std::fs::read_to_string(root().join("Cargo.toml")).unwrap()).unwrap();
    assert_eq!(
        manifest["workspace"]["lints"]["rust"]["unsafe_code"].as_str(),
        Some("deny"),
        "the root manifest must deny unsafe_code for every crate"
    );
}

/// Only `mujoco-sys` and `mujoco` contain `unsafe`, and only they lift the workspace's
/// `unsafe_code = "deny"`.
#[test]
fn unsafe_code_lives_only_in_mujoco_sys_and_mujoco() {
    let mut offenders = Vec::new();
    for member in members() {
        let mut files = Vec::new();
        rust_files(&root().join(&member), &mut files);
        let exempt = member == "mujoco-sys" || member == "mujoco";
        for file in files {
            let code = code_of(&std::fs::read_to_string(&file).unwrap());
            let lifts =
                code.contains("allow(unsafe_code") || code.contains("allow(\n    unsafe_code");
            if !exempt && (words(&code).contains("unsafe") || lifts) {
                offenders.push(file.display().to_string());
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "unsafe outside mujoco-sys and mujoco: {offenders:?}"
    );
    for lib in ["mujoco-sys/src/lib.rs", "mujoco/src/lib.rs"] {
        let code = code_of(&std::fs::read_to_string(root().join(lib)).unwrap());
        assert!(
            code.contains("unsafe_code"),
            "{lib} should allow unsafe_code, with a reason"
        );
    }
}

/// `csa-core` is pure: no file, network or process IO, no environment, no FFI.
#[test]
fn csa_core_has_no_file_io_or_ffi() {
    let mut files = Vec::new();
    rust_files(&root().join("csa-core/src"), &mut files);
    assert!(!files.is_empty());
    let banned = [
        "std::fs",
        "fs::",
        "File::",
        "std::net",
        "std::process",
        "std::env",
        "extern \"C\"",
        "#[link",
        "libc",
        "unsafe",
        "OpenOptions",
        "read_to_string(",
    ];
    for file in files {
        let code = code_of(&std::fs::read_to_string(&file).unwrap());
        for b in banned {
            assert!(
                !code.contains(b),
                "{} uses `{b}`; csa-core does no IO and no FFI (ARCHITECTURE, invariants)",
                file.display()
            );
        }
    }
}

/// `anyhow` only in binaries (ARCHITECTURE, cross-cutting concerns): libraries return their
/// own error types.
#[test]
fn libraries_do_not_use_anyhow() {
    for member in members() {
        if member == "xtask" {
            continue;
        }
        let mut files = Vec::new();
        rust_files(&root().join(&member).join("src"), &mut files);
        for file in files {
            if file.components().any(|c| c.as_os_str() == "bin") {
                continue;
            }
            let code = code_of(&std::fs::read_to_string(&file).unwrap());
            assert!(
                !words(&code).contains("anyhow"),
                "{} uses anyhow; libraries have a thiserror enum in error.rs",
                file.display()
            );
        }
    }
}

#[test]
fn the_comment_stripper_sees_code_and_ignores_prose() {
    let code = code_of("let a = 1; // unsafe here\n/// no file IO: std::fs\nlet s = \"unsafe\";\n");
    assert!(
        !code.contains("unsafe") && !code.contains("std::fs"),
        "{code}"
    );
    assert!(words(&code_of("unsafe { x }\n")).contains("unsafe"));
}
