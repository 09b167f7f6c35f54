//! Rust values to Python objects: JSON to dicts and lists, parameter vectors and the
//! covariance to numpy arrays (lists when numpy is not installed).

use loopcal::commands::Calibrated;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// A JSON value as the Python object `json.loads` would give.
pub fn json_to_py(py: Python<'_>, v: &serde_json::Value) -> PyResult<Py<PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None(),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any().unbind(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any().unbind(),
            (None, Some(f)) => f.into_pyobject(py)?.into_any().unbind(),
            _ => py.None(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any().unbind(),
        Value::Array(a) => {
            let list = PyList::empty(py);
            for x in a {
                list.append(json_to_py(py, x)?)?;
            }
            list.into_any().unbind()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json_to_py(py, x)?)?;
            }
            d.into_any().unbind()
        }
    })
}

/// What a calibration returns to Python, gathered in the worker (plain data).
pub struct Calibration {
    result: serde_json::Value,
    warnings: Vec<String>,
    names: Vec<String>,
    estimate: Vec<f64>,
    std: Vec<f64>,
    covariance: Vec<Vec<f64>>,
}

impl Calibration {
    /// The parts of a calibration.
    pub fn of(c: &Calibrated) -> Calibration {
        let o = &c.outcome;
        let cov = &o.covariance.covariance;
        Calibration {
            result: serde_json::to_value(&c.result).expect("result.json is JSON"),
            warnings: c.warnings.clone(),
            names: o.free.iter().map(|&k| o.layout.params[k].name.clone()).collect(),
            estimate: o.free.iter().map(|&k| o.estimate[k]).collect(),
            std: o.free.iter().map(|&k| o.std[k]).collect(),
            covariance: (0..cov.nrows()).map(|i| cov.row(i).iter().cloned().collect()).collect(),
        }
    }

    /// The result dict: `result.json`'s keys, `warnings` and `arrays`.
    pub fn into_py(self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let d = json_to_py(py, &self.result)?;
        let dict = d.bind(py).downcast::<PyDict>()?.clone();
        dict.set_item("warnings", self.warnings)?;
        let arrays = PyDict::new(py);
        let numpy = py.import("numpy").ok();
        let array = |v: Py<PyAny>| -> PyResult<Py<PyAny>> {
            match &numpy {
                Some(np) => Ok(np.call_method1("asarray", (v,))?.unbind()),
                None => Ok(v),
            }
        };
        arrays.set_item("names", self.names)?;
        arrays.set_item("estimate", array(self.estimate.into_pyobject(py)?.into_any().unbind())?)?;
        arrays.set_item("std", array(self.std.into_pyobject(py)?.into_any().unbind())?)?;
        arrays.set_item("covariance", array(self.covariance.into_pyobject(py)?.into_any().unbind())?)?;
        dict.set_item("arrays", arrays)?;
        Ok(d)
    }
}
