//! Runs one case in its own thread with a time budget: a panic or a hang becomes a failure
//! message instead of a crashed or stuck test binary.
#![allow(dead_code)]

use std::sync::mpsc;
use std::time::Duration;

/// Time budget of one reader case: generous for a shared 2-core machine, far below what a
/// loop that does not end would take to notice.
pub const READER_BUDGET: Duration = Duration::from_secs(10);

/// Time budget of one case that calibrates a small campaign.
pub const CALIBRATE_BUDGET: Duration = Duration::from_secs(30);

/// `f()` run within `budget`; `Err` names `what` and says whether it panicked (with the
/// panic's message) or ran over the budget (the thread is then left behind, detached).
pub fn guarded<T: Send + 'static>(what: &str, budget: Duration, f: impl FnOnce() -> T + Send + 'static) -> Result<T, String> {
    let (tx, rx) = mpsc::channel();
    let handle = std::thread::Builder::new()
        .name(format!("fuzz case: {what}"))
        .spawn(move || {
            let _ = tx.send(f());
        })
        .map_err(|e| format!("{what}: cannot start the case's thread: {e}"))?;
    match rx.recv_timeout(budget) {
        Ok(v) => {
            let _ = handle.join();
            Ok(v)
        }
        Err(mpsc::RecvTimeoutError::Timeout) => Err(format!("HANG: {what} ran over its {budget:?} budget")),
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            let payload = handle.join().err();
            let msg = payload
                .as_ref()
                .and_then(|p| {
                    p.downcast_ref::<String>()
                        .cloned()
                        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                })
                .unwrap_or_else(|| "(no message)".into());
            Err(format!("PANIC: {what}: {msg}"))
        }
    }
}
