//! ManiSkill's own data read and replayed here (issue 36): `replay` (its demonstrations replayed
//! open loop from their recorded initial states), `reward` (its dense rewards on its recorded
//! states), `errors` (bad files named by file, episode and field). One test binary, so the
//! three link once.

use std::path::PathBuf;

mod errors;
mod replay;
mod reward;

/// The reference demonstrations of `task`, beside the workspace (`../shared/reference/...`
/// from the repository root).
fn demo(task: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/reference/maniskill_demos")
        .join(task)
        .join("trajectory.h5");
    assert!(
        path.is_file(),
        "the reference demonstrations are missing: {} (shared/ must sit beside the repository)",
        path.display()
    );
    path
}
