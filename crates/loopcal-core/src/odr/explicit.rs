//! Explicit orthogonal distance regression y = f(x + delta; beta) - eps by
//! Levenberg–Marquardt on the joint unknowns (beta, delta), each observation's
//! corrections eliminated from the damped normal equations (Boggs, Byrd & Schnabel 1987).
//!
//! With eps_i, J_beta,i = df/dbeta and J_x,i = df/dx (free inputs only) at x_i + delta_i,
//! the damped Gauss–Newton step (s_beta, s_i) solves
//!
//! ```text
//! [ A + l D_b^2   B_1  ...  B_n ] [ s_beta ]     [ g_beta ]
//! [ B_1^T   C_1 + l D_1^2       ] [ s_1    ] = - [ g_1    ]
//! [ ...                  ...    ] [ ...    ]     [ ...    ]
//! A = sum J_beta^T W_eps J_beta,  B_i = J_beta,i^T W_eps,i J_x,i,
//! C_i = J_x,i^T W_eps,i J_x,i + W_delta,i,  g_beta = sum J_beta^T W_eps eps,
//! g_i = J_x,i^T W_eps,i eps_i + W_delta,i delta_i;
//! ```
//!
//! the block-diagonal C part is eliminated observation by observation (one m x m Cholesky
//! each): (A + l D_b^2 - sum B_i C~_i^-1 B_i^T) s_beta = -g_beta + sum B_i C~_i^-1 g_i,
//! then s_i = -C~_i^-1 (g_i + B_i^T s_beta). D is the running maximum of the square roots
//! of the normal matrix's diagonal (Marquardt's scaling, invariant to the units of beta and
//! x). The damping l follows the gain ratio rho (Nielsen's rule: l max(1/3, 1 - (2 rho -
//! 1)^3) on success, doubling growth on failure). Near the minimum the change of S reaches
//! rounding level before the step does; a step whose predicted reduction is below 1e-12 S
//! is then accepted when S does not grow by more than 1e-12 (relative), so that the
//! iteration ends on the step test (|D s| <= xtol (|D z| + xtol)) rather than stalling.

use nalgebra::{DMatrix, DVector};

use super::model::jacobians;
use super::{degrees_of_freedom, invert_information, unsolvable, Observations, OdrFit, OdrModel, OdrOptions, Termination};
use crate::error::Result;

/// The linearisation of one observation at the current iterate.
struct Linear {
    jb: DMatrix<f64>,
    /// df/dx on the free inputs (q x k).
    jx: DMatrix<f64>,
}

/// The damped normal equations' blocks.
struct Normal {
    a: DMatrix<f64>,
    gb: DVector<f64>,
    b: Vec<DMatrix<f64>>,
    c: Vec<DMatrix<f64>>,
    gd: Vec<DVector<f64>>,
}

struct State<'a, M: ?Sized> {
    model: &'a M,
    obs: &'a Observations,
    free: Vec<Vec<usize>>,
    /// W_delta restricted to the free inputs.
    wd: Vec<DMatrix<f64>>,
}

impl<M: OdrModel + ?Sized> State<'_, M> {
    fn point(&self, i: usize, d: &DVector<f64>) -> Vec<f64> {
        let mut x: Vec<f64> = self.obs.x.row(i).iter().cloned().collect();
        for (k, &j) in self.free[i].iter().enumerate() {
            x[j] += d[k];
        }
        x
    }

    /// Response errors and S at (beta, delta); None where the model is undefined.
    fn evaluate(&self, beta: &DVector<f64>, delta: &[DVector<f64>]) -> Option<(Vec<DVector<f64>>, f64, f64)> {
        let y = self.obs.y.as_ref().expect("explicit observations");
        let q = y.ncols();
        let mut eps = Vec::with_capacity(delta.len());
        let (mut se, mut sd) = (0.0, 0.0);
        let mut out = vec![0.0; q];
        for (i, d) in delta.iter().enumerate() {
            if !self.model.value(beta.as_slice(), &self.point(i, d), &mut out) {
                return None;
            }
            let e = DVector::from_iterator(q, (0..q).map(|k| out[k] - y[(i, k)]));
            if !e.iter().all(|v| v.is_finite()) {
                return None;
            }
            se += (e.transpose() * &self.obs.we[i] * &e)[0];
            sd += (d.transpose() * &self.wd[i] * d)[0];
            eps.push(e);
        }
        Some((eps, se, sd))
    }

    fn linearise(&self, beta: &DVector<f64>, delta: &[DVector<f64>]) -> Option<Vec<Linear>> {
        let (p, m, q) = (self.model.num_params(), self.model.input_dim(), self.model.output_dim());
        let mut jb = DMatrix::zeros(q, p);
        let mut jx = DMatrix::zeros(q, m);
        delta
            .iter()
            .enumerate()
            .map(|(i, d)| {
                jacobians(self.model, beta.as_slice(), &self.point(i, d), &mut jb, &mut jx).then(|| Linear {
                    jb: jb.clone(),
                    jx: jx.select_columns(&self.free[i]),
                })
            })
            .collect()
    }

    fn normal(&self, lin: &[Linear], eps: &[DVector<f64>], delta: &[DVector<f64>]) -> Normal {
        let p = self.model.num_params();
        let mut n = Normal {
            a: DMatrix::zeros(p, p),
            gb: DVector::zeros(p),
            b: Vec::with_capacity(lin.len()),
            c: Vec::with_capacity(lin.len()),
            gd: Vec::with_capacity(lin.len()),
        };
        for (i, l) in lin.iter().enumerate() {
            let we = &self.obs.we[i];
            let wjb = we * &l.jb;
            let wjx = we * &l.jx;
            n.a += l.jb.transpose() * &wjb;
            n.gb += wjb.transpose() * &eps[i];
            n.b.push(l.jb.transpose() * &wjx);
            n.c.push(l.jx.transpose() * &wjx + &self.wd[i]);
            n.gd.push(wjx.transpose() * &eps[i] + &self.wd[i] * &delta[i]);
        }
        n
    }
}

/// The damped step (s_beta, s_i) for damping `lambda` with scaling `d2_b`, `d2_d` (the
/// squares of D); None when a block is not positive definite.
fn damped_step(n: &Normal, d2_b: &DVector<f64>, d2_d: &[DVector<f64>], lambda: f64) -> Option<(DVector<f64>, Vec<DVector<f64>>)> {
    let mut s = n.a.clone();
    for j in 0..s.nrows() {
        s[(j, j)] += lambda * d2_b[j];
    }
    let mut rhs = -&n.gb;
    let mut parts = Vec::with_capacity(n.c.len());
    for (((c, b), gd), d2) in n.c.iter().zip(&n.b).zip(&n.gd).zip(d2_d) {
        let mut c = c.clone();
        for j in 0..c.nrows() {
            c[(j, j)] += lambda * d2[j];
        }
        let chol = c.cholesky()?;
        let x = chol.solve(&b.transpose());
        let y = chol.solve(gd);
        s -= b * &x;
        rhs += b * &y;
        parts.push((x, y));
    }
    let sb = s.cholesky()?.solve(&rhs);
    let sd: Vec<DVector<f64>> = parts.iter().map(|(x, y)| -(y + x * &sb)).collect();
    let finite = sb.iter().chain(sd.iter().flat_map(|v| v.iter())).all(|v| v.is_finite());
    finite.then_some((sb, sd))
}

/// S of the linearised model at the step.
fn linear_cost(
    st: &State<'_, impl OdrModel + ?Sized>,
    lin: &[Linear],
    eps: &[DVector<f64>],
    delta: &[DVector<f64>],
    sb: &DVector<f64>,
    sd: &[DVector<f64>],
) -> f64 {
    let mut s = 0.0;
    for (i, l) in lin.iter().enumerate() {
        let e = &eps[i] + &l.jb * sb + &l.jx * &sd[i];
        let d = &delta[i] + &sd[i];
        s += (e.transpose() * &st.obs.we[i] * &e)[0] + (d.transpose() * &st.wd[i] * &d)[0];
    }
    s
}

fn scaled_norm(b: &DVector<f64>, d: &[DVector<f64>], d2_b: &DVector<f64>, d2_d: &[DVector<f64>]) -> f64 {
    let mut s: f64 = b.iter().zip(d2_b.iter()).map(|(v, w)| v * v * w).sum();
    for (v, w) in d.iter().zip(d2_d) {
        s += v.iter().zip(w.iter()).map(|(a, b)| a * a * b).sum::<f64>();
    }
    s.sqrt()
}

/// The explicit fit (called by [`super::fit`] after its checks).
pub(crate) fn solve<M: OdrModel + ?Sized>(model: &M, obs: &Observations, beta0: &[f64], opts: &OdrOptions) -> Result<OdrFit> {
    let (p, m, q, n) = (model.num_params(), model.input_dim(), model.output_dim(), obs.len());
    let free: Vec<Vec<usize>> = (0..n).map(|i| obs.free(i)).collect();
    let wd = (0..n).map(|i| obs.wd[i].select_rows(&free[i]).select_columns(&free[i])).collect();
    let st = State { model, obs, free, wd };
    let weighted = (0..n).filter(|&i| obs.weighted(i)).count();
    let dof = degrees_of_freedom(weighted, p)?;

    let mut beta = DVector::from_column_slice(beta0);
    let mut delta: Vec<DVector<f64>> = (0..n)
        .map(|i| {
            DVector::from_iterator(
                st.free[i].len(),
                st.free[i].iter().map(|&j| opts.initial_delta.as_ref().map_or(0.0, |d| d[(i, j)])),
            )
        })
        .collect();
    let (mut eps, mut se, mut sdl) = st
        .evaluate(&beta, &delta)
        .ok_or_else(|| unsolvable("the model is undefined (or not finite) at the start values"))?;
    let mut d2_b: DVector<f64> = DVector::zeros(p);
    let mut d2_d: Vec<DVector<f64>> = st.free.iter().map(|f| DVector::zeros(f.len())).collect();
    let (mut lambda, mut nu) = (1e-3, 2.0);
    let mut iterations = 0;
    let mut previous_rounding_step = f64::INFINITY;
    let termination = 'outer: loop {
        let cost = se + sdl;
        if cost == 0.0 {
            break Termination::ZeroResidual;
        }
        if iterations >= opts.max_iterations {
            break Termination::MaxIterations;
        }
        iterations += 1;
        let Some(lin) = st.linearise(&beta, &delta) else {
            break Termination::NonFinite;
        };
        let nrm = st.normal(&lin, &eps, &delta);
        for j in 0..p {
            d2_b[j] = d2_b[j].max(nrm.a[(j, j)]);
        }
        for (d2, c) in d2_d.iter_mut().zip(&nrm.c) {
            for j in 0..d2.len() {
                d2[j] = d2[j].max(c[(j, j)]);
            }
        }
        let floor = |v: f64| if v > 0.0 { v } else { 1.0 };
        d2_b.apply(|v| *v = floor(*v));
        d2_d.iter_mut().for_each(|d| d.apply(|v| *v = floor(*v)));
        // gradient test: the cosine between the residual and each column of the Jacobian
        let mut cosine = 0.0f64;
        for j in 0..p {
            cosine = cosine.max(nrm.gb[j].abs() / (nrm.a[(j, j)] * cost).sqrt().max(f64::MIN_POSITIVE));
        }
        for i in 0..n {
            for j in 0..nrm.gd[i].len() {
                cosine = cosine.max(nrm.gd[i][j].abs() / (nrm.c[i][(j, j)] * cost).sqrt().max(f64::MIN_POSITIVE));
            }
        }
        if cosine <= opts.gtol {
            break Termination::Gradient;
        }
        loop {
            if lambda > 1e30 {
                break 'outer Termination::NoFurtherReduction;
            }
            let Some((sb, sd)) = damped_step(&nrm, &d2_b, &d2_d, lambda) else {
                lambda = (lambda * 10.0).max(1e-12);
                continue;
            };
            let tb = &beta + &sb;
            let td: Vec<DVector<f64>> = delta.iter().zip(&sd).map(|(d, s)| d + s).collect();
            let Some((teps, tse, tsd)) = st.evaluate(&tb, &td) else {
                lambda = (lambda * 10.0).max(1e-12);
                continue;
            };
            let new_cost = tse + tsd;
            let pred = cost - linear_cost(&st, &lin, &eps, &delta, &sb, &sd);
            let actual = cost - new_cost;
            let rounding = pred <= 1e-12 * cost;
            let accept = if rounding {
                new_cost <= cost * (1.0 + 1e-12)
            } else {
                actual > 1e-4 * pred
            };
            if !accept {
                lambda = (lambda * nu).max(1e-12);
                nu *= 2.0;
                continue;
            }
            let step = scaled_norm(&sb, &sd, &d2_b, &d2_d);
            let size = scaled_norm(&tb, &td, &d2_b, &d2_d);
            if rounding {
                lambda /= 3.0;
            } else {
                let rho = actual / pred;
                lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            }
            nu = 2.0;
            (beta, delta, eps, se, sdl) = (tb, td, teps, tse, tsd);
            if step <= opts.xtol * (size + opts.xtol) {
                break 'outer Termination::Step;
            }
            if rounding {
                // Gauss–Newton steps below what the cost can judge must keep shrinking
                if step >= 0.9 * previous_rounding_step {
                    break 'outer Termination::NoFurtherReduction;
                }
                previous_rounding_step = step;
            } else {
                previous_rounding_step = f64::INFINITY;
            }
            continue 'outer;
        }
    };

    // covariance of beta from the problem linearised at the solution, delta eliminated
    let lin = st
        .linearise(&beta, &delta)
        .ok_or_else(|| unsolvable("the model's derivatives are not finite at the solution"))?;
    let nrm = st.normal(&lin, &eps, &delta);
    let mut info = nrm.a.clone();
    for i in 0..n {
        let chol = nrm.c[i]
            .clone()
            .cholesky()
            .ok_or_else(|| unsolvable(format!("observation {i}: its corrections are not determined")))?;
        info -= &nrm.b[i] * chol.solve(&nrm.b[i].transpose());
    }
    let cov_beta = invert_information(&(0.5 * (&info + info.transpose())))?;
    let wss = se + sdl;
    let res_var = wss / dof as f64;
    let sd_beta = cov_beta.diagonal().map(|v| (v * res_var).sqrt());
    let mut full_delta = DMatrix::zeros(n, m);
    for i in 0..n {
        for (k, &j) in st.free[i].iter().enumerate() {
            full_delta[(i, j)] = delta[i][k];
        }
    }
    let eps_m = DMatrix::from_fn(n, q, |i, k| eps[i][k]);
    Ok(OdrFit {
        beta,
        sd_beta,
        cov_beta,
        delta: full_delta,
        eps: eps_m,
        wss,
        wss_delta: sdl,
        wss_eps: se,
        dof,
        res_var,
        iterations,
        termination,
    })
}
