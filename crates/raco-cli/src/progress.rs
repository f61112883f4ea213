//! Progress of the long loops (episodes of a run) on stderr, in one of three forms:
//!
//! - stderr is a terminal: an indicatif bar with the label (split and variant), the count, the
//!   elapsed time and the ETA;
//! - stderr is a pipe or a file (CI logs, `2> log`): plain lines, no `\r` and no escape codes,
//!   at the 10% steps but at most one every `RACO_PROGRESS_SECS` seconds (default 5; `0`: a
//!   line at every 10% step), e.g.
//!   `progress: val_seen full 130/270 (48%), 5.1 s elapsed, ETA 5.5 s`;
//!   a run that ends before the first line prints none, and one that printed any ends with
//!   a line at 100%;
//! - `-q`: nothing.

use std::io::{IsTerminal as _, Write as _};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// The environment variable that sets the interval of the plain lines, in seconds.
pub const INTERVAL_ENV: &str = "RACO_PROGRESS_SECS";
const DEFAULT_INTERVAL_S: f64 = 5.0;

/// A progress report of `len` steps, shared by the worker threads (`inc` takes `&self`).
pub struct Progress {
    form: Form,
}

enum Form {
    Hidden,
    Bar(ProgressBar),
    Lines(Lines),
}

struct Lines {
    label: String,
    len: u64,
    every: Duration,
    start: Instant,
    pos: AtomicU64,
    /// The last 10% step a line was considered for (cheap check before taking the lock).
    step: AtomicU64,
    printed: Mutex<Printed>,
}

struct Printed {
    at: Option<Instant>,
    pos: u64,
}

/// The interval of `RACO_PROGRESS_SECS`: a non-negative number of seconds, else the default
/// (a bad value is not worth failing a run for; it is named once on stderr).
fn interval(value: Option<&str>) -> Duration {
    match value.map(str::trim).filter(|v| !v.is_empty()) {
        None => Duration::from_secs_f64(DEFAULT_INTERVAL_S),
        Some(v) => match v.parse::<f64>() {
            Ok(s) if s.is_finite() && s >= 0.0 => Duration::from_secs_f64(s),
            _ => {
                log::warn!(
                    "{INTERVAL_ENV}={v} is not a number of seconds >= 0; using {DEFAULT_INTERVAL_S}"
                );
                Duration::from_secs_f64(DEFAULT_INTERVAL_S)
            }
        },
    }
}

fn seconds(d: Duration) -> String {
    format!("{:.1} s", d.as_secs_f64())
}

/// The plain line at `pos` of `len`, `elapsed` after the start.
fn line(label: &str, pos: u64, len: u64, elapsed: Duration) -> String {
    let pct = (pos * 100).checked_div(len).unwrap_or(100);
    let eta = if pos == 0 || pos >= len {
        String::new()
    } else {
        let left = elapsed.mul_f64((len - pos) as f64 / pos as f64);
        format!(", ETA {}", seconds(left))
    };
    format!(
        "progress: {label} {pos}/{len} ({pct}%), {} elapsed{eta}",
        seconds(elapsed)
    )
}

impl Lines {
    fn inc(&self, k: u64) {
        let pos = self.pos.fetch_add(k, Ordering::Relaxed) + k;
        let step = (pos * 10).checked_div(self.len).unwrap_or(10).min(10);
        if self.step.fetch_max(step, Ordering::Relaxed) >= step {
            return;
        }
        let now = Instant::now();
        let Ok(mut p) = self.printed.lock() else {
            return;
        };
        let due = now.duration_since(p.at.unwrap_or(self.start)) >= self.every;
        if due && pos > p.pos {
            emit(&line(&self.label, pos, self.len, now - self.start));
            p.at = Some(now);
            p.pos = pos;
        }
    }

    fn finish(&self) {
        let Ok(p) = self.printed.lock() else {
            return;
        };
        let pos = self.pos.load(Ordering::Relaxed);
        if p.at.is_some() && p.pos < pos {
            emit(&line(&self.label, pos, self.len, self.start.elapsed()));
        }
    }
}

fn emit(text: &str) {
    // A closed stderr is not worth failing a run for.
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}

impl Progress {
    /// A report of `len` steps labelled `label` (e.g. `val_seen full`), in the form the
    /// terminal and `-q` call for.
    pub fn new(len: u64, label: &str) -> Progress {
        let form = if !crate::logging::progress_enabled() {
            Form::Hidden
        } else if std::io::stderr().is_terminal() {
            let pb = ProgressBar::new(len);
            if let Ok(s) = ProgressStyle::with_template(
                "{msg:>28} [{bar:30}] {pos}/{len} {elapsed_precise} ETA {eta}",
            ) {
                pb.set_style(s.progress_chars("=> "));
            }
            pb.set_message(label.to_string());
            Form::Bar(pb)
        } else {
            let env = std::env::var(INTERVAL_ENV).ok();
            Form::Lines(Lines {
                label: label.to_string(),
                len,
                every: interval(env.as_deref()),
                start: Instant::now(),
                pos: AtomicU64::new(0),
                step: AtomicU64::new(0),
                printed: Mutex::new(Printed { at: None, pos: 0 }),
            })
        };
        Progress { form }
    }

    /// `k` more steps done.
    pub fn inc(&self, k: u64) {
        match &self.form {
            Form::Hidden => {}
            Form::Bar(pb) => pb.inc(k),
            Form::Lines(l) => l.inc(k),
        }
    }

    /// Done: the bar disappears; the plain lines end at 100% if any was printed.
    pub fn finish_and_clear(&self) {
        match &self.form {
            Form::Hidden => {}
            Form::Bar(pb) => pb.finish_and_clear(),
            Form::Lines(l) => l.finish(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_carry_label_count_percent_and_eta() {
        let l = line("val_seen full", 25, 100, Duration::from_secs(2));
        assert_eq!(
            l,
            "progress: val_seen full 25/100 (25%), 2.0 s elapsed, ETA 6.0 s"
        );
        let done = line("val_seen full", 100, 100, Duration::from_secs(8));
        assert_eq!(
            done,
            "progress: val_seen full 100/100 (100%), 8.0 s elapsed"
        );
        assert_eq!(
            line("x", 0, 0, Duration::ZERO),
            "progress: x 0/0 (100%), 0.0 s elapsed"
        );
    }

    #[test]
    fn the_interval_is_seconds_or_the_default() {
        assert_eq!(interval(None), Duration::from_secs(5));
        assert_eq!(interval(Some("0")), Duration::ZERO);
        assert_eq!(interval(Some("0.5")), Duration::from_millis(500));
        assert_eq!(interval(Some("-1")), Duration::from_secs(5));
        assert_eq!(interval(Some("soon")), Duration::from_secs(5));
    }
}
