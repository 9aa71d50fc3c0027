//! Work done once per process: a computation whose inputs equal an earlier one's reuses its
//! result. Each memo is keyed by a digest of a text that names every input of its
//! computation (every float to the bit: `Debug` prints the shortest text that reads back to
//! the same bits and tells −0 from +0), so a reused result is the same bytes a recomputation
//! would give; only the time differs. What is reused: a correction's closed loops on a
//! deployment ([`super::scoring`]), the dynamics single's fit and the oracle's fit on a mix
//! (e.g. in a sweep, where the cells beside each other share every factor but one).
//!
//! Reuse is on unless the environment says `CSA_REUSE=off` or [`set_reuse`] turned it off.
//! [`forget_reused`] makes everything computed so far invisible: the tests that check a
//! run's determinism (resumed runs, thread counts, one mix without the others) call it
//! between the two runs they compare, since otherwise the second would only read back the
//! first; one test checks that reuse on and off give the same bytes.

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, LazyLock, Mutex};

use csa_core::profile::span;

/// Whether results are reused: `CSA_REUSE` (`on`, the default, or `off`) until
/// [`set_reuse`] says otherwise.
static REUSE: LazyLock<AtomicBool> =
    LazyLock::new(|| AtomicBool::new(reuse_from_env().unwrap_or(true)));

/// What `CSA_REUSE` asks for: `false` for `off`, `0` or `false`; `true` for `on`, `1`,
/// `true` or unset; an error naming the value otherwise.
pub fn reuse_from_env() -> Result<bool, String> {
    match std::env::var("CSA_REUSE").as_deref() {
        Err(_) | Ok("on" | "1" | "true") => Ok(true),
        Ok("off" | "0" | "false") => Ok(false),
        Ok(other) => Err(format!(
            "CSA_REUSE={other:?}: expected `on` (reuse identical closed loops and fits, the \
             default) or `off` (recompute them)"
        )),
    }
}

/// Which generation of results is visible: a key's digest includes it, so after
/// [`forget_reused`] nothing computed before is found again.
static EPOCH: AtomicU64 = AtomicU64::new(0);

/// From now on, no result computed before this call is reused (they are recomputed, then
/// reused among themselves as usual).
pub fn forget_reused() {
    EPOCH.fetch_add(1, Ordering::SeqCst);
}

/// Turns reuse on or off for this process (the results are the same bytes either way).
pub fn set_reuse(on: bool) {
    REUSE.store(on, Ordering::SeqCst);
}

/// Results by a 128-bit digest of their inputs' text.
pub(super) struct Memo<T> {
    table: LazyLock<Mutex<HashMap<u128, Arc<T>>>>,
    /// The profile phase a reuse counts under.
    reused: &'static str,
}

impl<T> Memo<T> {
    pub(super) const fn new(reused: &'static str) -> Memo<T> {
        Memo {
            table: LazyLock::new(|| Mutex::new(HashMap::new())),
            reused,
        }
    }

    /// The result of `compute` for the inputs `key` names: an earlier one's if there was
    /// one, else computed (outside the lock: two threads may both compute it, and get the
    /// same) and kept.
    pub(super) fn get_or_compute<E>(
        &self,
        key: &str,
        compute: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        if !REUSE.load(Ordering::SeqCst) {
            return compute().map(Arc::new);
        }
        let key = digest(&format!("{}\n{key}", EPOCH.load(Ordering::SeqCst)));
        let done = self.table.lock().expect("memo").get(&key).cloned();
        if let Some(done) = done {
            let _reused = span(self.reused);
            return Ok(done);
        }
        let computed = Arc::new(compute()?);
        self.table
            .lock()
            .expect("memo")
            .insert(key, computed.clone());
        Ok(computed)
    }
}

/// Two independent 64-bit SipHash digests of `text`: a collision between two of a run's
/// keys (about 10⁵ of them) has odds of about 10⁻²⁸.
fn digest(text: &str) -> u128 {
    let half = |salt: u8| {
        let mut h = DefaultHasher::new();
        salt.hash(&mut h);
        text.hash(&mut h);
        h.finish()
    };
    (u128::from(half(0)) << 64) | u128::from(half(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digests_differ_for_inputs_that_differ_only_in_a_float_bit_or_a_zero_sign() {
        let a = format!("{:?}", [0.1_f64, 0.0]);
        let b = format!("{:?}", [f64::from_bits(0.1_f64.to_bits() + 1), 0.0]);
        let c = format!("{:?}", [0.1_f64, -0.0]);
        assert_ne!(digest(&a), digest(&b));
        assert_ne!(digest(&a), digest(&c));
        assert_eq!(digest(&a), digest(&a.clone()));
    }

    #[test]
    fn a_key_computes_once_and_an_error_is_not_kept() {
        static MEMO: Memo<u32> = Memo::new("test reuse");
        let mut calls = 0;
        let mut get = |key: &str, fail: bool| {
            MEMO.get_or_compute(key, || {
                calls += 1;
                if fail { Err("failed") } else { Ok(7) }
            })
        };
        assert!(get("a", true).is_err());
        assert_eq!(*get("a", false).unwrap(), 7);
        assert_eq!(*get("a", false).unwrap(), 7);
        assert_eq!(*get("b", false).unwrap(), 7);
        assert_eq!(calls, 3);
    }
}
