//! Progress display on stderr: bars over counted work and spinners over stages, drawn only
//! when stderr is a terminal and `--quiet` is off (hidden otherwise, so that logs and
//! captured output stay clean).

use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};
use loopcal_core::calibrate::Progress;

/// Whether progress is drawn: stderr is a terminal and the run is not quiet.
pub fn visible(quiet: bool) -> bool {
    !quiet && std::io::stderr().is_terminal()
}

/// A bar over `len` steps with the indicatif `template` (e.g. `"{bar:40} {pos}/{len} {msg}"`).
pub fn bar(len: u64, template: &str, quiet: bool) -> ProgressBar {
    let bar = if visible(quiet) {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(ProgressStyle::with_template(template).expect("template"));
    bar
}

/// A spinner with a message (the current stage) and the elapsed time, ticking by itself.
pub fn spinner(quiet: bool) -> ProgressBar {
    if !visible(quiet) {
        return ProgressBar::hidden();
    }
    let s = ProgressBar::new_spinner();
    s.set_style(ProgressStyle::with_template("{spinner} {prefix}{msg} [{elapsed}]").expect("template"));
    s.enable_steady_tick(Duration::from_millis(100));
    s
}

/// The core's stage observer, showing each stage as the spinner's message.
pub fn stages(spinner: &ProgressBar) -> Progress {
    let s = spinner.clone();
    Progress::new(move |stage| s.set_message(stage.to_string()))
}
