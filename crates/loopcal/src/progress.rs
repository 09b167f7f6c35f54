//! Progress display on stderr: bars over counted work and spinners over stages, drawn only
//! when stderr is a terminal and `--quiet` is off (hidden otherwise, so that logs and
//! captured output stay clean).

use std::io::IsTerminal;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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

/// Wall-clock marks of the stages of one run, for `calibrate --timings`: a stage lasts from
/// its mark until the next one (or the end).
pub struct StageClock {
    start: Instant,
    marks: Mutex<Vec<(String, Instant)>>,
}

impl StageClock {
    /// A clock started now.
    pub fn start() -> Arc<Self> {
        Arc::new(StageClock {
            start: Instant::now(),
            marks: Mutex::new(Vec::new()),
        })
    }

    /// Marks that `stage` begins now.
    pub fn mark(&self, stage: &str) {
        let now = Instant::now();
        self.marks.lock().unwrap_or_else(|e| e.into_inner()).push((stage.to_string(), now));
    }

    /// Forgets the stages marked so far.
    pub fn clear(&self) {
        self.marks.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }

    /// The core's stage observer marking each stage on this clock.
    pub fn observer(self: &Arc<Self>) -> Progress {
        let clock = Arc::clone(self);
        Progress::new(move |stage| clock.mark(stage))
    }

    /// Each stage with how long it lasted (s), the last one ending now, and the time since
    /// the clock started.
    pub fn durations(&self) -> (Vec<(String, f64)>, f64) {
        let now = Instant::now();
        let marks = self.marks.lock().unwrap_or_else(|e| e.into_inner());
        let ends = marks.iter().skip(1).map(|(_, t)| *t).chain(std::iter::once(now));
        let stages = marks
            .iter()
            .zip(ends)
            .map(|((name, t0), t1)| (name.clone(), (t1 - *t0).as_secs_f64()))
            .collect();
        (stages, (now - self.start).as_secs_f64())
    }
}

/// The core's stage observer, showing each stage on the spinner and marking it on `clock`.
pub fn stages_timed(spinner: &ProgressBar, clock: Arc<StageClock>) -> Progress {
    let s = spinner.clone();
    Progress::new(move |stage| {
        clock.mark(stage);
        s.set_message(stage.to_string());
    })
}
