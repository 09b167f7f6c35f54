//! Orthogonal distance regression against published results.
//!
//! - York's weighting of Pearson's straight-line data (`tests/data/odr/pearson_york.json`,
//!   see the README there): intercept, slope and their standard errors scaled by
//!   S = sqrt(chi2 / dof), as York et al. (2004) give them;
//! - the three worked examples of the ODRPACK User's Guide
//!   (`tests/data/odr/odrpack_guide_examples.json`): an explicit model with three inputs held
//!   fixed, the implicit ellipse, and the two-response dielectric model with full 2 x 2
//!   response weights, zero-weighted observations, input weights 1e-4 / x^2 and fixed
//!   inputs; estimates, standard errors and weighted sums of squares.
//!
//! Every model has analytic derivatives, checked against central differences in
//! [`analytic_derivatives_match_finite_differences`], and the finite-difference path must
//! give the same fits. Run with `cargo test --release -p loopcal-core --test odr --
//! --nocapture` to see the table of expected and obtained values.

use std::path::PathBuf;

use loopcal_core::lm::{levenberg_marquardt, LeastSquares, LmOptions};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use loopcal_core::odr::{self, finite_difference_jacobians, Observations, OdrFit, OdrModel, OdrOptions};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;

fn load(file: &str) -> Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/odr").join(file);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("valid JSON")
}

fn vector(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
}

/// Checks |got - expected| <= tol |expected| and prints the line of the table.
fn check(what: &str, expected: f64, got: f64, tol: f64) {
    let rel = ((got - expected) / expected).abs();
    eprintln!("{what:<34} expected {expected:>22.15e} got {got:>22.15e} rel {rel:.1e} (tol {tol:.0e})");
    assert!(
        rel <= tol,
        "{what}: expected {expected}, got {got}, relative error {rel:e} > {tol:e}"
    );
}

// ---------------------------------------------------------------------------------------
// Models, each with analytic derivatives; `Fd` hides them to exercise the fallback.

/// y = a + b x.
struct Line;
impl OdrModel for Line {
    fn num_params(&self) -> usize {
        2
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn value(&self, b: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        out[0] = b[0] + b[1] * x[0];
        true
    }
    fn jacobians(&self, b: &[f64], x: &[f64], jb: &mut DMatrix<f64>, jx: &mut DMatrix<f64>) -> bool {
        jb[(0, 0)] = 1.0;
        jb[(0, 1)] = x[0];
        jx[(0, 0)] = b[1];
        true
    }
}

/// ODRPACK guide example 1: y = b1 + b2 (exp(b3 x) - 1)^2.
struct Explicit;
impl OdrModel for Explicit {
    fn num_params(&self) -> usize {
        3
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn value(&self, b: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        out[0] = b[0] + b[1] * ((b[2] * x[0]).exp() - 1.0).powi(2);
        true
    }
    fn jacobians(&self, b: &[f64], x: &[f64], jb: &mut DMatrix<f64>, jx: &mut DMatrix<f64>) -> bool {
        let e = (b[2] * x[0]).exp();
        jb[(0, 0)] = 1.0;
        jb[(0, 1)] = (e - 1.0).powi(2);
        jb[(0, 2)] = b[1] * 2.0 * (e - 1.0) * e * x[0];
        jx[(0, 0)] = b[1] * 2.0 * (e - 1.0) * e * b[2];
        true
    }
}

/// ODRPACK guide example 2, the implicit ellipse:
/// b3 (x1 - b1)^2 + 2 b4 (x1 - b1)(x2 - b2) + b5 (x2 - b2)^2 - 1 = 0.
struct Ellipse;
impl OdrModel for Ellipse {
    fn num_params(&self) -> usize {
        5
    }
    fn input_dim(&self) -> usize {
        2
    }
    fn output_dim(&self) -> usize {
        1
    }
    fn value(&self, b: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        let (u, v) = (x[0] - b[0], x[1] - b[1]);
        out[0] = b[2] * u * u + 2.0 * b[3] * u * v + b[4] * v * v - 1.0;
        true
    }
    fn jacobians(&self, b: &[f64], x: &[f64], jb: &mut DMatrix<f64>, jx: &mut DMatrix<f64>) -> bool {
        let (u, v) = (x[0] - b[0], x[1] - b[1]);
        let (fu, fv) = (2.0 * b[2] * u + 2.0 * b[3] * v, 2.0 * b[3] * u + 2.0 * b[4] * v);
        jb[(0, 0)] = -fu;
        jb[(0, 1)] = -fv;
        jb[(0, 2)] = u * u;
        jb[(0, 3)] = 2.0 * u * v;
        jb[(0, 4)] = v * v;
        jx[(0, 0)] = fu;
        jx[(0, 1)] = fv;
        true
    }
}

/// ODRPACK guide example 3, two responses (real and imaginary parts of a
/// Havriliak–Negami-type dielectric response): with theta = pi b4 / 2,
/// omega = (2 pi x exp(-b3))^b4, phi = atan2(omega sin theta, 1 + omega cos theta) and
/// r = (b1 - b2) ((1 + omega cos theta)^2 + (omega sin theta)^2)^(-b5/2),
/// y1 = b2 + r cos(b5 phi) and y2 = r sin(b5 phi).
struct Dielectric;
impl Dielectric {
    /// Values and, by forward-mode dual numbers written out, derivatives in (b, x).
    fn eval(b: &[f64], x: f64) -> Option<([f64; 2], [[f64; 6]; 2])> {
        if x < 0.0 {
            return None;
        }
        // derivatives with respect to (b1..b5, x), chain rule by hand
        let pi = std::f64::consts::PI;
        let theta = pi * b[3] / 2.0;
        let (ct, st) = (theta.cos(), theta.sin());
        let base = 2.0 * pi * x * (-b[2]).exp();
        let omega = base.powf(b[3]);
        // d omega: wrt b3: omega * b4 * (-1); wrt b4: omega ln(base); wrt x: omega b4 / x
        let mut dom = [0.0; 6];
        dom[2] = -omega * b[3];
        dom[3] = if base > 0.0 { omega * base.ln() } else { 0.0 };
        dom[5] = if x > 0.0 { omega * b[3] / x } else { 0.0 };
        let dtheta4 = pi / 2.0;
        let re = 1.0 + omega * ct;
        let im = omega * st;
        let mut dre = dom.map(|d| d * ct);
        let mut dim = dom.map(|d| d * st);
        dre[3] -= omega * st * dtheta4;
        dim[3] += omega * ct * dtheta4;
        let phi = im.atan2(re);
        let rr = re * re + im * im;
        let dphi: [f64; 6] = std::array::from_fn(|k| (re * dim[k] - im * dre[k]) / rr);
        let drr: [f64; 6] = std::array::from_fn(|k| 2.0 * (re * dre[k] + im * dim[k]));
        let pw = rr.powf(-b[4] / 2.0);
        let mut dpw: [f64; 6] = std::array::from_fn(|k| -b[4] / 2.0 * rr.powf(-b[4] / 2.0 - 1.0) * drr[k]);
        dpw[4] += -0.5 * rr.ln() * pw;
        let amp = b[0] - b[1];
        let r = amp * pw;
        let mut dr: [f64; 6] = std::array::from_fn(|k| amp * dpw[k]);
        dr[0] += pw;
        dr[1] -= pw;
        let a = b[4] * phi;
        let mut da: [f64; 6] = std::array::from_fn(|k| b[4] * dphi[k]);
        da[4] += phi;
        let (ca, sa) = (a.cos(), a.sin());
        let mut d1: [f64; 6] = std::array::from_fn(|k| dr[k] * ca - r * sa * da[k]);
        d1[1] += 1.0;
        let d2: [f64; 6] = std::array::from_fn(|k| dr[k] * sa + r * ca * da[k]);
        Some(([b[1] + r * ca, r * sa], [d1, d2]))
    }
}
impl OdrModel for Dielectric {
    fn num_params(&self) -> usize {
        5
    }
    fn input_dim(&self) -> usize {
        1
    }
    fn output_dim(&self) -> usize {
        2
    }
    fn value(&self, b: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        match Self::eval(b, x[0]) {
            Some((v, _)) => {
                out.copy_from_slice(&v);
                true
            }
            None => false,
        }
    }
    fn jacobians(&self, b: &[f64], x: &[f64], jb: &mut DMatrix<f64>, jx: &mut DMatrix<f64>) -> bool {
        let Some((_, d)) = Self::eval(b, x[0]) else { return false };
        for k in 0..2 {
            for j in 0..5 {
                jb[(k, j)] = d[k][j];
            }
            jx[(k, 0)] = d[k][5];
        }
        true
    }
}

/// A model with its analytic derivatives hidden: the solvers fall back to differences.
struct Fd<'a, M>(&'a M);
impl<M: OdrModel> OdrModel for Fd<'_, M> {
    fn num_params(&self) -> usize {
        self.0.num_params()
    }
    fn input_dim(&self) -> usize {
        self.0.input_dim()
    }
    fn output_dim(&self) -> usize {
        self.0.output_dim()
    }
    fn value(&self, b: &[f64], x: &[f64], out: &mut [f64]) -> bool {
        self.0.value(b, x, out)
    }
}

// ---------------------------------------------------------------------------------------
// The problems as the data files state them.

fn york() -> (Observations, Value) {
    let v = load("pearson_york.json");
    let d = &v["pearson_york"];
    let (x, y, wx, wy) = (vector(&d["x"]), vector(&d["y"]), vector(&d["wx"]), vector(&d["wy"]));
    let n = x.len();
    let mut obs = Observations::explicit(DMatrix::from_column_slice(n, 1, &x), DMatrix::from_column_slice(n, 1, &y)).unwrap();
    for i in 0..n {
        obs.set_input_weight(i, DMatrix::from_element(1, 1, wx[i])).unwrap();
        obs.set_response_weight(i, DMatrix::from_element(1, 1, wy[i])).unwrap();
    }
    (obs, d["published"]["LinearFitXYerrors.jl (York 2004)"].clone())
}

fn guide(name: &str) -> Value {
    load("odrpack_guide_examples.json")[name].clone()
}

fn explicit_problem() -> (Observations, Value) {
    let d = guide("odrpack_ug_explicit");
    let (x, y) = (vector(&d["x"]), vector(&d["y"]));
    let n = x.len();
    let mut obs = Observations::explicit(DMatrix::from_column_slice(n, 1, &x), DMatrix::from_column_slice(n, 1, &y)).unwrap();
    // "x[0], x[1], x[11] held fixed (ifixx=0)"
    for i in [0, 1, 11] {
        obs.fix_input(i, 0).unwrap();
    }
    (obs, d)
}

fn ellipse_problem() -> (Observations, Value) {
    let d = guide("odrpack_ug_implicit_ellipse");
    let (x1, x2) = (vector(&d["x1"]), vector(&d["x2"]));
    let n = x1.len();
    let x = DMatrix::from_fn(n, 2, |i, j| if j == 0 { x1[i] } else { x2[i] });
    (Observations::implicit(x).unwrap(), d)
}

/// The multi-response example with the guide's (and SciPy's `test_multi`) start
/// corrections: delta = 25 for 150 < x <= 1000, 560 up to 1e4, 9500 up to 1e5, 144000 above.
fn multi_problem() -> (Observations, Value, DMatrix<f64>) {
    let d = guide("odrpack_ug_multiresponse");
    let (x, y1, y2) = (vector(&d["x"]), vector(&d["y1"]), vector(&d["y2"]));
    let n = x.len();
    let y = DMatrix::from_fn(n, 2, |i, k| if k == 0 { y1[i] } else { y2[i] });
    let mut obs = Observations::explicit(DMatrix::from_column_slice(n, 1, &x), y).unwrap();
    let we = &d["we_2x2"];
    let w = DMatrix::from_fn(2, 2, |r, c| we[r][c].as_f64().unwrap());
    let zero_at = vector(&d["we_zero_at_x"]);
    let mut delta0 = DMatrix::zeros(n, 1);
    for i in 0..n {
        let xi = x[i];
        let wi = if zero_at.contains(&xi) { DMatrix::zeros(2, 2) } else { w.clone() };
        obs.set_response_weight(i, wi).unwrap();
        obs.set_input_weight(i, DMatrix::from_element(1, 1, 1e-4 / (xi * xi))).unwrap();
        if xi < 100.0 {
            obs.fix_input(i, 0).unwrap();
        }
        delta0[(i, 0)] = match xi {
            v if v <= 150.0 => 0.0,
            v if v <= 1000.0 => 25.0,
            v if v <= 10000.0 => 560.0,
            v if v <= 100000.0 => 9500.0,
            _ => 144000.0,
        };
    }
    (obs, d, delta0)
}

fn fit<M: OdrModel>(model: &M, obs: &Observations, beta0: &[f64], delta0: Option<DMatrix<f64>>) -> OdrFit {
    let opts = OdrOptions {
        initial_delta: delta0,
        ..OdrOptions::default()
    };
    let f = odr::fit(model, obs, beta0, &opts).expect("fit succeeds");
    eprintln!("  ({} iterations, {:?})", f.iterations, f.termination);
    assert!(f.converged(), "{:?}", f.termination);
    f
}

// ---------------------------------------------------------------------------------------

#[test]
fn york_line_with_weights_in_both_coordinates() {
    let (obs, published) = york();
    let f = fit(&Line, &obs, &[5.0, -0.5], None);
    let s = (f.wss / f.dof as f64).sqrt();
    eprintln!("York (2004) line, Pearson data with York weights:");
    check("intercept a", published["a"].as_f64().unwrap(), f.beta[0], 1e-9);
    check("slope b", published["b"].as_f64().unwrap(), f.beta[1], 1e-9);
    check(
        "sigma a (scaled)",
        published["sigma_a_scaled"].as_f64().unwrap(),
        f.sd_beta[0],
        1e-9,
    );
    check(
        "sigma b (scaled)",
        published["sigma_b_scaled"].as_f64().unwrap(),
        f.sd_beta[1],
        1e-9,
    );
    check("S = sqrt(chi2/dof)", published["S_sqrt_chi2_over_dof"].as_f64().unwrap(), s, 1e-9);
    // The file's rho_ab (-0.9433) is not compared: it is not the correlation of this
    // covariance (printed here), and the source does not say how it was formed.
    let rho = f.cov_beta[(0, 1)] / (f.cov_beta[(0, 0)] * f.cov_beta[(1, 1)]).sqrt();
    eprintln!("  correlation from the linearised covariance: {rho:.15}");
    assert_eq!(f.dof, 8);
}

/// The guide's estimates carry the digits ODRPACK's stopping tolerances leave (beta[2] is
/// 1.6e-6 from the minimum, whose location the dense joint problem solved by `lm` confirms
/// to 2e-12 in [`eliminated_solver_matches_the_dense_joint_problem`]); its WSS and residual
/// standard deviation are printed to 9 digits.
#[test]
fn odrpack_guide_explicit_example() {
    let (obs, d) = explicit_problem();
    let f = fit(&Explicit, &obs, &vector(&d["beta0"]), None);
    eprintln!("ODRPACK guide example 1 (explicit, x[0], x[1], x[11] fixed):");
    let (b, sd) = (vector(&d["expected_beta"]), vector(&d["expected_sd_beta"]));
    for j in 0..3 {
        check(&format!("beta[{j}]"), b[j], f.beta[j], 5e-6);
        check(&format!("sd_beta[{j}]"), sd[j], f.sd_beta[j], 1e-5);
    }
    // the guide prints WSS and the residual standard deviation to 9 digits
    check("WSS", d["expected_WSS"].as_f64().unwrap(), f.wss, 1e-8);
    check("residual sd", d["expected_res_sd"].as_f64().unwrap(), f.res_var.sqrt(), 1e-8);
    assert_eq!(f.dof, d["dof"].as_u64().unwrap() as usize);
    // fixed inputs stay where they are
    for i in [0, 1, 11] {
        assert_eq!(f.delta[(i, 0)], 0.0);
    }
    assert!(f.delta.iter().filter(|v| **v != 0.0).count() == 9);
}

/// The ellipse as ODRPACK solves it: the quadratic penalty problem
/// min sum |delta_i|^2 + rho sum f(x_i + delta_i; beta)^2, an explicit regression with zero
/// responses and response weight rho.
fn ellipse_penalty(rho: f64) -> OdrFit {
    let (obs, d) = ellipse_problem();
    let n = obs.len();
    let (x1, x2) = (vector(&d["x1"]), vector(&d["x2"]));
    let x = DMatrix::from_fn(n, 2, |i, j| if j == 0 { x1[i] } else { x2[i] });
    let mut pen = Observations::explicit(x, DMatrix::zeros(n, 1)).unwrap();
    for i in 0..n {
        pen.set_response_weight(i, DMatrix::from_element(1, 1, rho)).unwrap();
    }
    fit(&Ellipse, &pen, &vector(&d["beta0"]), None)
}

/// The implicit form solved exactly (constraints to rounding) lies within the guide's
/// printed values to 6 digits in beta; its standard errors and sum of squares differ by
/// 1.5e-5 and 5.7e-5, because ODRPACK stops its penalty method at a penalty of 1e5 (next
/// test): the exact constrained minimum has a slightly larger sum of squared corrections.
#[test]
fn odrpack_guide_implicit_ellipse() {
    let (obs, d) = ellipse_problem();
    let f = fit(&Ellipse, &obs, &vector(&d["beta0"]), None);
    eprintln!("ODRPACK guide example 2 (implicit ellipse, constraints exact):");
    let (b, sd) = (vector(&d["expected_beta"]), vector(&d["expected_sd_beta"]));
    for j in 0..5 {
        check(&format!("beta[{j}]"), b[j], f.beta[j], 2e-6);
        check(&format!("sd_beta[{j}]"), sd[j], f.sd_beta[j], 3e-5);
    }
    check(
        "WSS (weighted deltas)",
        d["expected_sum_sq_weighted_deltas"].as_f64().unwrap(),
        f.wss,
        1e-4,
    );
    assert_eq!(f.dof, d["dof"].as_u64().unwrap() as usize);
    // the corrected points lie on the fitted ellipse
    assert!(f.eps.amax() < 1e-12, "constraint residual {}", f.eps.amax());
    // the penalty solutions converge to the exact one as 1/rho
    let gap = |rho: f64| (ellipse_penalty(rho).beta - &f.beta).norm();
    let (g5, g7) = (gap(1e5), gap(1e7));
    eprintln!("  |beta(penalty) - beta(exact)|: {g5:.2e} at rho = 1e5, {g7:.2e} at rho = 1e7");
    assert!(g7 < 0.03 * g5 && g7 < 1e-7, "{g5:e} {g7:e}");
}

/// ODRPACK's own formulation of the ellipse, the penalty problem, at the penalty rho = 1e5
/// (inferred: the guide's sum of squared corrections is that of rho = 1e5 to 10 digits, and
/// 5.7e-5 below the exact constrained minimum's) reproduces the guide: the sum of squared corrections to 10 digits, beta and
/// the standard errors (which ODRPACK scales by the corrections' sum of squares alone) to
/// 6 digits, the digits ODRPACK's convergence tolerances leave.
#[test]
fn odrpack_guide_ellipse_as_odrpack_penalises_it() {
    let (_, d) = ellipse_problem();
    let f = ellipse_penalty(1e5);
    eprintln!("ODRPACK guide example 2 (penalty 1e5, as ODRPACK solves it):");
    let (b, sd) = (vector(&d["expected_beta"]), vector(&d["expected_sd_beta"]));
    let scale = (f.wss_delta / f.wss).sqrt();
    for j in 0..5 {
        check(&format!("beta[{j}]"), b[j], f.beta[j], 2e-6);
        check(&format!("sd_beta[{j}]"), sd[j], f.sd_beta[j] * scale, 2e-6);
    }
    check(
        "sum of squared deltas",
        d["expected_sum_sq_weighted_deltas"].as_f64().unwrap(),
        f.wss_delta,
        1e-8,
    );
}

#[test]
fn odrpack_guide_multiresponse_example() {
    let (obs, d, delta0) = multi_problem();
    let f = fit(&Dielectric, &obs, &vector(&d["beta0"]), Some(delta0));
    eprintln!("ODRPACK guide example 3 (two responses):");
    let (b, sd) = (vector(&d["expected_beta"]), vector(&d["expected_sd_beta"]));
    for j in 0..5 {
        check(&format!("beta[{j}]"), b[j], f.beta[j], 1e-7);
        check(&format!("sd_beta[{j}]"), sd[j], f.sd_beta[j], 1e-7);
    }
    check("WSS", d["expected_WSS"].as_f64().unwrap(), f.wss, 1e-8);
    // 23 observations, 2 of them with zero response weight, 5 parameters
    assert_eq!(f.dof, 16);
}

// ---------------------------------------------------------------------------------------
// The structured solver against the dense joint problem solved by `lm`.

/// The joint problem in (beta, delta) as one dense least-squares problem (m = 1): residuals
/// W_eps^(1/2) eps_i, then sqrt(w_delta,i) delta_i for every free input.
struct Dense<'a, M> {
    model: &'a M,
    x: Vec<f64>,
    y: DMatrix<f64>,
    we_sqrt: Vec<DMatrix<f64>>,
    wd_sqrt: Vec<f64>,
    free: Vec<usize>,
}

impl<M: OdrModel> Dense<'_, M> {
    fn point(&self, v: &DVector<f64>, i: usize) -> f64 {
        let p = self.model.num_params();
        self.x[i] + self.free.iter().position(|&k| k == i).map_or(0.0, |k| v[p + k])
    }
}

impl<M: OdrModel> LeastSquares for Dense<'_, M> {
    fn num_residuals(&self) -> usize {
        self.x.len() * self.model.output_dim() + self.free.len()
    }
    fn num_params(&self) -> usize {
        self.model.num_params() + self.free.len()
    }
    fn residuals(&self, v: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let (p, q) = (self.model.num_params(), self.model.output_dim());
        let mut out = vec![0.0; q];
        for i in 0..self.x.len() {
            if !self.model.value(&v.as_slice()[..p], &[self.point(v, i)], &mut out) {
                return false;
            }
            let e = DVector::from_iterator(q, (0..q).map(|k| out[k] - self.y[(i, k)]));
            r.rows_mut(i * q, q).copy_from(&(&self.we_sqrt[i] * e));
        }
        let base = self.x.len() * q;
        for (k, &i) in self.free.iter().enumerate() {
            r[base + k] = self.wd_sqrt[i] * v[p + k];
        }
        true
    }
    fn jacobian(&self, v: &DVector<f64>, j: &mut DMatrix<f64>) {
        let (p, q) = (self.model.num_params(), self.model.output_dim());
        let (mut jb, mut jx) = (DMatrix::zeros(q, p), DMatrix::zeros(q, 1));
        j.fill(0.0);
        for i in 0..self.x.len() {
            assert!(self.model.jacobians(&v.as_slice()[..p], &[self.point(v, i)], &mut jb, &mut jx));
            j.view_mut((i * q, 0), (q, p)).copy_from(&(&self.we_sqrt[i] * &jb));
            if let Some(k) = self.free.iter().position(|&k| k == i) {
                j.view_mut((i * q, p + k), (q, 1)).copy_from(&(&self.we_sqrt[i] * &jx));
            }
        }
        let base = self.x.len() * q;
        for (k, &i) in self.free.iter().enumerate() {
            j[(base + k, p + k)] = self.wd_sqrt[i];
        }
    }
}

fn symmetric_sqrt(w: &DMatrix<f64>) -> DMatrix<f64> {
    let e = w.clone().symmetric_eigen();
    let s = e.eigenvalues.map(|l| l.max(0.0).sqrt());
    &e.eigenvectors * DMatrix::from_diagonal(&s) * e.eigenvectors.transpose()
}

/// Example 1 and the two-response example: the eliminated Levenberg–Marquardt and the
/// NIST-checked `lm` on the dense (p + n) unknowns reach the same minimum.
#[test]
fn eliminated_solver_matches_the_dense_joint_problem() {
    // example 1: unit weights, x[0], x[1], x[11] fixed
    let (obs, d) = explicit_problem();
    let beta0 = vector(&d["beta0"]);
    let f = fit(&Explicit, &obs, &beta0, None);
    let x = vector(&d["x"]);
    let n = x.len();
    let dense = Dense {
        model: &Explicit,
        x: x.clone(),
        y: DMatrix::from_column_slice(n, 1, &vector(&d["y"])),
        we_sqrt: vec![DMatrix::identity(1, 1); n],
        wd_sqrt: vec![1.0; n],
        free: (2..11).collect(),
    };
    compare_dense(&dense, &beta0, None, &f);

    // the two-response example, with its start corrections
    let (obs, d, delta0) = multi_problem();
    let beta0 = vector(&d["beta0"]);
    let f = fit(&Dielectric, &obs, &beta0, Some(delta0.clone()));
    let x = vector(&d["x"]);
    let n = x.len();
    let we = &d["we_2x2"];
    let w = DMatrix::from_fn(2, 2, |r, c| we[r][c].as_f64().unwrap());
    let zero_at = vector(&d["we_zero_at_x"]);
    let dense = Dense {
        model: &Dielectric,
        x: x.clone(),
        y: DMatrix::from_fn(n, 2, |i, k| vector(&d[if k == 0 { "y1" } else { "y2" }])[i]),
        we_sqrt: x
            .iter()
            .map(|xi| {
                if zero_at.contains(xi) {
                    DMatrix::zeros(2, 2)
                } else {
                    symmetric_sqrt(&w)
                }
            })
            .collect(),
        wd_sqrt: x.iter().map(|xi| 1e-2 / xi).collect(),
        free: (0..n).filter(|&i| x[i] >= 100.0).collect(),
    };
    compare_dense(&dense, &beta0, Some(delta0), &f);
}

fn compare_dense<M: OdrModel>(dense: &Dense<'_, M>, beta0: &[f64], delta0: Option<DMatrix<f64>>, f: &OdrFit) {
    let p = beta0.len();
    let mut v0 = DVector::zeros(p + dense.free.len());
    v0.rows_mut(0, p).copy_from_slice(beta0);
    if let Some(d0) = delta0 {
        for (k, &i) in dense.free.iter().enumerate() {
            v0[p + k] = d0[(i, 0)];
        }
    }
    let lm = levenberg_marquardt(
        dense,
        &v0,
        &LmOptions {
            max_iterations: 1000,
            ..LmOptions::default()
        },
    );
    assert!(lm.converged(), "{:?}", lm.termination);
    for j in 0..p {
        let rel = ((f.beta[j] - lm.x[j]) / lm.x[j]).abs();
        eprintln!("  beta[{j}]: eliminated {:.15e} dense {:.15e} rel {rel:.1e}", f.beta[j], lm.x[j]);
        assert!(rel < 1e-9, "beta[{j}] {rel:e}");
    }
    for (k, &i) in dense.free.iter().enumerate() {
        assert!(
            (f.delta[(i, 0)] - lm.x[p + k]).abs() <= 1e-8 * (1.0 + lm.x[p + k].abs()),
            "delta[{i}]"
        );
    }
    assert!(((f.wss - lm.cost) / lm.cost).abs() < 1e-12, "{} {}", f.wss, lm.cost);
}

// ---------------------------------------------------------------------------------------
// Derivatives.

fn assert_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
    for (u, v) in a.iter().zip(b.iter()) {
        assert!(
            (u - v).abs() <= tol * (1.0 + u.abs().max(v.abs())),
            "{what}: analytic {u} vs differences {v}"
        );
    }
}

fn compare_derivatives<M: OdrModel>(model: &M, beta: &[f64], x: &[f64], what: &str) {
    let (p, m, q) = (model.num_params(), model.input_dim(), model.output_dim());
    let (mut ab, mut ax) = (DMatrix::zeros(q, p), DMatrix::zeros(q, m));
    let (mut fb, mut fx) = (DMatrix::zeros(q, p), DMatrix::zeros(q, m));
    assert!(model.jacobians(beta, x, &mut ab, &mut ax), "{what}: analytic derivatives");
    assert!(finite_difference_jacobians(model, beta, x, &mut fb, &mut fx));
    // scale by the function's size: the difference error is relative to |f| / h
    let mut out = vec![0.0; q];
    model.value(beta, x, &mut out);
    let size = out.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    assert_close(&(&ab / size), &(&fb / size), 1e-8, &format!("{what} d/dbeta"));
    assert_close(&(&ax / size), &(&fx / size), 1e-8, &format!("{what} d/dx"));
}

#[test]
fn analytic_derivatives_match_finite_differences() {
    compare_derivatives(&Line, &[5.4, -0.48], &[3.3], "line");
    for x in [0.0, 5.0, 34.5, 100.0] {
        compare_derivatives(&Explicit, &[1264.6, -54.0, -0.0878], &[x], "explicit");
    }
    for (x1, x2) in [(0.5, -0.12), (2.36, -4.75), (-3.44, -4.86)] {
        compare_derivatives(&Ellipse, &[-1.0, -2.9, 0.0876, 0.0162, 0.0798], &[x1, x2], "ellipse");
    }
    for x in [30.0, 1000.0, 150000.0] {
        compare_derivatives(&Dielectric, &[4.38, 2.43, 8.0, 0.51, 0.517], &[x], "dielectric");
    }
}

/// Without analytic derivatives the fits fall back to central differences and reach the
/// same minimum.
#[test]
fn finite_difference_fallback_gives_the_same_fits() {
    let (obs, _) = york();
    let (a, b) = (fit(&Line, &obs, &[5.0, -0.5], None), fit(&Fd(&Line), &obs, &[5.0, -0.5], None));
    assert!((a.beta - b.beta).amax() < 1e-9 && (a.sd_beta - b.sd_beta).amax() < 1e-9);
    let (obs, d) = explicit_problem();
    let beta0 = vector(&d["beta0"]);
    let (a, b) = (fit(&Explicit, &obs, &beta0, None), fit(&Fd(&Explicit), &obs, &beta0, None));
    for j in 0..3 {
        assert!(((a.beta[j] - b.beta[j]) / a.beta[j]).abs() < 1e-7, "beta[{j}]");
        assert!(((a.sd_beta[j] - b.sd_beta[j]) / a.sd_beta[j]).abs() < 1e-6, "sd_beta[{j}]");
    }
    let (obs, d) = ellipse_problem();
    let beta0 = vector(&d["beta0"]);
    let (a, b) = (fit(&Ellipse, &obs, &beta0, None), fit(&Fd(&Ellipse), &obs, &beta0, None));
    for j in 0..5 {
        assert!(((a.beta[j] - b.beta[j]) / a.beta[j]).abs() < 1e-7, "beta[{j}]");
        assert!(((a.sd_beta[j] - b.sd_beta[j]) / a.sd_beta[j]).abs() < 1e-6, "sd_beta[{j}]");
    }
}

// ---------------------------------------------------------------------------------------
// Limits and bad input.

/// With every input held fixed the explicit fit is ordinary weighted least squares.
#[test]
fn fixed_inputs_give_ordinary_least_squares() {
    let (mut obs, d) = explicit_problem();
    for i in 0..obs.len() {
        obs.fix_inputs(i).unwrap();
    }
    let beta0 = vector(&d["beta0"]);
    let f = fit(&Explicit, &obs, &beta0, None);
    assert_eq!(f.delta.amax(), 0.0);
    let x = vector(&d["x"]);
    let n = x.len();
    let dense = Dense {
        model: &Explicit,
        x,
        y: DMatrix::from_column_slice(n, 1, &vector(&d["y"])),
        we_sqrt: vec![DMatrix::identity(1, 1); n],
        wd_sqrt: vec![1.0; n],
        free: vec![],
    };
    compare_dense(&dense, &beta0, None, &f);
}

/// Points exactly on a line: the fit is exact whatever the weights.
#[test]
fn exact_data_are_fitted_exactly() {
    let x: Vec<f64> = (0..8).map(|i| i as f64 * 0.7 - 1.0).collect();
    let y: Vec<f64> = x.iter().map(|v| 0.25 - 1.5 * v).collect();
    let mut obs = Observations::explicit(DMatrix::from_column_slice(8, 1, &x), DMatrix::from_column_slice(8, 1, &y)).unwrap();
    for i in 0..8 {
        obs.set_input_sigmas(i, &[0.1 + i as f64 * 0.01]).unwrap();
        obs.set_response_sigmas(i, &[0.2]).unwrap();
    }
    let f = odr::fit(&Line, &obs, &[0.0, 1.0], &OdrOptions::default()).unwrap();
    assert!((f.beta[0] - 0.25).abs() < 1e-12 && (f.beta[1] + 1.5).abs() < 1e-12, "{}", f.beta);
    assert!(f.wss < 1e-24);
}

#[test]
fn bad_input_is_refused_with_a_clear_error() {
    let x = DMatrix::from_column_slice(3, 1, &[0.0, 1.0, 2.0]);
    let y = DMatrix::from_column_slice(3, 1, &[0.0, 1.0, 2.1]);
    let mut obs = Observations::explicit(x.clone(), y.clone()).unwrap();
    let err = |r: loopcal_core::Result<()>| r.unwrap_err().to_string();
    assert!(err(obs.set_input_sigmas(0, &[0.0])).contains("positive"));
    assert!(err(obs.set_response_sigmas(1, &[-1.0])).contains("positive"));
    assert!(err(obs.set_response_weight(0, DMatrix::from_element(1, 1, -2.0))).contains("positive semi-definite"));
    assert!(err(obs.fix_input(7, 0)).contains("out of range"));
    assert!(err(obs.set_input_weight(0, DMatrix::identity(2, 2))).contains("1 x 1"));
    assert!(Observations::explicit(x.clone(), DMatrix::zeros(2, 1))
        .unwrap_err()
        .to_string()
        .contains("responses"));
    let nan = DMatrix::from_column_slice(3, 1, &[0.0, f64::NAN, 2.0]);
    assert!(Observations::implicit(nan).unwrap_err().to_string().contains("not finite"));
    let opts = OdrOptions::default();
    let fit_err = |o: &Observations, b: &[f64]| odr::fit(&Line, o, b, &opts).unwrap_err().to_string();
    assert!(fit_err(&obs, &[1.0]).contains("1 start values for 2 parameters"));
    assert!(fit_err(&obs, &[1.0, f64::INFINITY]).contains("finite"));
    // two observations, two parameters: nothing left to estimate the variance from
    let two = Observations::explicit(x.rows(0, 2).into_owned(), y.rows(0, 2).into_owned()).unwrap();
    assert!(fit_err(&two, &[0.0, 1.0]).contains("no degrees of freedom"));
    // a zero input weight on a free input
    obs.set_input_weight(2, DMatrix::zeros(1, 1)).unwrap();
    assert!(fit_err(&obs, &[0.0, 1.0]).contains("not positive definite"));
    // ... is fine once that input is fixed
    obs.fix_input(2, 0).unwrap();
    assert!(odr::fit(&Line, &obs, &[0.0, 1.0], &opts).is_ok());
    // implicit: an observation with every input fixed cannot meet its constraint
    let (mut ell, d) = ellipse_problem();
    ell.fix_inputs(4).unwrap();
    let e = odr::fit(&Ellipse, &ell, &vector(&d["beta0"]), &opts).unwrap_err().to_string();
    assert!(e.contains("observation 4"), "{e}");
    // a line cannot be fitted to points that all share one x with fixed inputs
    let mut same = Observations::explicit(
        DMatrix::from_element(4, 1, 1.0),
        DMatrix::from_column_slice(4, 1, &[1.0, 2.0, 3.0, 4.0]),
    )
    .unwrap();
    for i in 0..4 {
        same.fix_inputs(i).unwrap();
    }
    assert!(fit_err(&same, &[0.0, 1.0]).contains("do not determine"));
}

/// Honest standard errors: over seeded campaigns of a line with known, unequal errors in
/// both coordinates, the unscaled covariance (the sigmas are the true ones) predicts the
/// scatter of the estimates: z-score RMS within 0.1 of 1 for intercept and slope.
#[test]
fn standard_errors_match_the_scatter() {
    let mut rng = ChaCha8Rng::seed_from_u64(1010);
    let g = Normal::new(0.0, 1.0).unwrap();
    let (a, b) = (0.4, -1.3);
    let n = 15;
    let xs: Vec<f64> = (0..n).map(|i| i as f64 * 0.2).collect();
    let sx: Vec<f64> = (0..n).map(|i| 0.02 + 0.01 * (i % 4) as f64).collect();
    let sy: Vec<f64> = (0..n).map(|i| 0.05 + 0.02 * (i % 3) as f64).collect();
    let trials = 400;
    let (mut za, mut zb) = (0.0, 0.0);
    for _ in 0..trials {
        let x: Vec<f64> = (0..n).map(|i| xs[i] + sx[i] * g.sample(&mut rng)).collect();
        let y: Vec<f64> = (0..n).map(|i| a + b * xs[i] + sy[i] * g.sample(&mut rng)).collect();
        let mut obs = Observations::explicit(DMatrix::from_column_slice(n, 1, &x), DMatrix::from_column_slice(n, 1, &y)).unwrap();
        for i in 0..n {
            obs.set_input_sigmas(i, &[sx[i]]).unwrap();
            obs.set_response_sigmas(i, &[sy[i]]).unwrap();
        }
        let f = odr::fit(&Line, &obs, &[0.0, -1.0], &OdrOptions::default()).unwrap();
        assert!(f.converged());
        za += (f.beta[0] - a).powi(2) / f.cov_beta[(0, 0)];
        zb += (f.beta[1] - b).powi(2) / f.cov_beta[(1, 1)];
    }
    let (za, zb) = ((za / trials as f64).sqrt(), (zb / trials as f64).sqrt());
    eprintln!("z-score RMS: intercept {za:.3}, slope {zb:.3}");
    assert!((za - 1.0).abs() < 0.1 && (zb - 1.0).abs() < 0.1, "{za} {zb}");
}
