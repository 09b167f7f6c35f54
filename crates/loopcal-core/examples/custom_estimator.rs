//! An estimator defined outside the library: plain Gauss–Newton, each step solving
//! R dx = -Q^T r on the triangular factor of the whitened Jacobian that the problem
//! accumulates block by block. It is registered by name, chosen by a setup's
//! `[method] estimator = "gauss-newton"`, and run on the bundled PUMA 560 example; its
//! estimates must equal those of `lm` to 1e-9. Run with
//! `cargo run --release -p loopcal-core --example custom_estimator` (exit status 1 if not).

use std::process::ExitCode;

use loopcal_core::calibrate::calibrate;
use loopcal_core::estimate::{registry, Estimator, Input, Report, Run};
use loopcal_core::io::setup;
use loopcal_core::lm::LeastSquares;
use nalgebra::DVector;

/// Gauss–Newton: undamped steps from the start until the step is below 1e-13 relative.
#[derive(Debug)]
struct GaussNewton;

impl Estimator for GaussNewton {
    fn name(&self) -> &'static str {
        "gauss-newton"
    }
    fn estimate(&self, input: &Input) -> Report {
        let p = input.problem;
        let mut x = p.start();
        let mut r = DVector::zeros(p.num_residuals());
        let mut ok = p.residuals(&x, &mut r);
        let mut history = vec![r.norm_squared()];
        let (mut iterations, mut converged) = (0, false);
        while ok && iterations < input.max_iterations {
            iterations += 1;
            let Some((rf, qtr)) = p.r_factor(&x, &r) else { break };
            let mut dx = -qtr;
            if !rf.solve_upper_triangular_mut(&mut dx) {
                break;
            }
            x += &dx;
            ok = p.residuals(&x, &mut r);
            history.push(r.norm_squared());
            if dx.norm() <= 1e-13 * (1.0 + x.norm()) {
                converged = ok;
                break;
            }
        }
        let termination = if converged {
            "Gauss-Newton step below 1e-13"
        } else {
            "Gauss-Newton did not converge"
        };
        let run = Run {
            iterations,
            evaluations: iterations + 1,
            converged,
            termination: termination.into(),
            history,
        };
        Report::at(p, &x, r, run)
    }
}

fn main() -> ExitCode {
    registry::register(&GaussNewton).expect("`gauss-newton` is a new name");
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/puma560/setup.toml");
    let lm = setup::load(&path).expect("the bundled example");
    let text = std::fs::read_to_string(&path).expect("the bundled example") + "\n[method]\nestimator = \"gauss-newton\"\n";
    let gn = setup::parse(&text, &path).expect("a Gauss-Newton setup");
    let (calib, valid) = lm.load_data().expect("the example's data");
    let a = calibrate(&lm.spec, &calib, valid.as_ref()).expect("lm calibrates");
    let b = calibrate(&gn.spec, &calib, valid.as_ref()).expect("Gauss-Newton calibrates");
    println!("{:<12} {:>20} {:>20} {:>10}", "parameter", a.estimator, b.estimator, "difference");
    let mut worst: f64 = 0.0;
    for &k in &a.free {
        let d = (a.estimate[k] - b.estimate[k]).abs();
        worst = worst.max(d);
        println!(
            "{:<12} {:>20.12} {:>20.12} {:>10.1e}",
            a.layout.params[k].name, a.estimate[k], b.estimate[k], d
        );
    }
    println!(
        "{} iterations ({}), {} iterations ({}); largest difference {worst:.1e}",
        a.solve.iterations, a.solve.termination, b.solve.iterations, b.solve.termination
    );
    if b.solve.converged && a.free == b.free && worst <= 1e-9 {
        ExitCode::SUCCESS
    } else {
        eprintln!("error: Gauss-Newton and lm disagree");
        ExitCode::from(1)
    }
}
