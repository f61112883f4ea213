//! Logs and progress on stderr, never on stdout (stdout carries only results).
//!
//! The notes of the commands go through the `log` facade to this small stderr logger: `-q`
//! shows none of them (errors are still printed by `main`), the default shows `info` and
//! `warn`, `-v` adds `debug` (timings, files read and written), `-vv` adds `trace`. Progress
//! (`progress.rs`) is a bar when stderr is a terminal, plain periodic lines otherwise, and
//! nothing with `-q`.

use std::io::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};

use log::{Level, LevelFilter, Log, Metadata, Record};

static PROGRESS: AtomicBool = AtomicBool::new(true);

struct StderrLogger;

impl Log for StderrLogger {
    fn enabled(&self, m: &Metadata<'_>) -> bool {
        m.level() <= log::max_level()
    }

    fn log(&self, r: &Record<'_>) {
        if !self.enabled(r.metadata()) {
            return;
        }
        let prefix = match r.level() {
            Level::Error => "error: ",
            Level::Warn => "warning: ",
            Level::Info => "",
            Level::Debug => "debug: ",
            Level::Trace => "trace: ",
        };
        // A closed stderr is not worth failing a run for.
        let _ = writeln!(std::io::stderr().lock(), "{prefix}{}", r.args());
    }

    fn flush(&self) {}
}

static LOGGER: StderrLogger = StderrLogger;

/// The level `-q` / `-v` select.
pub fn level(quiet: bool, verbose: u8) -> LevelFilter {
    match (quiet, verbose) {
        (true, _) => LevelFilter::Off,
        (false, 0) => LevelFilter::Info,
        (false, 1) => LevelFilter::Debug,
        (false, _) => LevelFilter::Trace,
    }
}

/// Installs the logger once per process; later calls only change the level.
pub fn init(quiet: bool, verbose: u8) {
    let _ = log::set_logger(&LOGGER);
    log::set_max_level(level(quiet, verbose));
    PROGRESS.store(!quiet, Ordering::Relaxed);
}

/// Whether progress is shown at all (not with `-q`).
pub fn progress_enabled() -> bool {
    PROGRESS.load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quiet_silences_everything_and_v_adds_levels() {
        assert_eq!(level(true, 3), LevelFilter::Off);
        assert_eq!(level(false, 0), LevelFilter::Info);
        assert_eq!(level(false, 1), LevelFilter::Debug);
        assert_eq!(level(false, 2), LevelFilter::Trace);
    }
}
