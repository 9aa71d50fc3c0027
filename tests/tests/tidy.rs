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
    // The binaries (`csa`, `xtask`) sit on top; the libraries keep only library
    // dependencies (no clap, anyhow or tracing-subscriber, checked below).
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
        ("csa", &["csa-core", "tasks", "eval"]),
        ("python", &["mujoco", "csa-core", "tasks", "eval"]),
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
    // Command-line crates belong to the binaries (indicatif is not among them: `models`
    // draws its training bar itself).
    for member in members() {
        if member == "xtask" || member == "csa" {
            continue;
        }
        let (_, all) = our_dependencies(&member);
        for dep in ["clap", "anyhow", "tracing-subscriber"] {
            assert!(
                !all.contains(dep),
                "{member}/Cargo.toml depends on {dep}, a command-line crate: only the csa and \
                 xtask binaries may"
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
    // The binaries (xtask, csa) may; every other member is a library.
    for member in members() {
        if member == "xtask" || member == "csa" {
            continue;
        }
        let mut files = Vec::new();
        rust_files(&root().join(&member).join("src"), &mut files);
        for file in files {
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

/// A crate's modules, one per source file: `src/lib.rs` (or a binary's `main.rs`) is the
/// root, `a.rs` and `a/mod.rs` are `a`, `a/b.rs` is `a::b`.
struct ModuleTree {
    /// Module path (segments) → file.
    files: std::collections::BTreeMap<Vec<String>, PathBuf>,
}

impl ModuleTree {
    /// The modules under `dir`, a crate root's folder (`src`, or `src/bin/<name>`), without
    /// the binaries below it.
    fn of(dir: &Path, root_file: &str) -> ModuleTree {
        let mut files = std::collections::BTreeMap::new();
        let mut all = Vec::new();
        rust_files(dir, &mut all);
        for file in all {
            let rel = file.strip_prefix(dir).unwrap();
            let mut segments: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if segments.first().is_some_and(|s| s == "bin") && root_file == "lib.rs" {
                continue;
            }
            let last = segments.pop().unwrap();
            let stem = last.trim_end_matches(".rs").to_string();
            if segments.is_empty() && stem == root_file.trim_end_matches(".rs") {
                files.insert(Vec::new(), file);
            } else if stem == "mod" {
                files.insert(segments, file);
            } else if !(segments.is_empty() && (stem == "main" || stem == "lib")) {
                segments.push(stem);
                files.insert(segments, file);
            }
        }
        ModuleTree { files }
    }

    fn is_module(&self, path: &[String]) -> bool {
        self.files.contains_key(path)
    }
}

/// The code of a file without its `#[cfg(test)]` modules (their `super` is the file's own
/// module, and tests may import what they like).
fn without_test_modules(code: &str) -> String {
    let mut out = code.to_string();
    while let Some(at) = out.find("#[cfg(test)]") {
        let rest = &out[at..];
        let Some(open) = rest.find('{') else { break };
        let is_mod = rest[..open].contains("mod ");
        if !is_mod {
            out.replace_range(at..at + "#[cfg(test)]".len(), "");
            continue;
        }
        let mut depth = 0;
        let mut end = rest.len();
        for (i, c) in rest.char_indices().skip(open) {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        out.replace_range(at..at + end, "");
    }
    out
}

/// The paths a `use` tree names, expanded: `a::{b, c::{d, self}}` → `a::b`, `a::c::d`,
/// `a::c`; an alias keeps its path, and records `alias → path`.
fn expand_use_tree(tree: &str, prefix: &str, out: &mut Vec<(String, String)>) {
    let tree = tree.trim();
    if let Some(open) = tree.find('{') {
        let head = tree[..open].trim().trim_end_matches("::");
        let inner = &tree[open + 1..tree.rfind('}').unwrap_or(tree.len())];
        let base = join_path(prefix, head);
        let mut depth = 0;
        let mut start = 0;
        for (i, c) in inner.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    expand_use_tree(&inner[start..i], &base, out);
                    start = i + 1;
                }
                _ => {}
            }
        }
        expand_use_tree(&inner[start..], &base, out);
    } else if !tree.is_empty() {
        let (path, alias) = match tree.split_once(" as ") {
            Some((p, a)) => (p.trim(), a.trim()),
            None => (tree, tree.rsplit("::").next().unwrap_or(tree)),
        };
        let full = if path == "self" {
            prefix.to_string()
        } else {
            join_path(prefix, path)
        };
        let alias = if path == "self" {
            prefix.rsplit("::").next().unwrap_or(prefix)
        } else {
            alias
        };
        out.push((full, alias.to_string()));
    }
}

fn join_path(prefix: &str, path: &str) -> String {
    match (prefix.is_empty(), path.is_empty()) {
        (true, _) => path.to_string(),
        (_, true) => prefix.to_string(),
        _ => format!("{prefix}::{path}"),
    }
}

/// What a module file binds: the names its `use` items bring in (alias → the path as
/// written) and the items it defines itself.
#[derive(Debug, Default)]
struct Bindings {
    uses: Vec<(String, String)>,
    globs: Vec<String>,
    defined: BTreeSet<String>,
}

fn bindings_of(code: &str) -> Bindings {
    let mut b = Bindings::default();
    let mut rest = code;
    while let Some(at) = rest.find("use ") {
        let before = rest[..at].chars().last();
        let after = &rest[at + 4..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            rest = after;
            continue;
        }
        let end = after.find(';').unwrap_or(after.len());
        let mut expanded = Vec::new();
        expand_use_tree(&after[..end].replace('\n', " "), "", &mut expanded);
        for (path, alias) in expanded {
            if alias == "*" {
                b.globs.push(path.trim_end_matches("::*").to_string());
            } else {
                b.uses.push((alias, path));
            }
        }
        rest = &after[end..];
    }
    let tokens: Vec<&str> = code
        .split(|c: char| !(c.is_alphanumeric() || c == '_' || c == '!'))
        .filter(|w| !w.is_empty())
        .collect();
    for pair in tokens.windows(2) {
        if [
            "fn",
            "struct",
            "enum",
            "trait",
            "type",
            "const",
            "static",
            "union",
            "macro_rules!",
        ]
        .contains(&pair[0])
        {
            b.defined.insert(pair[1].to_string());
        }
    }
    b
}

/// A crate's modules with what each binds, to resolve paths to the file that defines them.
struct Resolver<'a> {
    tree: &'a ModuleTree,
    bindings: std::collections::BTreeMap<Vec<String>, Bindings>,
}

impl Resolver<'_> {
    /// The module file a path written in `module` depends on: the deepest module it names,
    /// or, for an item, the module that defines it (followed through `use` bindings, so a
    /// re-exported item resolves to its definition; the re-export itself is an edge of the
    /// file that writes it).
    fn resolve(&self, module: &[String], segments: &[&str], depth: usize) -> Option<Vec<String>> {
        if depth > 16 {
            return None;
        }
        let (mut at, rest): (Vec<String>, &[&str]) = match *segments.first()? {
            "crate" => (Vec::new(), &segments[1..]),
            "self" => (module.to_vec(), &segments[1..]),
            "super" => {
                let mut at = module.to_vec();
                let mut rest = segments;
                while rest.first() == Some(&"super") {
                    at.pop()?;
                    rest = &rest[1..];
                }
                (at, rest)
            }
            first => {
                let mut child = module.to_vec();
                child.push(first.to_string());
                if self.tree.is_module(&child) {
                    (child, &segments[1..])
                } else {
                    let b = self.bindings.get(module)?;
                    let (_, path) = b.uses.iter().find(|(alias, _)| alias == first)?;
                    let mut full: Vec<&str> = path.split("::").map(str::trim).collect();
                    full.extend_from_slice(&segments[1..]);
                    let parent = module.to_vec();
                    return self.resolve(&parent, &full, depth + 1);
                }
            }
        };
        let mut rest = rest;
        while let Some(s) = rest.first() {
            let mut next = at.clone();
            next.push(s.to_string());
            if self.tree.is_module(&next) {
                at = next;
                rest = &rest[1..];
            } else {
                break;
            }
        }
        // An item: where `at` binds it, if it does not define it itself.
        if let (Some(name), Some(b)) = (rest.first(), self.bindings.get(&at))
            && !b.defined.contains(*name)
        {
            if let Some((_, path)) = b.uses.iter().find(|(alias, _)| alias == name)
                && let Some(target) = self.resolve(
                    &at,
                    &path.split("::").map(str::trim).collect::<Vec<_>>(),
                    depth + 1,
                )
            {
                return Some(target);
            }
            for glob in &b.globs {
                let mut g: Vec<&str> = glob.split("::").map(str::trim).collect();
                g.push(name);
                if let Some(target) = self.resolve(&at, &g, depth + 1)
                    && self
                        .bindings
                        .get(&target)
                        .is_some_and(|t| t.defined.contains(*name))
                {
                    return Some(target);
                }
            }
        }
        Some(at)
    }
}

/// The files a module file refers to inside its crate: through `use` (re-exports
/// included) and through paths written in the code (`crate::a::f()`, `super::b::X`,
/// `child::Y`), each resolved to the file that defines what it names.
fn module_edges(resolver: &Resolver, module: &[String], code: &str) -> BTreeSet<Vec<String>> {
    let mut edges = BTreeSet::new();
    let b = &resolver.bindings[module];
    for (_, path) in &b.uses {
        let segments: Vec<&str> = path.split("::").map(str::trim).collect();
        if let Some(target) = resolver.resolve(module, &segments, 0) {
            edges.insert(target);
        }
    }
    for glob in &b.globs {
        let segments: Vec<&str> = glob.split("::").map(str::trim).collect();
        if let Some(target) = resolver.resolve(module, &segments, 0) {
            edges.insert(target);
        }
    }
    // Paths in the code: `a::b::c` where `a` is crate, self, super, a child or an import.
    let chars: Vec<char> = code.chars().collect();
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let mut i = 0;
    while i < chars.len() {
        let starts = (chars[i].is_alphabetic() || chars[i] == '_')
            && (i == 0 || !ident(chars[i - 1]))
            && !(i >= 2 && chars[i - 1] == ':' && chars[i - 2] == ':');
        if !starts {
            i += 1;
            continue;
        }
        let mut segments = Vec::new();
        let mut j = i;
        loop {
            let s = j;
            while j < chars.len() && ident(chars[j]) {
                j += 1;
            }
            segments.push(chars[s..j].iter().collect::<String>());
            if j + 2 < chars.len()
                && chars[j] == ':'
                && chars[j + 1] == ':'
                && (chars[j + 2].is_alphabetic() || chars[j + 2] == '_')
            {
                j += 2;
            } else {
                break;
            }
        }
        if segments.len() > 1 {
            let refs: Vec<&str> = segments.iter().map(String::as_str).collect();
            if let Some(target) = resolver.resolve(module, &refs, 0) {
                edges.insert(target);
            }
        }
        i = j.max(i + 1);
    }
    edges.remove(module);
    edges
}

/// A crate's module graph: each file and the files it depends on.
fn module_graph(
    tree: &ModuleTree,
) -> std::collections::BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let codes: std::collections::BTreeMap<Vec<String>, String> = tree
        .files
        .iter()
        .map(|(m, f)| {
            let code = without_test_modules(&code_of(&std::fs::read_to_string(f).unwrap()));
            (m.clone(), code)
        })
        .collect();
    let resolver = Resolver {
        tree,
        bindings: codes
            .iter()
            .map(|(m, c)| (m.clone(), bindings_of(c)))
            .collect(),
    };
    codes
        .iter()
        .map(|(m, c)| (m.clone(), module_edges(&resolver, m, c)))
        .collect()
}

/// The strongly connected components of more than one module (Tarjan's algorithm).
fn module_cycles(
    graph: &std::collections::BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
) -> Vec<Vec<Vec<String>>> {
    struct State<'a> {
        graph: &'a std::collections::BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        index: std::collections::BTreeMap<&'a Vec<String>, usize>,
        low: std::collections::BTreeMap<&'a Vec<String>, usize>,
        stack: Vec<&'a Vec<String>>,
        on_stack: BTreeSet<&'a Vec<String>>,
        next: usize,
        out: Vec<Vec<Vec<String>>>,
    }
    fn visit<'a>(s: &mut State<'a>, v: &'a Vec<String>) {
        s.index.insert(v, s.next);
        s.low.insert(v, s.next);
        s.next += 1;
        s.stack.push(v);
        s.on_stack.insert(v);
        for w in s.graph.get(v).into_iter().flatten() {
            let Some((w, _)) = s.graph.get_key_value(w) else {
                continue;
            };
            if !s.index.contains_key(w) {
                visit(s, w);
                let low = s.low[w].min(s.low[v]);
                s.low.insert(v, low);
            } else if s.on_stack.contains(w) {
                let low = s.index[w].min(s.low[v]);
                s.low.insert(v, low);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.clone());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.out.push(component);
            }
        }
    }
    let mut s = State {
        graph,
        index: Default::default(),
        low: Default::default(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        next: 0,
        out: Vec::new(),
    };
    for v in graph.keys() {
        if !s.index.contains_key(v) {
            visit(&mut s, v);
        }
    }
    s.out
}

/// Every crate root of a member: its library and each binary folder or file.
fn crate_roots(member: &str) -> Vec<(PathBuf, String)> {
    let src = root().join(member).join("src");
    let mut roots = Vec::new();
    if src.join("lib.rs").is_file() {
        roots.push((src.clone(), "lib.rs".to_string()));
    } else if src.join("main.rs").is_file() {
        roots.push((src.clone(), "main.rs".to_string()));
    }
    if let Ok(entries) = std::fs::read_dir(src.join("bin")) {
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_dir() && path.join("main.rs").is_file() {
                roots.push((path, "main.rs".to_string()));
            }
        }
    }
    roots
}

fn module_name(path: &[String]) -> String {
    if path.is_empty() {
        "crate".into()
    } else {
        path.join("::")
    }
}

/// Modules depend one way (DESIGN §12): no file of a crate reaches back to itself through
/// the files it imports, re-exports or names in its code.
#[test]
fn no_crate_has_a_module_level_import_cycle() {
    let mut found = Vec::new();
    for member in members() {
        for (dir, root_file) in crate_roots(&member) {
            let tree = ModuleTree::of(&dir, &root_file);
            let graph = module_graph(&tree);
            for cycle in module_cycles(&graph) {
                found.push(format!(
                    "{}: {}",
                    dir.strip_prefix(root()).unwrap().display(),
                    cycle
                        .iter()
                        .map(|m| module_name(m))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        }
    }
    assert!(
        found.is_empty(),
        "modules that import each other in a circle (make one of them depend on the other \
         only, or move what both need below them):\n{}",
        found.join("\n")
    );
}

/// The checker itself, on a crate made up for it: a re-export that closes a circle (as
/// `tasks`' `solver.rs` did with each task's solver), a circle through a path written in
/// the code, and a crate root whose re-exports are a facade, not a dependency.
#[test]
fn the_cycle_check_finds_circles_through_a_re_export_and_an_inline_path() {
    let dir = std::env::temp_dir().join(format!("csa-tidy-cycle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("a")).unwrap();
    let files = [
        (
            "lib.rs",
            "pub mod a;\npub mod b;\npub mod c;\npub mod d;\npub use d::Leaf;\n",
        ),
        (
            "a/mod.rs",
            "pub mod x;\npub use x::Thing;\npub struct Plan;\n",
        ),
        ("a/x.rs", "use super::Plan;\npub struct Thing(Plan);\n"),
        ("b.rs", "pub fn g() { crate::c::h(); }\n"),
        (
            "c.rs",
            "use super::b;\npub fn h() { let _ = crate::Leaf; }\nfn k() { b::g(); }\n",
        ),
        ("d.rs", "pub struct Leaf;\n"),
    ];
    for (name, text) in files {
        std::fs::write(dir.join(name), text).unwrap();
    }
    let tree = ModuleTree::of(&dir, "lib.rs");
    let graph = module_graph(&tree);
    std::fs::remove_dir_all(&dir).unwrap();
    let m = |s: &str| -> Vec<String> { s.split("::").map(String::from).collect() };
    // `crate::Leaf` is d's, through the root's re-export.
    assert!(graph[&m("c")].contains(&m("d")), "{graph:?}");
    assert!(!graph[&m("c")].contains(&Vec::new()), "{graph:?}");
    let cycles = module_cycles(&graph);
    assert_eq!(
        cycles,
        vec![vec![m("a"), m("a::x")], vec![m("b"), m("c")]],
        "{graph:?}"
    );
}

/// `docs/ADDING_A_KIND.md` quotes the worked example that `cargo test` compiles
/// (`eval/examples/adding_a_kind.rs`, between its `example:start` and `example:end` lines).
#[test]
fn the_kind_guide_quotes_the_compiled_example_exactly() {
    let example = std::fs::read_to_string(root().join("eval/examples/adding_a_kind.rs")).unwrap();
    let start =
        example.find("// example:start\n").expect("start marker") + "// example:start\n".len();
    let end = example.find("// example:end").expect("end marker");
    let module = &example[start..end];
    let guide = std::fs::read_to_string(root().join("docs/ADDING_A_KIND.md")).unwrap();
    assert!(
        guide.contains(&format!("```rust\n{module}```")),
        "docs/ADDING_A_KIND.md does not quote eval/examples/adding_a_kind.rs's module; copy it \
         between the markers into the guide's rust block"
    );
}
