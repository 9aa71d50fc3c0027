//! Progress on stderr: a bar on a terminal; elsewhere (a Slurm log, `nohup`, a pipe) a plain
//! line every tenth of the work or every minute, whichever comes first, so a long run is
//! never silent.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The longest a run goes without a plain progress line.
const PLAIN_EVERY: Duration = Duration::from_secs(60);

/// Progress of `len` units of one kind (`what`: seeds, units, steps, array tasks).
pub struct Progress {
    out: Out,
}

enum Out {
    Bar(ProgressBar),
    /// The plain lines, and the flag that stops the thread which writes one when a minute
    /// passes without any.
    Plain(Arc<Mutex<Plain>>, Arc<AtomicBool>),
}

struct Plain {
    len: usize,
    what: &'static str,
    prefix: String,
    done: usize,
    start: Instant,
    /// When the last line went out.
    printed: Instant,
}

impl Plain {
    /// `done` units done: a line if that crosses a tenth of the work, or ends it, or a
    /// minute has passed since the last line.
    fn at(&mut self, done: usize) {
        let step = self.len.div_ceil(10).max(1);
        let crossed = done / step > self.done / step || (done == self.len && self.done < done);
        self.done = done;
        if crossed || self.printed.elapsed() >= PLAIN_EVERY {
            eprintln!(
                "{}: {done}/{} {} ({:.0} s)",
                self.prefix,
                self.len,
                self.what,
                self.start.elapsed().as_secs_f64()
            );
            self.printed = Instant::now();
        }
    }
}

fn lock(plain: &Mutex<Plain>) -> std::sync::MutexGuard<'_, Plain> {
    plain.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Progress {
    pub fn new(len: usize, what: &'static str, prefix: String) -> Progress {
        let out = if std::io::stderr().is_terminal() {
            let bar = ProgressBar::with_draw_target(Some(len as u64), ProgressDrawTarget::stderr());
            let template =
                format!("{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {what} {{elapsed}} (eta {{eta}})");
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_prefix(prefix);
            bar.enable_steady_tick(Duration::from_millis(200));
            Out::Bar(bar)
        } else {
            let now = Instant::now();
            let plain = Arc::new(Mutex::new(Plain {
                len,
                what,
                prefix,
                done: 0,
                start: now,
                printed: now,
            }));
            let stop = Arc::new(AtomicBool::new(false));
            let (p, s) = (Arc::clone(&plain), Arc::clone(&stop));
            std::thread::spawn(move || {
                while !s.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_secs(1));
                    let mut p = lock(&p);
                    if !s.load(Ordering::Relaxed) && p.printed.elapsed() >= PLAIN_EVERY {
                        let done = p.done;
                        p.at(done);
                    }
                }
            });
            Out::Plain(plain, stop)
        };
        Progress { out }
    }

    /// One more unit done.
    pub fn inc(&self) {
        match &self.out {
            Out::Bar(bar) => bar.inc(1),
            Out::Plain(plain, _) => {
                let mut p = lock(plain);
                let done = p.done + 1;
                p.at(done);
            }
        }
    }

    /// `done` units done in all.
    pub fn set_position(&self, done: usize) {
        match &self.out {
            Out::Bar(bar) => bar.set_position(done as u64),
            Out::Plain(plain, _) => lock(plain).at(done),
        }
    }

    /// The work is over: the bar is cleared (plain lines stay).
    pub fn finish(&self) {
        match &self.out {
            Out::Bar(bar) => bar.finish_and_clear(),
            Out::Plain(_, stop) => stop.store(true, Ordering::Relaxed),
        }
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Out::Plain(_, stop) = &self.out {
            stop.store(true, Ordering::Relaxed);
        }
    }
}
