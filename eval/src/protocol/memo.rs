//! Work done once: a computation whose inputs equal an earlier one's reuses its result.
//! Each memo is keyed by a digest of a text that names every input of its computation
//! (every float to the bit: `Debug` prints the shortest text that reads back to the same
//! bits and tells −0 from +0), so a reused result is the same bytes a recomputation would
//! give; only the time differs. What is reused: a correction's closed loops on a
//! deployment ([`super::scoring`]), the dynamics single's fit and the oracle's fit on a mix
//! (e.g. in a sweep, where the cells beside each other share every factor but one).
//!
//! Within a process the results are kept in memory. Across the processes of one run (the
//! calibrations, main runs and sweeps `cargo xtask reproduce` starts one after another) they
//! are shared through the folder `CSA_CACHE` names, when it names one: one JSON file per
//! result, named by the digest of its key and of this build (a hash of the running
//! executable, so a rebuilt binary never reads what another build computed), holding the
//! whole key, which a reader compares before it trusts the file. A result is written only
//! if it reads back equal to itself, so what another process reads is what it would have
//! computed. `reproduce` starts each run with an empty folder: nothing is shared across
//! runs, or across a change of any input.
//!
//! Reuse is on unless the environment says `CSA_REUSE=off` or [`set_reuse`] turned it off.
//! [`forget_reused`] makes everything computed so far invisible: the tests that check a
//! run's determinism (resumed runs, thread counts, one mix without the others) call it
//! between the two runs they compare, since otherwise the second would only read back the
//! first; one test checks that reuse on and off give the same bytes.

use std::collections::HashMap;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, LazyLock, Mutex};

use csa_core::profile::span;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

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

/// The environment variable naming the folder the processes of one run share results in.
pub const CACHE_ENV: &str = "CSA_CACHE";

/// The folder results are shared in across processes, with this build's fingerprint, when
/// [`CACHE_ENV`] names one that can be made.
struct Shared {
    dir: PathBuf,
    build: u128,
}

static SHARED: LazyLock<Option<Shared>> = LazyLock::new(|| {
    let dir = PathBuf::from(std::env::var_os(CACHE_ENV).filter(|d| !d.is_empty())?);
    let build = std::env::current_exe()
        .and_then(std::fs::read)
        .map(|bytes| digest_bytes(&bytes));
    match (std::fs::create_dir_all(&dir), build) {
        (Ok(()), Ok(build)) => Some(Shared { dir, build }),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!(
                "warning: {CACHE_ENV}={}: {e}; results are not shared with other processes",
                dir.display()
            );
            None
        }
    }
});

/// One shared result: its whole key, and the value.
#[derive(Serialize, Deserialize)]
struct Entry<K, T> {
    key: K,
    value: T,
}

/// Distinct names for the temporary files this process writes.
static WRITES: AtomicU64 = AtomicU64::new(0);

impl Shared {
    fn path(&self, memo: &str, key: &str) -> PathBuf {
        let digest = digest(&format!("{}\n{memo}\n{key}", self.build));
        self.dir.join(memo).join(format!("{digest:032x}.json"))
    }

    /// The value another process stored for `key`, if it stored one with that exact key.
    fn read<T: DeserializeOwned>(&self, memo: &str, key: &str) -> Option<T> {
        let text = std::fs::read_to_string(self.path(memo, key)).ok()?;
        let entry: Entry<String, T> = serde_json::from_str(&text).ok()?;
        (entry.key == key).then_some(entry.value)
    }

    /// Stores `value` for `key` if it reads back equal to itself (a NaN, which JSON cannot
    /// hold, is not stored); written to a file of its own and renamed, so a reader sees a
    /// whole file or none.
    fn write<T: Serialize + DeserializeOwned + PartialEq>(&self, memo: &str, key: &str, value: &T) {
        let entry = Entry { key, value };
        let Ok(text) = serde_json::to_string(&entry) else {
            return;
        };
        if serde_json::from_str::<Entry<String, T>>(&text)
            .ok()
            .as_ref()
            .map(|e| &e.value)
            != Some(value)
        {
            return;
        }
        let path = self.path(memo, key);
        let temp = path.with_extension(format!(
            "{}-{}.tmp",
            std::process::id(),
            WRITES.fetch_add(1, Ordering::SeqCst)
        ));
        let written = path
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&temp, text))
            .and_then(|()| std::fs::rename(&temp, &path));
        if written.is_err() {
            let _ = std::fs::remove_file(&temp);
        }
    }
}

/// Results by a 128-bit digest of their inputs' text.
pub(super) struct Memo<T> {
    table: LazyLock<Mutex<HashMap<u128, Arc<T>>>>,
    /// The folder of [`CACHE_ENV`] this memo's results are shared in.
    name: &'static str,
    /// The profile phase a reuse counts under.
    reused: &'static str,
    /// The profile phase a result another process computed counts under.
    shared: &'static str,
    /// How many results were computed, reused from this process, read from another.
    counts: [AtomicU64; 3],
}

/// How many of a memo's results were computed, reused from earlier in this process, and
/// read from another process of the run ([`CACHE_ENV`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReuseCounts {
    pub computed: u64,
    pub reused: u64,
    pub shared: u64,
}

impl<T: Serialize + DeserializeOwned + PartialEq> Memo<T> {
    pub(super) const fn new(
        name: &'static str,
        reused: &'static str,
        shared: &'static str,
    ) -> Memo<T> {
        Memo {
            table: LazyLock::new(|| Mutex::new(HashMap::new())),
            name,
            reused,
            shared,
            counts: [AtomicU64::new(0), AtomicU64::new(0), AtomicU64::new(0)],
        }
    }

    /// What this memo did so far in this process.
    pub(super) fn counts(&self) -> ReuseCounts {
        let [computed, reused, shared] = self.counts.each_ref().map(|c| c.load(Ordering::SeqCst));
        ReuseCounts {
            computed,
            reused,
            shared,
        }
    }

    /// The result of `compute` for the inputs `key` names: an earlier one's if there was
    /// one in this process or, with [`CACHE_ENV`], in another process of the run; else
    /// computed (outside the lock: two threads may both compute it, and get the same), kept
    /// and shared.
    pub(super) fn get_or_compute<E>(
        &self,
        key: &str,
        compute: impl FnOnce() -> Result<T, E>,
    ) -> Result<Arc<T>, E> {
        if !REUSE.load(Ordering::SeqCst) {
            return compute().map(Arc::new);
        }
        let key = format!("{}\n{key}", EPOCH.load(Ordering::SeqCst));
        let digest = digest(&key);
        let done = self.table.lock().expect("memo").get(&digest).cloned();
        if let Some(done) = done {
            let _reused = span(self.reused);
            self.counts[1].fetch_add(1, Ordering::SeqCst);
            return Ok(done);
        }
        let shared = SHARED.as_ref();
        let computed = match shared.and_then(|s| s.read(self.name, &key)) {
            Some(value) => {
                let _shared = span(self.shared);
                self.counts[2].fetch_add(1, Ordering::SeqCst);
                Arc::new(value)
            }
            None => {
                let value = compute()?;
                self.counts[0].fetch_add(1, Ordering::SeqCst);
                if let Some(s) = shared {
                    s.write(self.name, &key, &value);
                }
                Arc::new(value)
            }
        };
        self.table
            .lock()
            .expect("memo")
            .insert(digest, computed.clone());
        Ok(computed)
    }
}

/// [`digest`] of bytes.
fn digest_bytes(bytes: &[u8]) -> u128 {
    let half = |salt: u8| {
        let mut h = DefaultHasher::new();
        salt.hash(&mut h);
        bytes.hash(&mut h);
        h.finish()
    };
    (u128::from(half(0)) << 64) | u128::from(half(1))
}

/// Two independent 64-bit SipHash digests of `text`: a collision between two of a run's
/// keys (about 10⁵ of them) has odds of about 10⁻²⁸.
fn digest(text: &str) -> u128 {
    digest_bytes(text.as_bytes())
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
    fn a_shared_result_reads_back_only_under_its_own_key_and_a_nan_is_not_shared() {
        let dir = std::env::temp_dir().join(format!("csa-memo-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let shared = Shared {
            dir: dir.clone(),
            build: 7,
        };
        let value = vec![0.1_f64, -0.0, 1e-300, f64::MAX];
        shared.write("fits", "key a", &value);
        let back: Vec<f64> = shared.read("fits", "key a").expect("stored");
        assert_eq!(
            back.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            value.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "every bit, the zero's sign too"
        );
        assert_eq!(shared.read::<Vec<f64>>("fits", "key b"), None);
        // Another build's files are not read.
        let other = Shared {
            dir: dir.clone(),
            build: 8,
        };
        assert_eq!(other.read::<Vec<f64>>("fits", "key a"), None);
        // A file at a key's path that holds another key (a digest collision) is not trusted.
        std::fs::copy(shared.path("fits", "key a"), shared.path("fits", "key c")).unwrap();
        assert_eq!(shared.read::<Vec<f64>>("fits", "key c"), None);
        shared.write("fits", "key nan", &vec![f64::NAN]);
        assert!(!shared.path("fits", "key nan").exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_key_computes_once_and_an_error_is_not_kept() {
        static MEMO: Memo<u32> = Memo::new("test", "test reuse", "test shared reuse");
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
