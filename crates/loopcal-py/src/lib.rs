//! Python bindings of loopcal (PyO3; exchange format "Python package"): `calibrate`,
//! `calibrate_arrays`, `simulate` and `index` return plain dicts with the names of
//! `result.json` (and of the commands' `--json`); bad input raises `InputError` (a
//! `ValueError`) with the command's one-line message, an unsolvable problem `SolveError`.
//!
//! Every call runs in a worker thread with the GIL released; the calling thread waits,
//! checking for Ctrl-C every 50 ms (an interrupt raises `KeyboardInterrupt` at once and the
//! worker's result is dropped). A panic in the worker becomes a `RuntimeError` that says it
//! is a bug: nothing crosses into the interpreter unhandled.

mod arrays;
mod convert;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::mpsc::RecvTimeoutError;
use std::time::Duration;

use loopcal::commands;
use loopcal_core::io::output::write_file;
use loopcal_core::io::setup;
use loopcal_core::{sim, Error};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

create_exception!(
    loopcal,
    InputError,
    PyValueError,
    "Bad input: a missing or malformed file, a wrong column, a NaN, too few poses. The message is the \
     command's one line: the file and the line or field at fault, and what is wrong."
);
create_exception!(
    loopcal,
    SolveError,
    PyRuntimeError,
    "A well-formed problem that cannot be solved: nothing identifiable, degenerate data."
);

/// The Python exception of a core error.
fn py_error(e: Error) -> PyErr {
    match e {
        Error::Input { .. } => InputError::new_err(e.to_string()),
        Error::Unsolvable { .. } => SolveError::new_err(e.to_string()),
    }
}

/// Runs `work` in a worker thread with the GIL released, checking for Ctrl-C while it runs
/// (module documentation).
fn run<T: Send + 'static>(py: Python<'_>, work: impl FnOnce() -> Result<T, Error> + Send + 'static) -> PyResult<T> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        // The receiver is gone only after an interrupt: the result is dropped.
        let _ = tx.send(catch_unwind(AssertUnwindSafe(work)));
    });
    let mut rx = rx;
    let outcome = loop {
        // The receiver goes into the GIL-free wait and comes back (it is Send, not Sync).
        let (back, got) = py.detach(move || {
            let got = rx.recv_timeout(Duration::from_millis(50));
            (rx, got)
        });
        rx = back;
        match got {
            Ok(outcome) => break outcome,
            Err(RecvTimeoutError::Timeout) => {
                // Ctrl-C (or any pending signal handler's exception) ends the wait at once.
                py.check_signals()?;
            }
            Err(RecvTimeoutError::Disconnected) => {
                return Err(PyRuntimeError::new_err(
                    "loopcal internal error (a bug): the worker thread vanished",
                ))
            }
        }
    };
    match outcome {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(py_error(e)),
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(PyRuntimeError::new_err(format!(
                "loopcal internal error (a bug; please report it with the input): {what}"
            )))
        }
    }
}

/// Calibrates the robot of a setup file on its data.
///
/// `setup` is the path of a setup TOML (exchange format v1); its `data` (and `validation`)
/// CSV files are read. Returns what `result.json` holds, plus `warnings` (list of str) and
/// `arrays`: `names`, `estimate`, `std` (numpy arrays over the identified parameters, SI
/// units) and `covariance` (their covariance matrix). With `out`, the command's files
/// (`result.json`, `calibrated.toml`, `errors.csv`, `report.html`) are written there.
///
/// Example:
///
///     >>> import loopcal
///     >>> r = loopcal.calibrate("examples/puma560/setup.toml")
///     >>> r["converged"], round(r["validation"]["rms_after"] * 1e6, 1)
///     (True, 10.5)
///
/// Raises `InputError` for bad input (file, line or field named), `SolveError` for an
/// unsolvable problem.
#[pyfunction]
#[pyo3(signature = (setup, out=None))]
fn calibrate(py: Python<'_>, setup: PathBuf, out: Option<PathBuf>) -> PyResult<Py<PyAny>> {
    let result = run(py, move || {
        let s = setup::load(&setup)?;
        let (calib, valid) = s.load_data()?;
        let c = commands::calibrate_campaign(&s, &calib, valid.as_ref(), out.as_deref())?;
        Ok(convert::Calibration::of(&c))
    })?;
    result.into_py(py)
}

/// Calibrates the robot of a setup file on data given as arrays instead of its CSV files.
///
/// `q` is poses x joints (the setup's joint columns, in its units), `measured` poses x the
/// measurement kind's CSV columns in their CSV order (for `position`: x, y, z; for `pose`:
/// x, y, z, qw, qx, qy, qz), numpy arrays or nested lists of numbers; `validation` an
/// optional `(q, measured)` pair. The result is that of `calibrate`; with `out` the same
/// files are written.
///
/// Example:
///
///     >>> import csv, loopcal
///     >>> rows = list(csv.DictReader(open("examples/puma560/calibration.csv")))
///     >>> q = [[float(r[f"q{i}"]) for i in range(1, 7)] for r in rows]
///     >>> xyz = [[float(r[c]) for c in "xyz"] for r in rows]
///     >>> r = loopcal.calibrate_arrays("examples/puma560/setup.toml", q, xyz)
///     >>> r["converged"]
///     True
///
/// Raises `InputError` naming the array, row and column at fault (wrong shape, a value
/// that is not a finite number, too few poses), `SolveError` for an unsolvable problem.
#[pyfunction]
#[pyo3(signature = (setup, q, measured, validation=None, out=None))]
fn calibrate_arrays(
    py: Python<'_>,
    setup: PathBuf,
    q: &Bound<'_, PyAny>,
    measured: &Bound<'_, PyAny>,
    validation: Option<&Bound<'_, PyAny>>,
    out: Option<PathBuf>,
) -> PyResult<Py<PyAny>> {
    let calib = arrays::Pair::extract(q, measured, "q", "measured")?;
    let valid = match validation {
        None => None,
        Some(v) => {
            let (vq, vm): (Bound<'_, PyAny>, Bound<'_, PyAny>) = v
                .extract()
                .map_err(|_| InputError::new_err("validation: give a (q, measured) pair"))?;
            Some(arrays::Pair::extract(&vq, &vm, "validation q", "validation measured")?)
        }
    };
    let result = run(py, move || {
        let mut s = setup::load(&setup)?;
        let (calib, calib_csv) = calib.campaign(&s, false)?;
        let valid = match valid {
            Some(v) => Some(v.campaign(&s, true)?),
            None => None,
        };
        // The data files the results name: with `out`, the arrays written there as CSV (so
        // that calibrated.toml reads back); without, the arrays themselves.
        match &out {
            Some(dir) => {
                commands::make_dir(dir)?;
                s.data = dir.join("calibration.csv");
                write_file(&s.data, &calib_csv)?;
                s.validation = match &valid {
                    Some((_, text)) => {
                        let path = dir.join("validation.csv");
                        write_file(&path, text)?;
                        Some(path)
                    }
                    None => None,
                };
            }
            None => {
                s.data = PathBuf::from("the calibration arrays (q, measured)");
                s.validation = valid.as_ref().map(|_| PathBuf::from("the validation arrays"));
            }
        }
        let c = commands::calibrate_campaign(&s, &calib, valid.as_ref().map(|v| &v.0), out.as_deref())?;
        Ok(convert::Calibration::of(&c))
    })?;
    result.into_py(py)
}

/// Writes a synthetic campaign of a setup (as `loopcal simulate`) into `out` and returns
/// the summary `simulate --json` prints: `setup` (the written setup, which `calibrate`
/// accepts), `calibration_poses`, `validation_poses`, `seed`, `truth`.
///
/// Example:
///
///     >>> import loopcal
///     >>> s = loopcal.simulate("examples/puma560/nominal.toml", 200, 7, "sim")
///     >>> loopcal.calibrate(s["setup"])["converged"]
///     True
#[pyfunction]
#[pyo3(signature = (setup, poses, seed=1, out="loopcal-sim".into()))]
fn simulate(py: Python<'_>, setup: PathBuf, poses: usize, seed: u64, out: PathBuf) -> PyResult<Py<PyAny>> {
    let summary = run(py, move || {
        let s = setup::load(&setup)?;
        let opts = sim::SimOptions {
            poses,
            validation_poses: (poses / 2).max(10),
            seed,
            ..Default::default()
        };
        Ok(commands::simulate_into(&s, &opts, &out)?.0)
    })?;
    convert::json_to_py(py, &summary)
}

/// The mobility and calibration index C = S - M of a mechanism file (as `loopcal index
/// --json`); with `parameters`, also the least number of poses that identifies them.
///
/// Example:
///
///     >>> import loopcal
///     >>> loopcal.index("examples/mechanisms/serial_full_pose.toml")["calibration_index"]
///     6
#[pyfunction]
#[pyo3(signature = (mechanism, parameters=None))]
fn index(py: Python<'_>, mechanism: PathBuf, parameters: Option<usize>) -> PyResult<Py<PyAny>> {
    let v = run(py, move || Ok(commands::index_of(&mechanism, parameters)?.0))?;
    convert::json_to_py(py, &v)
}

/// loopcal: kinematic calibration of robots (Rust core).
#[pymodule]
fn _loopcal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(index, m)?)?;
    m.add("InputError", m.py().get_type::<InputError>())?;
    m.add("SolveError", m.py().get_type::<SolveError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
