//! Progress bars for the CLI: an indicatif implementation of [`snowpen_core::Progress`].
//!
//! Bars draw on stderr and only when it is a terminal (indicatif hides them otherwise), so logs
//! and pipes stay clean; `--quiet` hides them always.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use snowpen_core::Progress;

/// One progress bar per stage, showing the current phase, position and ETA.
pub struct BarProgress {
    bar: ProgressBar,
    stage: String,
}

impl BarProgress {
    /// A bar for `stage`; hidden when `quiet` or stderr is not a terminal.
    pub fn new(stage: &str, quiet: bool) -> Self {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        let bar = ProgressBar::with_draw_target(Some(0), target);
        Self::styled(bar, stage, stage, 8)
    }

    /// A bar for `stage` drawn in a shared set (one line per concurrently running stage),
    /// prefixed with `label`; hidden when `quiet` (or when the set is hidden).
    pub fn in_set(multi: &MultiProgress, label: &str, stage: &str, quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            multi.add(ProgressBar::new(0))
        };
        Self::styled(bar, label, stage, 16)
    }

    fn styled(bar: ProgressBar, label: &str, stage: &str, width: usize) -> Self {
        let template = format!(
            "{{prefix:>{width}}} {{msg:<24}} [{{bar:30}}] {{percent:>3}}% {{elapsed_precise}} ETA {{eta}}"
        );
        bar.set_style(
            ProgressStyle::with_template(&template)
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(label.to_string());
        Self {
            bar,
            stage: stage.to_string(),
        }
    }

    /// Removes the bar from the terminal.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Progress for BarProgress {
    fn begin(&self, phase: &str, total: u64) {
        self.bar.set_message(if phase == self.stage {
            String::new()
        } else {
            phase.to_string()
        });
        self.bar.set_length(total);
        self.bar.set_position(0);
        self.bar.reset_eta();
    }

    fn advance(&self, n: u64) {
        self.bar.inc(n);
    }
}
