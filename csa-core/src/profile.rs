//! Where a run's wall time goes, by phase (`csa profile`, `cargo xtask profile`).
//!
//! A phase is a named [`span`]: the time between its creation and its drop. Spans nest, and a
//! nested phase is named by its path (`closed loops: compose > physics step`), so the same
//! inner span under two parents counts as two phases. A phase's *self* time is its wall time less the time of the spans opened inside it, so the
//! self times of every phase add up to the profiled wall time and a table of them reads as a
//! breakdown. Profiling is per thread and off unless [`start`] turned it on for the calling
//! thread: a span on a thread that is not profiled costs one thread-local read.

use std::borrow::Cow;
use std::cell::RefCell;
use std::time::{Duration, Instant};

thread_local! {
    static PROFILE: RefCell<Option<Recorder>> = const { RefCell::new(None) };
}

/// One phase's totals.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Phase {
    /// How many spans of this name closed.
    pub calls: u64,
    /// Wall time inside these spans, less the spans opened inside them.
    pub self_time: Duration,
}

/// The phases a profiled thread closed, in the order each first closed, and the wall time
/// since [`start`].
#[derive(Debug, Clone, Default)]
pub struct Profile {
    pub phases: Vec<(String, Phase)>,
    pub wall: Duration,
}

#[derive(Debug)]
struct Open {
    name: Cow<'static, str>,
    start: Instant,
    /// Time spent in the spans opened inside this one.
    inner: Duration,
}

#[derive(Debug)]
struct Recorder {
    started: Instant,
    open: Vec<Open>,
    phases: Vec<(Cow<'static, str>, Phase)>,
}

/// Profiles the calling thread from now on (discarding a profile already under way).
pub fn start() {
    PROFILE.with(|p| {
        *p.borrow_mut() = Some(Recorder {
            started: Instant::now(),
            open: Vec::new(),
            phases: Vec::new(),
        });
    });
}

/// Stops profiling the calling thread and returns what it measured (empty if it was not
/// profiled). Time outside every span is the phase `other`.
pub fn finish() -> Profile {
    PROFILE.with(|p| {
        let Some(recorder) = p.borrow_mut().take() else {
            return Profile::default();
        };
        let wall = recorder.started.elapsed();
        let mut phases: Vec<(String, Phase)> = recorder
            .phases
            .into_iter()
            .map(|(name, phase)| (name.into_owned(), phase))
            .collect();
        let spanned: Duration = phases.iter().map(|(_, p)| p.self_time).sum();
        phases.push((
            "other".to_owned(),
            Phase {
                calls: 1,
                self_time: wall.saturating_sub(spanned),
            },
        ));
        Profile { phases, wall }
    })
}

/// Whether the calling thread is being profiled.
pub fn enabled() -> bool {
    PROFILE.with(|p| p.borrow().is_some())
}

/// A phase that lasts until the returned guard drops.
#[must_use = "a span measures until it is dropped"]
pub fn span(name: impl Into<Cow<'static, str>>) -> Span {
    let on = PROFILE.with(|p| {
        let mut p = p.borrow_mut();
        let Some(recorder) = p.as_mut() else {
            return false;
        };
        recorder.open.push(Open {
            name: name.into(),
            start: Instant::now(),
            inner: Duration::ZERO,
        });
        true
    });
    Span { on }
}

/// [`span`] with a name built only when the thread is profiled.
#[must_use = "a span measures until it is dropped"]
pub fn span_with(name: impl FnOnce() -> String) -> Span {
    if enabled() {
        span(name())
    } else {
        Span { on: false }
    }
}

/// An open phase; closing it (drop) adds its time to its name.
#[derive(Debug)]
pub struct Span {
    on: bool,
}

impl Drop for Span {
    fn drop(&mut self) {
        if !self.on {
            return;
        }
        PROFILE.with(|p| {
            let mut p = p.borrow_mut();
            // `finish` may have run inside the span: then there is nothing left to close.
            let Some(recorder) = p.as_mut() else {
                return;
            };
            let Some(open) = recorder.open.pop() else {
                return;
            };
            let total = open.start.elapsed();
            if let Some(parent) = recorder.open.last_mut() {
                parent.inner += total;
            }
            let own = total.saturating_sub(open.inner);
            let name: Cow<'static, str> = if recorder.open.is_empty() {
                open.name
            } else {
                let mut path: Vec<&str> = recorder.open.iter().map(|o| o.name.as_ref()).collect();
                path.push(&open.name);
                Cow::Owned(path.join(" > "))
            };
            match recorder.phases.iter_mut().find(|(n, _)| *n == name) {
                Some((_, phase)) => {
                    phase.calls += 1;
                    phase.self_time += own;
                }
                None => recorder.phases.push((
                    name,
                    Phase {
                        calls: 1,
                        self_time: own,
                    },
                )),
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn busy(d: Duration) {
        let t = Instant::now();
        while t.elapsed() < d {
            std::hint::spin_loop();
        }
    }

    #[test]
    fn self_times_exclude_inner_spans_and_add_up_to_the_wall_time() {
        start();
        {
            let _outer = span("outer");
            busy(Duration::from_millis(4));
            for _ in 0..3 {
                let _inner = span("inner");
                busy(Duration::from_millis(2));
            }
        }
        let profile = finish();
        let get = |n: &str| profile.phases.iter().find(|(k, _)| k == n).unwrap().1;
        assert_eq!(get("outer").calls, 1);
        assert_eq!(get("outer > inner").calls, 3);
        assert!(get("outer > inner").self_time >= Duration::from_millis(6));
        // The outer span's self time is its own 4 ms, not the 10 ms it was open.
        assert!(get("outer").self_time >= Duration::from_millis(4));
        assert!(get("outer").self_time + get("outer > inner").self_time <= profile.wall);
        let sum: Duration = profile.phases.iter().map(|(_, p)| p.self_time).sum();
        assert_eq!(sum, profile.wall);
        let names: Vec<&str> = profile.phases.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["outer > inner", "outer", "other"]);
    }

    #[test]
    fn an_unprofiled_thread_records_nothing() {
        let _ = finish();
        {
            let _s = span("nothing");
        }
        assert!(!enabled());
        assert!(finish().phases.is_empty());
    }
}
