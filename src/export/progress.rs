//! Progress of a labelling run: a line redrawn in place (frames/s, ETA) on a terminal,
//! plain log lines at every tenth otherwise.

use std::io::{IsTerminal as _, Write as _};
use std::time::Instant;

/// Reports progress on standard error.
#[derive(Debug)]
pub struct Progress {
    label: String,
    total: usize,
    done: usize,
    started: Instant,
    terminal: bool,
    next_log: usize,
    quiet: bool,
}

impl Progress {
    /// Starts reporting `total` frames of `label`.
    #[must_use]
    pub fn new(label: &str, total: usize, quiet: bool) -> Self {
        Self {
            label: label.to_owned(),
            total,
            done: 0,
            started: Instant::now(),
            terminal: std::io::stderr().is_terminal(),
            next_log: total.div_ceil(10).max(1),
            quiet,
        }
    }

    /// Frames per second so far.
    #[must_use]
    pub fn rate(&self) -> f64 {
        self.done as f64 / self.started.elapsed().as_secs_f64().max(1e-9)
    }

    /// Counts `frames` more as done.
    pub fn advance(&mut self, frames: usize) {
        self.done += frames;
        if self.quiet {
            return;
        }
        let rate = self.rate();
        let eta = (self.total - self.done.min(self.total)) as f64 / rate.max(1e-9);
        let mut err = std::io::stderr();
        if self.terminal {
            let width = 30;
            let filled = width * self.done / self.total.max(1);
            let _ = write!(
                err,
                "\r{} [{}{}] {}/{} frames, {rate:.1} frames/s, ETA {eta:.0} s ",
                self.label,
                "#".repeat(filled),
                "-".repeat(width - filled),
                self.done,
                self.total
            );
            let _ = err.flush();
        } else if self.done >= self.next_log || self.done == self.total {
            let _ = writeln!(
                err,
                "{}: {}/{} frames, {rate:.1} frames/s, ETA {eta:.0} s",
                self.label, self.done, self.total
            );
            self.next_log += self.total.div_ceil(10).max(1);
        }
    }

    /// Ends the progress line.
    pub fn finish(&self) {
        if self.terminal && !self.quiet {
            let _ = writeln!(std::io::stderr());
        }
    }
}
