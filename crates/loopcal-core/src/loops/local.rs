//! One pose's loop-closure rows and their local derivatives: with respect to the tool
//! point p, the tool orientation (world-frame rotation ω), the block's own parameters θ
//! and the instrument reading's tangent coordinates x. Residuals here are raw (m or rad);
//! each row says which. [`super::Block`] applies the chain rule through the robot.

use nalgebra::{Matrix3, Vector3};

/// Most rows a pose of any kind may have.
pub const MAX_ROWS: usize = 6;
/// Most own parameters one pose's rows may depend on.
pub const MAX_OWN: usize = 6;
/// Most tangent coordinates of one reading.
pub const MAX_READING: usize = 6;

/// One pose's residual rows and their local derivatives.
#[derive(Debug, Clone, Default)]
pub struct Local {
    /// Number of rows.
    pub rows: usize,
    /// Raw residuals.
    pub r: [f64; MAX_ROWS],
    /// Whether each row is an angle (rad) rather than a length (m).
    pub angular: [bool; MAX_ROWS],
    /// d r_i / d p.
    pub dp: [Vector3<f64>; MAX_ROWS],
    /// d r_i / d ω (world-frame rotation of the tool).
    pub dw: [Vector3<f64>; MAX_ROWS],
    /// Indices (into the full parameter vector) of the block parameters this pose uses.
    pub theta: [usize; MAX_OWN],
    /// How many of `theta` are used.
    pub ntheta: usize,
    /// d r_i / d θ_j.
    pub dtheta: [[f64; MAX_OWN]; MAX_ROWS],
    /// d r_i / d x_j, x the reading's tangent coordinates (the kind's `reading_noise` order).
    pub dx: [[f64; MAX_READING]; MAX_ROWS],
    /// How many tangent coordinates the reading has.
    pub nx: usize,
    /// Length that converts this pose's angular rows to metres (tool length, or the
    /// instrument distance for a theodolite).
    pub lever: f64,
}

/// Components of `phi` at three indices as a vector.
pub fn v3(phi: &[f64], k: &[usize]) -> Vector3<f64> {
    Vector3::new(phi[k[0]], phi[k[1]], phi[k[2]])
}

impl Local {
    /// `rows` zero rows with angular rows converted to metres at `lever`.
    ///
    /// # Panics
    /// If `rows` exceeds [`MAX_ROWS`] (a loop kind's programming error).
    pub fn new(rows: usize, lever: f64) -> Self {
        assert!(
            rows <= MAX_ROWS,
            "a loop kind may give at most {MAX_ROWS} rows per pose, not {rows}"
        );
        Local {
            rows,
            lever,
            ..Default::default()
        }
    }
    /// Declares the own parameters (indices into phi) the rows depend on.
    pub fn set_theta(&mut self, idx: &[usize]) {
        self.ntheta = idx.len();
        self.theta[..idx.len()].copy_from_slice(idx);
    }
    /// Rows `row0..row0+3` of `p - target`. `own_target`: the target is θ 0..2 (d/dθ = -I);
    /// `read_target`: the target is the reading's tangent coordinates `x0..x0+3` (d/dx = -I).
    pub fn point_rows(&mut self, row0: usize, p: &Vector3<f64>, target: &Vector3<f64>, own_target: bool, read_target: Option<usize>) {
        for i in 0..3 {
            self.r[row0 + i] = p[i] - target[i];
            self.dp[row0 + i] = Vector3::ith(i, 1.0);
            if own_target {
                self.dtheta[row0 + i][i] = -1.0;
            }
            if let Some(x0) = read_target {
                self.dx[row0 + i][x0 + i] = -1.0;
            }
        }
    }
    /// The two perpendicular-offset rows e_i . (v - (v.û) û), v = p - c, of a line through
    /// c = θ 0..2 along u = θ 3..5 (û = u / |u|), with `basis` a fixed pair perpendicular to
    /// the start direction.
    pub fn line_rows(&mut self, row0: usize, p: &Vector3<f64>, c: &Vector3<f64>, u: &Vector3<f64>, basis: &[Vector3<f64>; 2]) {
        let nu = u.norm();
        let uh = u / nu;
        let proj = Matrix3::identity() - uh * uh.transpose();
        let v = p - c;
        let w = v - uh * v.dot(&uh);
        for (i, e) in basis.iter().enumerate() {
            let row = row0 + i;
            self.r[row] = e.dot(&w);
            let dp = proj * e;
            self.dp[row] = dp;
            let du = -(proj * (v * e.dot(&uh) + e * v.dot(&uh))) / nu;
            for j in 0..3 {
                self.dtheta[row][j] = -dp[j];
                self.dtheta[row][3 + j] = du[j];
            }
        }
    }
    /// Two angular rows e_i . (z - û) of the tool z axis against a direction (û from θ 3..5
    /// when `own_dir`).
    pub fn direction_rows(&mut self, row0: usize, z: &Vector3<f64>, target: &Vector3<f64>, basis: &[Vector3<f64>; 2], own_dir: bool) {
        let nu = target.norm();
        let uh = target / nu;
        let proj = Matrix3::identity() - uh * uh.transpose();
        for (i, e) in basis.iter().enumerate() {
            let row = row0 + i;
            self.r[row] = e.dot(&(z - uh));
            self.angular[row] = true;
            self.dw[row] = z.cross(e);
            if own_dir {
                let du = -(proj * e) / nu;
                for j in 0..3 {
                    self.dtheta[row][3 + j] = du[j];
                }
            }
        }
    }
    /// Norm of the rows in metres, angular rows at the lever.
    pub fn metres(&self) -> f64 {
        let sq: f64 = (0..self.rows)
            .map(|i| {
                if self.angular[i] {
                    (self.r[i] * self.lever).powi(2)
                } else {
                    self.r[i].powi(2)
                }
            })
            .sum();
        sq.sqrt()
    }
}
