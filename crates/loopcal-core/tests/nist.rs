//! The Levenberg–Marquardt core against the NIST StRD nonlinear regression problems.
//!
//! The 27 datasets (`tests/data/nist/`, see the README there) are parsed from their `.dat`
//! files: start values 1 and 2, certified parameters, certified standard deviations,
//! certified residual sum of squares (RSS) and data. Every model has hand-written exact
//! derivatives, checked against central finite differences in
//! [`analytic_derivatives_match_finite_differences`].
//!
//! [`nist_strd_certified_values`] runs `levenberg_marquardt` from both starts of every
//! problem and asks, in log relative error LRE = -log10(|est - cert| / |cert|):
//!
//! - LRE >= 6 in every parameter and LRE >= 9 in the RSS;
//! - LRE >= 4 in every standard deviation sqrt(RSS / (m - n) [(J^T J)^-1]_jj), computed
//!   from the R factor of the QR of J at the solution as R^-1 R^-T (the covariance path).
//!   (m - n, not the file's "Degrees of Freedom" line: Rat43's file misprints it as 9.)
//!
//! Two documented exceptions:
//!
//! - BoxBOD from Start 1 (b = (1, 1), far from the solution at (213.8, 0.547)) may either
//!   converge to the certified values or stop with a non-converged termination; it must
//!   never claim convergence (`converged()`) at a wrong answer;
//! - Lanczos1's RSS is certified at 1.4e-25, below the double-precision rounding of its
//!   data (exact values of a sum of exponentials, given to 13 significant digits), so only
//!   its parameters are checked, with RSS < 1e-20; its certified standard deviations scale
//!   with the root of that RSS and are not checked either.
//!
//! The harness passes `LmOptions { max_iterations: 1000, ..Default::default() }`: a few of
//! the far starts (MGH10, Bennett5, ...) need several hundred iterations, more than the
//! default limit is meant for in calibration use. Those far starts are also sensitive to
//! the details of the trust-region schedule (MGH10 from Start 1 in particular: other
//! first trust radii than |D x0| can end on its asymptote b2 -> -infinity or run out of
//! iterations), so a change to `lm.rs` that fails one of them deserves a look at the
//! trajectory before any tolerance here is loosened. The table is printed on stderr; run with
//! `cargo test --release -p loopcal-core --test nist -- --nocapture` to see it.

use std::f64::consts::PI;
use std::path::PathBuf;

use loopcal_core::lm::{levenberg_marquardt, LeastSquares, LmOptions, Termination};
use nalgebra::{DMatrix, DVector};

// ---------------------------------------------------------------------------------------
// The .dat format.

/// One parsed NIST StRD nonlinear regression dataset.
#[derive(Debug, Clone)]
struct Dataset {
    name: String,
    /// The model statement (lines after `Model:` up to the start values), verbatim.
    model: String,
    start1: Vec<f64>,
    start2: Vec<f64>,
    certified: Vec<f64>,
    certified_sd: Vec<f64>,
    certified_rss: f64,
    certified_residual_sd: f64,
    /// The degrees of freedom as the file states them (Rat43's file says 9, but its
    /// residual standard deviation, like every other file's, uses m - n = 11).
    stated_degrees_of_freedom: usize,
    /// Responses, already transformed as the model states (log(y) for Nelson).
    y: Vec<f64>,
    /// Predictors of each observation.
    x: Vec<Vec<f64>>,
}

fn data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/nist")
}

fn number(tok: &str, what: &str, name: &str) -> f64 {
    tok.parse::<f64>()
        .unwrap_or_else(|e| panic!("{name}: cannot parse {what} {tok:?}: {e}"))
}

fn last_number(line: &str, name: &str) -> f64 {
    let tok = line.split_whitespace().last().unwrap_or("");
    number(tok, line.trim(), name)
}

fn parse_dataset(name: &str, text: &str) -> Dataset {
    let lines: Vec<&str> = text.lines().collect();
    let mut model = String::new();
    let mut in_model = false;
    let (mut start1, mut start2, mut certified, mut certified_sd) = (vec![], vec![], vec![], vec![]);
    let mut certified_rss = None;
    let mut residual_sd = None;
    let mut dof = None;
    let mut observations = None;
    let mut data_start = None;
    for (i, line) in lines.iter().enumerate() {
        let t = line.trim();
        if t.starts_with("Model:") {
            in_model = true;
        } else if t.to_ascii_lowercase().starts_with("starting values") {
            in_model = false;
        }
        if in_model {
            model.push_str(t);
            model.push('\n');
        }
        // Parameter lines: "b1 = start1 start2 certified sd".
        if let Some((lhs, rhs)) = t.split_once('=') {
            let lhs = lhs.trim();
            if lhs.len() >= 2 && lhs.starts_with('b') && lhs[1..].chars().all(|c| c.is_ascii_digit()) && !in_model {
                let idx: usize = lhs[1..].parse().unwrap();
                assert_eq!(idx, start1.len() + 1, "{name}: parameters out of order at line {}", i + 1);
                let v: Vec<f64> = rhs.split_whitespace().map(|s| number(s, "parameter value", name)).collect();
                assert_eq!(v.len(), 4, "{name}: line {}: expected 4 numbers: {t}", i + 1);
                start1.push(v[0]);
                start2.push(v[1]);
                certified.push(v[2]);
                certified_sd.push(v[3]);
            }
        }
        if t.starts_with("Residual Sum of Squares:") {
            certified_rss = Some(last_number(t, name));
        }
        if t.starts_with("Residual Standard Deviation:") {
            residual_sd = Some(last_number(t, name));
        }
        if t.starts_with("Degrees of Freedom:") {
            dof = Some(last_number(t, name) as usize);
        }
        if t.starts_with("Number of Observations:") {
            observations = Some(last_number(t, name) as usize);
        }
        // The data header is "Data:   y   x" (the other "Data:" line describes the variables).
        if let Some(rest) = t.strip_prefix("Data:") {
            if rest.split_whitespace().next() == Some("y") {
                data_start = Some(i + 1);
            }
        }
    }
    let data_start = data_start.unwrap_or_else(|| panic!("{name}: no data header"));
    let log_response = model.contains("log[y]");
    let (mut y, mut x) = (vec![], vec![]);
    for line in &lines[data_start..] {
        let v: Vec<f64> = line.split_whitespace().map(|s| number(s, "datum", name)).collect();
        if v.is_empty() {
            continue;
        }
        assert!(v.len() >= 2, "{name}: data line {line:?}");
        y.push(if log_response { v[0].ln() } else { v[0] });
        x.push(v[1..].to_vec());
    }
    let observations = observations.unwrap_or_else(|| panic!("{name}: no number of observations"));
    let dof = dof.unwrap_or_else(|| panic!("{name}: no degrees of freedom"));
    assert_eq!(y.len(), observations, "{name}: observation count");
    assert!(!start1.is_empty(), "{name}: no parameters");
    Dataset {
        name: name.to_string(),
        model,
        start1,
        start2,
        certified,
        certified_sd,
        certified_rss: certified_rss.unwrap_or_else(|| panic!("{name}: no certified RSS")),
        certified_residual_sd: residual_sd.unwrap_or_else(|| panic!("{name}: no residual sd")),
        stated_degrees_of_freedom: dof,
        y,
        x,
    }
}

fn load(name: &str) -> Dataset {
    let path = data_dir().join(format!("{name}.dat"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    parse_dataset(name, &text)
}

// ---------------------------------------------------------------------------------------
// The 27 models, each returning f(b; x) and writing df/db into `g`.

type ModelFn = fn(b: &[f64], x: &[f64], g: &mut [f64]) -> f64;

/// exp-saturation: b1 (1 - exp(-b2 x)) (Misra1a, BoxBOD).
fn exp_saturation(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[1] * x).exp();
    g[0] = 1.0 - e;
    g[1] = b[0] * x * e;
    b[0] * (1.0 - e)
}

/// exp(-b1 x) / (b2 + b3 x) (Chwirut1, Chwirut2).
fn chwirut(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[0] * x).exp();
    let d = b[1] + b[2] * x;
    let f = e / d;
    g[0] = -x * f;
    g[1] = -f / d;
    g[2] = -x * f / d;
    f
}

/// b1 x^b2 (DanWood).
fn danwood(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let p = x.powf(b[1]);
    g[0] = p;
    g[1] = b[0] * p * x.ln();
    b[0] * p
}

/// b1 (1 - (1 + b2 x / 2)^-2) (Misra1b).
fn misra1b(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + 0.5 * b[1] * x;
    g[0] = 1.0 - u.powi(-2);
    g[1] = b[0] * x * u.powi(-3);
    b[0] * g[0]
}

/// b1 (1 - (1 + 2 b2 x)^-1/2) (Misra1c).
fn misra1c(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + 2.0 * b[1] * x;
    let s = u.sqrt();
    g[0] = 1.0 - 1.0 / s;
    g[1] = b[0] * x / (u * s);
    b[0] * g[0]
}

/// b1 b2 x / (1 + b2 x) (Misra1d).
fn misra1d(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = 1.0 + b[1] * x;
    g[0] = b[1] * x / u;
    g[1] = b[0] * x / (u * u);
    b[0] * g[0]
}

/// Rational function: numerator of degree `p - 1` (coefficients b[..p]), denominator
/// 1 + sum b[p + k] x^(k + 1).
fn rational(b: &[f64], x: f64, p: usize, g: &mut [f64]) -> f64 {
    let mut num = 0.0;
    let mut xp = 1.0;
    for k in 0..p {
        num += b[k] * xp;
        g[k] = xp;
        xp *= x;
    }
    let mut den = 1.0;
    let mut xq = x;
    for k in p..b.len() {
        den += b[k] * xq;
        g[k] = xq;
        xq *= x;
    }
    let f = num / den;
    for gk in &mut g[..p] {
        *gk /= den;
    }
    for gk in &mut g[p..b.len()] {
        *gk *= -f / den;
    }
    f
}

/// (b1 + b2 x + b3 x^2) / (1 + b4 x + b5 x^2) (Kirby2).
fn kirby2(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    rational(b, x[0], 3, g)
}

/// (b1 + b2 x + b3 x^2 + b4 x^3) / (1 + b5 x + b6 x^2 + b7 x^3) (Hahn1, Thurber).
fn cubic_cubic(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    rational(b, x[0], 4, g)
}

/// log(y) = b1 - b2 x1 exp(-b3 x2) (Nelson).
fn nelson(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let (x1, x2) = (x[0], x[1]);
    let e = (-b[2] * x2).exp();
    g[0] = 1.0;
    g[1] = -x1 * e;
    g[2] = b[1] * x1 * x2 * e;
    b[0] - b[1] * x1 * e
}

/// b1 + b2 exp(-x b4) + b3 exp(-x b5) (MGH17).
fn mgh17(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e4 = (-x * b[3]).exp();
    let e5 = (-x * b[4]).exp();
    g[0] = 1.0;
    g[1] = e4;
    g[2] = e5;
    g[3] = -b[1] * x * e4;
    g[4] = -b[2] * x * e5;
    b[0] + b[1] * e4 + b[2] * e5
}

/// Sum of three exponentials b1 exp(-b2 x) + b3 exp(-b4 x) + b5 exp(-b6 x) (Lanczos1-3).
fn lanczos(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let mut f = 0.0;
    for k in 0..3 {
        let e = (-b[2 * k + 1] * x).exp();
        g[2 * k] = e;
        g[2 * k + 1] = -b[2 * k] * x * e;
        f += b[2 * k] * e;
    }
    f
}

/// b1 exp(-b2 x) + b3 exp(-(x - b4)^2 / b5^2) + b6 exp(-(x - b7)^2 / b8^2) (Gauss1-3).
fn gauss(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (-b[1] * x).exp();
    g[0] = e;
    g[1] = -b[0] * x * e;
    let mut f = b[0] * e;
    for k in [2, 5] {
        let (a, c, w) = (b[k], b[k + 1], b[k + 2]);
        let d = x - c;
        let q = (-(d * d) / (w * w)).exp();
        g[k] = q;
        g[k + 1] = a * q * 2.0 * d / (w * w);
        g[k + 2] = a * q * 2.0 * d * d / (w * w * w);
        f += a * q;
    }
    f
}

/// b1 - b2 x - arctan(b3 / (x - b4)) / pi (Roszman1).
fn roszman1(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let w = x - b[3];
    let s = w * w + b[2] * b[2];
    g[0] = 1.0;
    g[1] = -x;
    g[2] = -w / (PI * s);
    g[3] = -b[2] / (PI * s);
    b[0] - b[1] * x - (b[2] / w).atan() / PI
}

/// ENSO: annual cycle plus two cycles of free periods b4 and b7.
fn enso(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let t0 = 2.0 * PI * x / 12.0;
    g[0] = 1.0;
    g[1] = t0.cos();
    g[2] = t0.sin();
    let mut f = b[0] + b[1] * g[1] + b[2] * g[2];
    for k in [3, 6] {
        let period = b[k];
        let t = 2.0 * PI * x / period;
        let (s, c) = t.sin_cos();
        let (bc, bs) = (b[k + 1], b[k + 2]);
        // dt/dperiod = -t / period.
        g[k] = (-bc * s + bs * c) * (-t / period);
        g[k + 1] = c;
        g[k + 2] = s;
        f += bc * c + bs * s;
    }
    f
}

/// b1 (x^2 + x b2) / (x^2 + x b3 + b4) (MGH09).
fn mgh09(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let num = x * x + x * b[1];
    let den = x * x + x * b[2] + b[3];
    let f = b[0] * num / den;
    g[0] = num / den;
    g[1] = b[0] * x / den;
    g[2] = -f * x / den;
    g[3] = -f / den;
    f
}

/// b1 exp(b2 / (x + b3)) (MGH10).
fn mgh10(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = x + b[2];
    let e = (b[1] / u).exp();
    let f = b[0] * e;
    g[0] = e;
    g[1] = f / u;
    g[2] = -f * b[1] / (u * u);
    f
}

/// b1 / (1 + exp(b2 - b3 x)) (Rat42).
fn rat42(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (b[1] - b[2] * x).exp();
    let u = 1.0 + e;
    let f = b[0] / u;
    g[0] = 1.0 / u;
    g[1] = -f * e / u;
    g[2] = f * e * x / u;
    f
}

/// b1 / (1 + exp(b2 - b3 x))^(1 / b4) (Rat43).
fn rat43(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let e = (b[1] - b[2] * x).exp();
    let u = 1.0 + e;
    let p = u.powf(-1.0 / b[3]);
    let f = b[0] * p;
    g[0] = p;
    g[1] = -f * e / (b[3] * u);
    g[2] = f * e * x / (b[3] * u);
    g[3] = f * u.ln() / (b[3] * b[3]);
    f
}

/// (b1 / b2) exp(-((x - b3) / b2)^2 / 2) (Eckerle4).
fn eckerle4(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let z = (x - b[2]) / b[1];
    let q = (-0.5 * z * z).exp();
    let f = b[0] / b[1] * q;
    g[0] = q / b[1];
    g[1] = f * (z * z - 1.0) / b[1];
    g[2] = f * z / b[1];
    f
}

/// b1 (b2 + x)^(-1 / b3) (Bennett5).
fn bennett5(b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let x = x[0];
    let u = b[1] + x;
    let p = u.powf(-1.0 / b[2]);
    let f = b[0] * p;
    g[0] = p;
    g[1] = -f / (b[2] * u);
    g[2] = f * u.ln() / (b[2] * b[2]);
    f
}

/// Name, the model statement as in the file with whitespace removed (checked, so that the
/// function below is the one the file states), number of parameters, model function.
const PROBLEMS: &[(&str, &str, usize, ModelFn)] = &[
    ("Misra1a", "y=b1*(1-exp[-b2*x])", 2, exp_saturation),
    ("Chwirut2", "y=exp(-b1*x)/(b2+b3*x)", 3, chwirut),
    ("Chwirut1", "y=exp[-b1*x]/(b2+b3*x)", 3, chwirut),
    ("Lanczos3", "y=b1*exp(-b2*x)+b3*exp(-b4*x)+b5*exp(-b6*x)", 6, lanczos),
    ("Gauss1", GAUSS, 8, gauss),
    ("Gauss2", GAUSS, 8, gauss),
    ("DanWood", "y=b1*x**b2", 2, danwood),
    ("Misra1b", "y=b1*(1-(1+b2*x/2)**(-2))", 2, misra1b),
    ("Kirby2", "y=(b1+b2*x+b3*x**2)/(1+b4*x+b5*x**2)", 5, kirby2),
    ("Hahn1", CUBIC_CUBIC, 7, cubic_cubic),
    ("Nelson", "log[y]=b1-b2*x1*exp[-b3*x2]", 3, nelson),
    ("MGH17", "y=b1+b2*exp[-x*b4]+b3*exp[-x*b5]", 5, mgh17),
    ("Lanczos1", "y=b1*exp(-b2*x)+b3*exp(-b4*x)+b5*exp(-b6*x)", 6, lanczos),
    ("Lanczos2", "y=b1*exp(-b2*x)+b3*exp(-b4*x)+b5*exp(-b6*x)", 6, lanczos),
    ("Gauss3", GAUSS, 8, gauss),
    ("Misra1c", "y=b1*(1-(1+2*b2*x)**(-.5))", 2, misra1c),
    ("Misra1d", "y=b1*b2*x*((1+b2*x)**(-1))", 2, misra1d),
    ("Roszman1", "y=b1-b2*x-arctan[b3/(x-b4)]/pi", 4, roszman1),
    ("ENSO", ENSO, 9, enso),
    ("MGH09", "y=b1*(x**2+x*b2)/(x**2+x*b3+b4)", 4, mgh09),
    ("Thurber", CUBIC_CUBIC, 7, cubic_cubic),
    ("BoxBOD", "y=b1*(1-exp[-b2*x])", 2, exp_saturation),
    ("Rat42", "y=b1/(1+exp[b2-b3*x])", 3, rat42),
    ("MGH10", "y=b1*exp[b2/(x+b3)]", 3, mgh10),
    ("Eckerle4", "y=(b1/b2)*exp[-0.5*((x-b3)/b2)**2]", 3, eckerle4),
    ("Rat43", "y=b1/((1+exp[b2-b3*x])**(1/b4))", 4, rat43),
    ("Bennett5", "y=b1*(b2+x)**(-1/b3)", 3, bennett5),
];

const GAUSS: &str = "y=b1*exp(-b2*x)+b3*exp(-(x-b4)**2/b5**2)+b6*exp(-(x-b7)**2/b8**2)";
const CUBIC_CUBIC: &str = "y=(b1+b2*x+b3*x**2+b4*x**3)/(1+b5*x+b6*x**2+b7*x**3)";
const ENSO: &str = "y=b1+b2*cos(2*pi*x/12)+b3*sin(2*pi*x/12)+b5*cos(2*pi*x/b4)+b6*sin(2*pi*x/b4)\
                    +b8*cos(2*pi*x/b7)+b9*sin(2*pi*x/b7)";

/// Loads a dataset and checks it against its entry of [`PROBLEMS`].
fn load_checked(name: &str, statement: &str, n: usize) -> Dataset {
    let d = load(name);
    let compact: String = d.model.chars().filter(|c| !c.is_whitespace()).collect();
    assert!(
        compact.contains(statement),
        "{name}: model statement {statement:?} not found in {:?}",
        d.model
    );
    assert_eq!(d.start1.len(), n, "{name}: number of parameters");
    d
}

/// A dataset as a least-squares problem, r_i = f(b; x_i) - y_i.
struct Nist<'a> {
    data: &'a Dataset,
    model: ModelFn,
}

impl LeastSquares for Nist<'_> {
    fn num_residuals(&self) -> usize {
        self.data.y.len()
    }
    fn num_params(&self) -> usize {
        self.data.start1.len()
    }
    fn residuals(&self, b: &DVector<f64>, r: &mut DVector<f64>) -> bool {
        let mut g = vec![0.0; b.len()];
        for (i, (xi, yi)) in self.data.x.iter().zip(&self.data.y).enumerate() {
            r[i] = (self.model)(b.as_slice(), xi, &mut g) - yi;
            if !r[i].is_finite() {
                return false;
            }
        }
        true
    }
    fn jacobian(&self, b: &DVector<f64>, j: &mut DMatrix<f64>) {
        let mut g = vec![0.0; b.len()];
        for (i, xi) in self.data.x.iter().enumerate() {
            (self.model)(b.as_slice(), xi, &mut g);
            for (k, gk) in g.iter().enumerate() {
                j[(i, k)] = *gk;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Checks.

/// Log relative error (number of correct significant digits), capped at 11, the number of
/// digits NIST certifies.
fn lre(est: f64, cert: f64) -> f64 {
    if !est.is_finite() {
        return 0.0;
    }
    let err = (est - cert).abs();
    if err == 0.0 {
        return 11.0;
    }
    let rel = if cert == 0.0 { err } else { err / cert.abs() };
    (-rel.log10()).clamp(0.0, 11.0)
}

/// Standard deviations sqrt(RSS / dof [(J^T J)^-1]_jj), with (J^T J)^-1 = R^-1 R^-T from
/// the QR factor of J (never the normal equations).
fn standard_deviations(problem: &Nist, b: &DVector<f64>, rss: f64) -> Vec<f64> {
    let (m, n) = (problem.num_residuals(), problem.num_params());
    let mut j = DMatrix::zeros(m, n);
    problem.jacobian(b, &mut j);
    let r = j.qr().r();
    let mut rinv = DMatrix::<f64>::identity(n, n);
    assert!(r.solve_upper_triangular_mut(&mut rinv), "{}: singular R", problem.data.name);
    let sigma2 = rss / (m - n) as f64;
    (0..n).map(|k| (sigma2 * rinv.row(k).norm_squared()).sqrt()).collect()
}

#[test]
fn all_datasets_parse() {
    for (name, statement, n, _) in PROBLEMS {
        let d = load_checked(name, statement, *n);
        assert_eq!(d.certified.len(), *n);
        assert_eq!(d.certified_sd.len(), *n);
        assert!(d.certified_rss > 0.0);
        // The certified residual standard deviation is sqrt(RSS / (m - n)) in every file.
        let dof = d.y.len() - n;
        let sd = (d.certified_rss / dof as f64).sqrt();
        assert!(
            lre(sd, d.certified_residual_sd) >= 9.0,
            "{name}: residual sd {sd} vs {}",
            d.certified_residual_sd
        );
        // The stated degrees of freedom are m - n, except for a misprint in Rat43's file.
        if *name == "Rat43" {
            assert_eq!((d.stated_degrees_of_freedom, dof), (9, 11));
        } else {
            assert_eq!(d.stated_degrees_of_freedom, dof, "{name}: degrees of freedom");
        }
        assert!(d.y.iter().chain(d.x.iter().flatten()).all(|v| v.is_finite()), "{name}");
    }
    // Every data file is covered.
    let mut files: Vec<String> = std::fs::read_dir(data_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter_map(|f| f.strip_suffix(".dat").map(str::to_string))
        .collect();
    files.sort();
    let mut names: Vec<String> = PROBLEMS.iter().map(|p| p.0.to_string()).collect();
    names.sort();
    assert_eq!(files, names);
    // Spot checks of the parser.
    let misra = load("Misra1a");
    assert_eq!(misra.start1, vec![500.0, 0.0001]);
    assert_eq!(misra.start2, vec![250.0, 0.0005]);
    assert_eq!(misra.certified, vec![2.3894212918e2, 5.5015643181e-4]);
    assert_eq!(misra.certified_sd, vec![2.7070075241e0, 7.2668688436e-6]);
    assert_eq!(misra.certified_rss, 1.2455138894e-1);
    assert_eq!(misra.stated_degrees_of_freedom, 12);
    assert_eq!((misra.y[0], misra.x[0][0]), (10.07, 77.6));
    assert_eq!((misra.y[13], misra.x[13][0]), (81.78, 760.0));
    let nelson = load("Nelson");
    assert_eq!(nelson.x[0], vec![1.0, 180.0]);
    assert_eq!(nelson.y[0], 15.0f64.ln(), "Nelson's response is log(y)");
}

#[test]
fn analytic_derivatives_match_finite_differences() {
    let mut worst: f64 = 0.0;
    for (name, statement, n, model) in PROBLEMS {
        let d = load_checked(name, statement, *n);
        for (label, b0) in [("start 1", &d.start1), ("start 2", &d.start2), ("certified", &d.certified)] {
            let mut g = vec![0.0; *n];
            let mut scratch = vec![0.0; *n];
            // Columns of the analytic and finite-difference Jacobians, and the size of f.
            let mut an = vec![vec![0.0; d.y.len()]; *n];
            let mut fd = vec![vec![0.0; d.y.len()]; *n];
            let mut noise = vec![0.0; *n];
            for (i, xi) in d.x.iter().enumerate() {
                let f0 = model(b0, xi, &mut g);
                for k in 0..*n {
                    an[k][i] = g[k];
                    // Fourth-order central difference, relative step.
                    let h = 1e-4 * if b0[k] != 0.0 { b0[k].abs() } else { 1.0 };
                    let mut at = |s: f64| {
                        let mut b = b0.clone();
                        b[k] += s * h;
                        model(&b, xi, &mut scratch)
                    };
                    fd[k][i] = (at(-2.0) - 8.0 * at(-1.0) + 8.0 * at(1.0) - at(2.0)) / (12.0 * h);
                    // Rounding noise of the difference quotient.
                    noise[k] = f64::max(noise[k], 100.0 * f64::EPSILON * f0.abs().max(1e-300) / h);
                }
            }
            for k in 0..*n {
                let scale = an[k].iter().fold(0.0f64, |a, v| a.max(v.abs()));
                let err = an[k].iter().zip(&fd[k]).fold(0.0f64, |a, (p, q)| a.max((p - q).abs()));
                let allowed = 1e-7 * scale + noise[k];
                worst = worst.max(err / allowed);
                assert!(
                    err <= allowed,
                    "{name} {label}: d f / d b{}: max |analytic - finite difference| = {err:e}, \
                     allowed {allowed:e} (column scale {scale:e})",
                    k + 1
                );
            }
        }
    }
    eprintln!("derivative check: worst error / allowance = {worst:.2e}");
}

/// Outcome of one problem from one start.
struct Case {
    name: &'static str,
    start: usize,
    iterations: usize,
    termination: Termination,
    converged: bool,
    lre_params: f64,
    lre_rss: f64,
    lre_sd: f64,
    rss: f64,
}

#[test]
fn nist_strd_certified_values() {
    // A larger iteration limit than the default: several far starts need a few hundred.
    let opts = LmOptions {
        max_iterations: 1000,
        ..LmOptions::default()
    };
    let mut cases = Vec::new();
    let mut failures = Vec::new();
    for (name, statement, n, model) in PROBLEMS {
        let d = load_checked(name, statement, *n);
        let problem = Nist { data: &d, model: *model };
        for (start, b0) in [(1, &d.start1), (2, &d.start2)] {
            let rep = levenberg_marquardt(&problem, &DVector::from_column_slice(b0), &opts);
            let lre_params = rep
                .x
                .iter()
                .zip(&d.certified)
                .map(|(e, c)| lre(*e, *c))
                .fold(f64::INFINITY, f64::min);
            let lre_rss = lre(rep.cost, d.certified_rss);
            let lre_sd = if rep.x.iter().all(|v| v.is_finite()) {
                let sd = standard_deviations(&problem, &rep.x, rep.cost);
                sd.iter()
                    .zip(&d.certified_sd)
                    .map(|(e, c)| lre(*e, *c))
                    .fold(f64::INFINITY, f64::min)
            } else {
                0.0
            };
            let case = Case {
                name,
                start,
                iterations: rep.iterations,
                termination: rep.termination,
                converged: rep.converged(),
                lre_params,
                lre_rss,
                lre_sd,
                rss: rep.cost,
            };
            let correct = |c: &Case| {
                if c.name == "Lanczos1" {
                    c.lre_params >= 6.0 && c.rss < 1e-20
                } else {
                    c.lre_params >= 6.0 && c.lre_rss >= 9.0 && c.lre_sd >= 4.0
                }
            };
            let ok = if *name == "BoxBOD" && start == 1 {
                // May fail, but must not claim convergence at a wrong answer.
                !case.converged || correct(&case)
            } else {
                case.converged && correct(&case)
            };
            if !ok {
                failures.push(format!(
                    "{name} start {start}: {:?} after {} iterations, x = {:?}, RSS = {:e}, LRE params {:.1}, \
                     RSS {:.1}, sd {:.1}",
                    rep.termination,
                    rep.iterations,
                    rep.x.as_slice(),
                    rep.cost,
                    lre_params,
                    lre_rss,
                    lre_sd
                ));
            }
            cases.push((case, ok));
        }
    }
    eprintln!();
    eprintln!(
        "{:<9} {:>5} {:>5}  {:<18} {:>10} {:>7} {:>6}  result",
        "problem", "start", "iter", "termination", "LRE param", "LRE RSS", "LRE sd"
    );
    for (c, ok) in &cases {
        let note = if c.name == "Lanczos1" {
            format!("  (RSS {:.1e}; certified RSS below rounding: RSS and sd not checked)", c.rss)
        } else if c.name == "BoxBOD" && c.start == 1 && !c.converged {
            "  (allowed failure: not converged, reported)".to_string()
        } else if c.name == "BoxBOD" && c.start == 1 {
            "  (allowed to fail; converged to the certified values)".to_string()
        } else {
            String::new()
        };
        eprintln!(
            "{:<9} {:>5} {:>5}  {:<18} {:>10.1} {:>7.1} {:>6.1}  {}{}",
            c.name,
            c.start,
            c.iterations,
            format!("{:?}", c.termination),
            c.lre_params,
            c.lre_rss,
            c.lre_sd,
            if *ok { "ok" } else { "FAIL" },
            note
        );
    }
    assert!(
        failures.is_empty(),
        "{} NIST case(s) failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
