//! `cargo xtask python`: the `csa` Python package (`python/`): its wheel built by maturin
//! (from PyPI, in a build virtual environment under `target/python/`) over the `csa-py`
//! extension crate, with the dev profile into the workspace's target directory, so it reuses
//! what the test build compiled; then installed into `target/python/venv`.
//!
//! The test step (`cargo xtask test`) installs the wheel into a fresh virtual environment
//! with gymnasium, numpy, pytest, h5py, pyarrow and pandas (PyPI only), checks that
//! `import csa` works from a fresh shell, runs `python/tests` with `CSA_BIN` pointing at the
//! test build's `csa` binary, and `python -m csa.bench --quick`.
//!
//! How the wheel finds MuJoCo: it links Debian's `libmujoco.so.2.2.2`, which lives in the
//! loader's default path (`/usr/lib/x86_64-linux-gnu`), so neither an rpath nor
//! `LD_LIBRARY_PATH` is needed; a MuJoCo elsewhere (`MUJOCO_LIB_DIR`) needs that folder on
//! `LD_LIBRARY_PATH`. The wheel reads the task scenes from this checkout (`tasks/assets`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail};

use crate::process::run;

/// What the build environment gets from PyPI.
const BUILD_PACKAGES: &[&str] = &["maturin>=1.9.4,<2"];
/// What the test environment gets from PyPI beside the wheel.
const TEST_PACKAGES: &[&str] = &["gymnasium", "numpy", "pytest", "h5py", "pyarrow", "pandas"];

/// The workspace's target directory (`CARGO_TARGET_DIR` if set, as cargo and maturin read it).
fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from)
}

/// Debian's interpreter (python3-venv makes its virtual environments), else `python3`.
fn system_python() -> PathBuf {
    let debian = PathBuf::from("/usr/bin/python3");
    if debian.is_file() {
        debian
    } else {
        PathBuf::from("python3")
    }
}

/// A virtual environment at `dir` (created if missing, or afresh) with `packages` from PyPI.
fn venv(dir: &Path, fresh: bool, packages: &[&str]) -> Result<PathBuf> {
    if fresh && dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("cannot remove {}", dir.display()))?;
    }
    let python = dir.join("bin/python");
    if !python.is_file() {
        run(Command::new(system_python()).args(["-m", "venv"]).arg(dir))?;
    }
    if !packages.is_empty() {
        run(Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .args(packages))?;
    }
    Ok(python)
}

/// The crates a wheel build after the test build compiles: the extension and what only it
/// uses. Anything else compiled means its features resolve otherwise than in the test build
/// (maturin builds `csa-py` alone), so every crate above it compiles twice.
const EXTENSION_ONLY: &[&str] = &[
    "csa-py",
    "numpy",
    "pyo3",
    "pyo3-build-config",
    "pyo3-ffi",
    "pyo3-macros",
    "pyo3-macros-backend",
    "target-lexicon",
];

/// Runs maturin, echoing its output, and returns the crates cargo compiled.
fn run_maturin(command: &mut Command) -> Result<Vec<String>> {
    use std::io::BufRead;
    eprintln!("xtask: {command:?}");
    let mut child = command
        .stderr(std::process::Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot run {command:?}"))?;
    let mut compiled = Vec::new();
    if let Some(stderr) = child.stderr.take() {
        for line in std::io::BufReader::new(stderr).lines() {
            let line = line.context("cannot read maturin's output")?;
            eprintln!("{line}");
            if let Some(rest) = line.trim_start().strip_prefix("Compiling ") {
                compiled.extend(rest.split_whitespace().next().map(str::to_string));
            }
        }
    }
    let status = child.wait().context("maturin did not finish")?;
    if !status.success() {
        bail!("{command:?} failed ({status})");
    }
    Ok(compiled)
}

/// Builds the wheel (dev profile) and returns its path. With `after_tests`, fails if the
/// build compiled more than [`EXTENSION_ONLY`]: the test build's crates must be reused.
fn build_wheel(root: &Path, after_tests: bool) -> Result<PathBuf> {
    let dir = target_dir(root).join("python");
    let python = venv(&dir.join("build-venv"), false, BUILD_PACKAGES)?;
    let wheels = dir.join("wheels");
    if wheels.exists() {
        std::fs::remove_dir_all(&wheels)
            .with_context(|| format!("cannot remove {}", wheels.display()))?;
    }
    let started = Instant::now();
    let compiled = run_maturin(
        Command::new(dir.join("build-venv/bin/maturin"))
            .args(["build", "--profile", "dev", "--compatibility", "linux"])
            // The wheel links the system's MuJoCo, EGL and HDF5, not copies of them.
            .args(["--auditwheel", "skip"])
            .arg("--manifest-path")
            .arg(root.join("python/Cargo.toml"))
            .arg("--interpreter")
            .arg(&python)
            .arg("--out")
            .arg(&wheels),
    )?;
    eprintln!(
        "xtask: python: wheel built in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    let twice: Vec<&String> = compiled
        .iter()
        .filter(|c| !EXTENSION_ONLY.contains(&c.as_str()))
        .collect();
    if after_tests && !twice.is_empty() {
        bail!(
            "the wheel build compiled {} again after the test build: csa-py alone resolves \
             their features (or a dependency's) otherwise than the whole workspace does. Align \
             them in python/Cargo.toml's feature list (compare the units of `cargo test \
             --workspace --no-run --unit-graph` with `cargo rustc -p csa-py --lib --profile \
             dev --unit-graph`, both with -Z unstable-options)",
            twice
                .iter()
                .map(|c| c.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let wheel = std::fs::read_dir(&wheels)
        .with_context(|| format!("cannot read {}", wheels.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|e| e == "whl"));
    wheel.with_context(|| format!("maturin left no wheel in {}", wheels.display()))
}

/// Installs `wheel` into the environment of `python`, replacing an earlier build.
fn install(python: &Path, wheel: &Path) -> Result<()> {
    run(Command::new(python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
        ])
        .args(["--force-reinstall", "--no-deps"])
        .arg(wheel))
}

/// `import csa` from a fresh shell: no variables but a minimal PATH, outside the checkout.
fn check_import(python: &Path) -> Result<()> {
    let out = Command::new(python)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .current_dir(std::env::temp_dir())
        .args(["-c", "import csa, gymnasium; gymnasium.make('csa/PickCube-v1').reset(seed=0); print(csa.TASKS)"])
        .output()
        .with_context(|| format!("cannot run {}", python.display()))?;
    if !out.status.success() {
        bail!(
            "`import csa` fails from a fresh shell:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    eprintln!(
        "xtask: python: import csa from a fresh shell: {}",
        String::from_utf8_lossy(&out.stdout).trim()
    );
    Ok(())
}

/// `cargo xtask python`: builds the wheel and installs it into `target/python/venv`.
pub fn python(root: &Path) -> Result<()> {
    let wheel = build_wheel(root, false)?;
    let env = target_dir(root).join("python/venv");
    let python = venv(&env, false, &["gymnasium", "numpy"])?;
    install(&python, &wheel)?;
    check_import(&python)?;
    eprintln!(
        "xtask: python: installed {} into {}; `source {}/bin/activate`",
        wheel.display(),
        env.display(),
        env.display()
    );
    Ok(())
}

/// The test step: the wheel into a fresh environment, then the Python suite and the quick
/// bench, with `CSA_BIN` at the test build's `csa`.
pub fn test(root: &Path) -> Result<()> {
    let started = Instant::now();
    let wheel = build_wheel(root, true)?;
    let python = venv(
        &target_dir(root).join("python/test-venv"),
        true,
        TEST_PACKAGES,
    )?;
    install(&python, &wheel)?;
    check_import(&python)?;
    let csa = target_dir(root).join("debug/csa");
    // From the workspace root, through the pytest script: `python -m pytest` would put the
    // working directory first on sys.path, where python/csa (without its extension) could
    // shadow the installed package.
    let bin = python.with_file_name("pytest");
    run(Command::new(&bin)
        .current_dir(root)
        .env("CSA_BIN", &csa)
        .args(["-q", "-p", "no:cacheprovider", "--durations=5"])
        .arg(root.join("python/tests")))?;
    run(Command::new(&python)
        .current_dir(root)
        .args(["-m", "csa.bench", "--quick", "--json"]))?;
    eprintln!(
        "xtask: python: wheel, fresh environment, tests and quick bench in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
