//! What a run reused: how many closed loops, fits and BC source policies this process
//! computed, reused from earlier in the process, or read from another process of the run
//! ([`CACHE_ENV`]), and the line `csa` prints about it at the end of a run.

use super::memo::{CACHE_ENV, ReuseCounts};

/// What this process's closed loops, fits and BC source policies did so far: computed,
/// reused from earlier in the process, or read from another process of the run
/// ([`CACHE_ENV`]).
pub fn reuse_counts() -> [ReuseCounts; 3] {
    [
        super::scoring::counts(),
        super::pipeline::fit_counts(),
        super::bc_policy::counts(),
    ]
}

/// One line on what [`reuse_counts`] says, for the end of a run; `None` when nothing was
/// scored, fitted or trained.
pub fn reuse_line() -> Option<String> {
    let [loops, fits, policies] = reuse_counts();
    let all = [loops, fits, policies];
    if all.iter().all(|c| *c == ReuseCounts::default()) {
        return None;
    }
    let three =
        |n: fn(&ReuseCounts) -> u64| format!("{}, {} and {}", n(&loops), n(&fits), n(&policies));
    let shared = if std::env::var_os(CACHE_ENV).is_some() {
        format!(
            "; {} read from other processes of the run ({CACHE_ENV})",
            three(|c| c.shared)
        )
    } else {
        String::new()
    };
    Some(format!(
        "work done once (scorings in closed loop, fits, BC source policies): {} computed; {} \
         reused from earlier in this process{shared}",
        three(|c| c.computed),
        three(|c| c.reused),
    ))
}
