//! Progress bars for the CLI: an indicatif implementation of [`snowpen_core::Progress`].
//!
//! Bars draw on stderr and only when it is a terminal (indicatif hides them otherwise), so logs
//! and pipes stay clean; `--quiet` hides them always.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use snowpen_core::Progress;

/// One progress bar per stage, showing the current phase (or a status such as the depth
/// reached), position and ETA.
pub struct BarProgress {
    bar: ProgressBar,
    stage: String,
    /// Label of the notes this bar prints (`stage`, or the variant label in a set).
    label: String,
    quiet: bool,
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
        Self::styled(bar, stage, stage, 8, quiet)
    }

    /// A bar for `stage` drawn in a shared set (one line per concurrently running stage),
    /// prefixed with `label`; hidden when `quiet` (or when the set is hidden).
    pub fn in_set(multi: &MultiProgress, label: &str, stage: &str, quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            multi.add(ProgressBar::new(0))
        };
        Self::styled(bar, label, stage, 16, quiet)
    }

    fn styled(bar: ProgressBar, label: &str, stage: &str, width: usize, quiet: bool) -> Self {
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
            label: label.to_string(),
            quiet,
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

    fn status(&self, text: &str) {
        self.bar.set_message(text.to_string());
    }

    /// Printed on stderr whether or not stderr is a terminal (the bars are drawn only on one),
    /// unless `--quiet`.
    fn note(&self, text: &str) {
        if !self.quiet {
            self.bar.suspend(|| eprintln!("{}: {text}", self.label));
        }
    }
}
