//! The calibration's stage observer (`calibrate::Progress`, which `loopcal calibrate`
//! shows as a spinner on a terminal): every stage is reported, in order, with the solve's
//! iteration count, and the file writing stages of `commands::calibrate_campaign` follow.

use std::sync::{Arc, Mutex};

use loopcal::bench::EXAMPLE_SETUP;
use loopcal::commands::calibrate_campaign;
use loopcal_core::calibrate::Progress;
use loopcal_core::campaign::Campaign;
use loopcal_core::io::setup;
use loopcal_core::sim;
use tempfile::TempDir;

#[test]
fn calibration_reports_its_stages_in_order() {
    let mut s = setup::parse(EXAMPLE_SETUP, std::path::Path::new("examples/puma560/setup.toml")).expect("example setup");
    let opts = sim::SimOptions {
        poses: 60,
        validation_poses: 20,
        seed: 3,
        ..Default::default()
    };
    let c = sim::simulate(&s.spec, &opts);
    let seen = Arc::new(Mutex::new(Vec::<String>::new()));
    let log = seen.clone();
    s.spec.options.progress = Progress::new(move |stage| log.lock().unwrap().push(stage.to_string()));
    let tmp = TempDir::new().unwrap();
    let out = tmp.path().join("out");
    let done = calibrate_campaign(&s, &Campaign::of(c.calibration), Some(&Campaign::of(c.validation)), Some(&out)).expect("calibrates");
    let seen = seen.lock().unwrap().clone();
    let expected = [
        "registering the instrument".to_string(),
        "identifying".into(),
        format!(
            "choosing the parameters by 10-fold cross-validation ({} candidate sets)",
            done.outcome.selection.as_ref().map_or(0, |s| s.sets.len())
        ),
        format!("solving ({} parameters)", done.outcome.free.len()),
        format!("covariance (solved in {} iterations)", done.result.iterations),
        "scoring".into(),
        "writing result.json, calibrated.toml, errors.csv".into(),
        "writing report.html".into(),
    ];
    assert_eq!(seen, expected);
    assert!(out.join("report.html").is_file());
}
