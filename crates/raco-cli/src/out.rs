//! Results on stdout, written so that a closed or full stdout ends the run as documented
//! (docs/cli.md, "Closed and full output streams") instead of panicking.
//!
//! `println!` panics when the write fails, so a `raco-cli stats | head -1` used to end with a
//! backtrace and exit 2 and `> /dev/full` likewise. Every result line of the binary goes through
//! `outln!` / `out!` instead, which return the error as a [`StdoutError`]; `main` maps it:
//! a broken pipe (the reader went away, as `head` does) ends the process with no message and
//! exit 0, any other failure (`/dev/full`: ENOSPC) is one `error:` line and exit 1.
//! Nothing is written to stdout before the result files are complete, so neither case leaves a
//! half-written file.

use std::fmt;
use std::io::{self, Write as _};

/// A write to stdout failed.
#[derive(Debug)]
pub struct StdoutError(pub io::Error);

impl fmt::Display for StdoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "cannot write to stdout: {}", self.0)
    }
}

impl std::error::Error for StdoutError {}

impl StdoutError {
    /// The reader of a pipe went away: the conventional end of a writer, not an error.
    pub fn is_broken_pipe(&self) -> bool {
        self.0.kind() == io::ErrorKind::BrokenPipe
    }
}

/// Writes formatted text to stdout (flushing any complete line, as `print!` does).
pub fn write_fmt(args: fmt::Arguments<'_>) -> anyhow::Result<()> {
    let mut s = io::stdout().lock();
    s.write_fmt(args)
        .map_err(|e| anyhow::Error::new(StdoutError(e)))
}

/// Flushes stdout; `main` calls it after every command so a failure of the last bytes is seen.
pub fn flush() -> anyhow::Result<()> {
    io::stdout()
        .lock()
        .flush()
        .map_err(|e| anyhow::Error::new(StdoutError(e)))
}

/// The [`StdoutError`] in an error's chain, if a stdout write is what failed.
pub fn stdout_error(e: &anyhow::Error) -> Option<&StdoutError> {
    e.chain().find_map(|c| c.downcast_ref::<StdoutError>())
}

/// `print!` that returns the write error (use with `?`).
macro_rules! out {
    ($($t:tt)*) => { $crate::out::write_fmt(format_args!($($t)*)) };
}

/// `println!` that returns the write error (use with `?`).
macro_rules! outln {
    () => { $crate::out::write_fmt(format_args!("\n")) };
    ($($t:tt)*) => { $crate::out::write_fmt(format_args!("{}\n", format_args!($($t)*))) };
}
