//! The Debian packages the build and the tests need, checked with dpkg and installed with
//! apt-get when running as root.

use std::process::{Command, Stdio};

use anyhow::{Result, bail};

use crate::process::run;

/// Package, and why the workspace needs it.
const REQUIRED: &[(&str, &str)] = &[
    (
        "libmujoco-dev",
        "MuJoCo 2.2.2 headers and library (mujoco-sys)",
    ),
    (
        "libmujoco-samples",
        "mujoco-testspeed, the C baseline for `cargo xtask bench`",
    ),
    (
        "libclang-dev",
        "libclang and clang's builtin headers for bindgen",
    ),
    (
        "libegl-dev",
        "EGL headers and libEGL for headless rendering",
    ),
    (
        "libegl-mesa0",
        "Mesa's EGL vendor library (surfaceless platform)",
    ),
    (
        "libgl1-mesa-dri",
        "Mesa's software OpenGL driver (llvmpipe)",
    ),
    ("gcc", "the C compiler for the mujoco-sys shim"),
    (
        "libhdf5-dev",
        "libhdf5 1.10 for reading ManiSkill's trajectory files (hdf5-metno-sys)",
    ),
    (
        "python3-venv",
        "Debian's Python 3 with venv and pip, for the Python package's build and test environments",
    ),
    (
        "fonts-dejavu-core",
        "the font that figure labels are drawn with",
    ),
];

/// What `--backend slurm`'s test needs: a real one-node Slurm (`xtask/slurm_local.sh`).
const SLURM: &[(&str, &str)] = &[
    (
        "slurmctld",
        "the Slurm controller of the one-node test cluster",
    ),
    (
        "slurmd",
        "the Slurm node daemon of the one-node test cluster",
    ),
    (
        "slurm-client",
        "sbatch, squeue, scontrol for the Slurm backend",
    ),
    ("munge", "Slurm's authentication daemon"),
];

fn installed(package: &str) -> bool {
    Command::new("dpkg-query")
        .args(["-W", "-f=${db:Status-Status}", package])
        .stderr(Stdio::null())
        .output()
        .map(|out| out.status.success() && out.stdout == b"installed")
        .unwrap_or(false)
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|out| out.stdout.trim_ascii() == b"0")
        .unwrap_or(false)
}

/// Checks every required package; installs the missing ones as root, otherwise fails with the
/// exact command to run.
pub fn ensure() -> Result<()> {
    ensure_packages(REQUIRED)
}

/// The same for the Slurm packages the test suite's cluster needs.
pub fn ensure_slurm() -> Result<()> {
    ensure_packages(SLURM)
}

fn ensure_packages(required: &[(&str, &str)]) -> Result<()> {
    let missing: Vec<&str> = required
        .iter()
        .map(|(p, _)| *p)
        .filter(|p| !installed(p))
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    for (package, why) in required.iter().filter(|(p, _)| missing.contains(p)) {
        eprintln!("xtask: missing {package}: {why}");
    }
    let command = format!(
        "apt-get update && apt-get install -y --no-install-recommends {}",
        missing.join(" ")
    );
    if !is_root() {
        bail!("missing system packages; run as root:\n    {command}");
    }
    eprintln!("xtask: installing: {}", missing.join(" "));
    run(Command::new("apt-get").arg("update").arg("-q"))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-q", "--no-install-recommends"])
        .args(&missing)
        .env("DEBIAN_FRONTEND", "noninteractive"))?;
    let still: Vec<&str> = missing.into_iter().filter(|p| !installed(p)).collect();
    if !still.is_empty() {
        bail!(
            "apt-get finished but these are still missing: {}",
            still.join(" ")
        );
    }
    Ok(())
}
