//! A terminal progress bar (indicatif) for long simulator runs (dataset recording),
//! so callers outside this crate need no progress dependency of their own.
use indicatif::{ProgressBar, ProgressStyle};

/// Steps done / total, rate and ETA on stderr.
#[derive(Debug)]
pub struct Progress(ProgressBar);

impl Progress {
    /// A bar labelled `msg`; its length is set by the first [`Progress::update`].
    pub fn new(msg: impl Into<String>) -> Progress {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} {msg} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_message(msg.into());
        Progress(bar)
    }
    /// Reports `done` of `total` steps (redraws at most every 25 steps).
    pub fn update(&self, done: u64, total: u64) {
        if self.0.length() != Some(total) {
            self.0.set_length(total);
        }
        if done % 25 == 0 || done == total {
            self.0.set_position(done);
        }
    }
    /// Removes the bar.
    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}
