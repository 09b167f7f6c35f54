//! The per-pose passes of a chain (`super::chain`) at fixed parameter values: forward kinematics and
//! the screw-form derivatives of `chain.rs`, on a running frame (R, t) kept as a rotation
//! matrix and a translation.
//!
//! Compiling the chain at phi leaves, per pose, only what depends on the readings. A step
//! about or along a coordinate axis of the frame before it touches two columns of R
//! (rotation) or adds one scaled column to t (translation), and that column *is* the step's
//! world axis w = R a; constant runs without parameters fold into one fixed transform.
//! For a 6-joint DH arm this is about a third of the work of composing unit quaternions
//! element by element (measured with `loopcal bench`, README "Performance").

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::element::{Element, Motion};
use super::FrameDerivatives;

/// How a step moves the running frame.
#[derive(Debug, Clone)]
enum Move {
    /// Rotation about local axis 0, 1 or 2.
    RotateAxis(usize),
    /// Rotation about a general unit axis.
    Rotate(Vector3<f64>),
    /// Translation along local axis 0, 1 or 2.
    TranslateAxis(usize),
    /// Translation along a general unit axis.
    Translate(Vector3<f64>),
    /// A constant transform: rotation matrix and translation.
    Fixed(Matrix3<f64>, Vector3<f64>),
}

/// One step of a compiled chain.
#[derive(Debug, Clone)]
struct Step {
    motion: Move,
    /// Amount without the reading: c_e + sum of its parameters.
    base: f64,
    /// (cos, sin) of `base`, for rotations without a reading.
    cos_sin: (f64, f64),
    /// The reading's joint and its factor 1 + phi_g.
    joint: Option<(usize, f64)>,
}

/// What a recorded step's derivatives add to: its parameters, its reading and gain.
#[derive(Debug, Clone)]
struct Record<'a> {
    rotation: bool,
    params: &'a [usize],
    /// The reading's joint, the factor 1 + phi_g and the gain parameter g.
    joint: Option<(usize, f64, Option<usize>)>,
}

/// One tool's chain compiled at fixed parameter values.
#[derive(Debug, Clone)]
pub struct CompiledChain<'a> {
    steps: Vec<Step>,
    /// The recorded steps, in order.
    records: Vec<Record<'a>>,
}

impl<'a> CompiledChain<'a> {
    /// Compiles a chain's `elements` (body, then tool) at parameter values `phi`.
    pub fn new(elements: impl Iterator<Item = &'a Element>, phi: &[f64]) -> Self {
        let mut steps: Vec<Step> = Vec::new();
        let mut records = Vec::new();
        for e in elements {
            let has_derivatives = !e.params.is_empty() || e.joint.is_some();
            if !has_derivatives || matches!(e.motion, Motion::Fixed(_)) {
                // Fold into the previous fixed step when there is one.
                let (m, v) = fixed_parts(&e.transform(e.fixed_amount(phi)));
                if let Some(Step {
                    motion: Move::Fixed(pm, pv),
                    ..
                }) = steps.last_mut()
                {
                    *pv += *pm * v;
                    *pm *= m;
                } else {
                    steps.push(Step {
                        motion: Move::Fixed(m, v),
                        base: 0.0,
                        cos_sin: (1.0, 0.0),
                        joint: None,
                    });
                }
                continue;
            }
            let base = e.fixed_amount(phi);
            let joint = e.reading_scale(phi);
            let motion = match &e.motion {
                Motion::Rotate(a) => axis_index(a).map_or(Move::Rotate(a.into_inner()), Move::RotateAxis),
                Motion::Translate(a) => axis_index(a).map_or(Move::Translate(a.into_inner()), Move::TranslateAxis),
                Motion::Fixed(_) => unreachable!("fixed elements are folded above"),
            };
            let (s, c) = base.sin_cos();
            steps.push(Step {
                motion,
                base,
                cos_sin: (c, s),
                joint,
            });
            records.push(Record {
                rotation: matches!(e.motion, Motion::Rotate(_)),
                params: &e.params,
                joint: joint.map(|(j, scale)| (j, scale, e.gain)),
            });
        }
        CompiledChain { steps, records }
    }

    /// The tool frame at readings `q`.
    pub fn frame(&self, q: &[f64]) -> Isometry3<f64> {
        let (mut r, mut t) = (Matrix3::identity(), Vector3::zeros());
        for s in &self.steps {
            s.apply(q, &mut r, &mut t);
        }
        isometry(&r, &t)
    }

    /// The tool frame and its derivatives in every parameter and reading at readings `q`
    /// (the screw form of `chain.rs`: rotation dp = w x (p - o), dω = w; translation dp = w).
    pub fn derivatives(&self, q: &[f64], out: &mut FrameDerivatives) {
        out.clear();
        let mut axes = std::mem::take(&mut out.scratch);
        axes.clear();
        let (mut r, mut t) = (Matrix3::identity(), Vector3::zeros());
        for s in &self.steps {
            // Every step but the folded constant ones has derivatives (a record).
            let w = match &s.motion {
                Move::RotateAxis(k) | Move::TranslateAxis(k) => Some(r.column(*k).into_owned()),
                Move::Rotate(a) | Move::Translate(a) => Some(r * a),
                Move::Fixed(..) => None,
            };
            if let Some(w) = w {
                axes.push((w, t));
            }
            s.apply(q, &mut r, &mut t);
        }
        out.frame = isometry(&r, &t);
        let p = t;
        for (rec, &(w, o)) in self.records.iter().zip(axes.iter()) {
            let (dp, dw) = if rec.rotation {
                (w.cross(&(p - o)), w)
            } else {
                (w, Vector3::zeros())
            };
            for &k in rec.params {
                out.dp_dphi[k] += dp;
                out.dw_dphi[k] += dw;
            }
            if let Some((j, scale, gain)) = rec.joint {
                out.dp_dq[j] += dp * scale;
                out.dw_dq[j] += dw * scale;
                if let Some(g) = gain {
                    out.dp_dphi[g] += dp * q[j];
                    out.dw_dphi[g] += dw * q[j];
                }
            }
        }
        out.scratch = axes;
    }
}

impl Step {
    /// Moves the running frame (r, t) by this step at readings `q`.
    #[inline(always)]
    fn apply(&self, q: &[f64], r: &mut Matrix3<f64>, t: &mut Vector3<f64>) {
        let amount = || self.joint.map_or(self.base, |(j, scale)| self.base + scale * q[j]);
        let cos_sin = || match self.joint {
            None => self.cos_sin,
            Some(_) => {
                let (s, c) = amount().sin_cos();
                (c, s)
            }
        };
        match &self.motion {
            Move::RotateAxis(k) => {
                let (c, s) = cos_sin();
                turn_columns(r, *k, c, s);
            }
            Move::Rotate(a) => {
                let (c, s) = cos_sin();
                *r *= rodrigues(a, c, s);
            }
            Move::TranslateAxis(k) => *t += r.column(*k) * amount(),
            Move::Translate(a) => *t += *r * (a * amount()),
            Move::Fixed(m, v) => {
                *t += *r * v;
                *r *= m;
            }
        }
    }
}

/// R Rot_k(c, s): the two columns of R other than k turn in their plane (12 flops instead
/// of a 3 x 3 product).
#[inline(always)]
fn turn_columns(r: &mut Matrix3<f64>, k: usize, c: f64, s: f64) {
    let (i, j) = match k {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let m = r.as_mut_slice();
    for row in 0..3 {
        let (a, b) = (m[3 * i + row], m[3 * j + row]);
        m[3 * i + row] = a * c + b * s;
        m[3 * j + row] = b * c - a * s;
    }
}

/// 0, 1 or 2 when `a` is exactly that coordinate axis.
fn axis_index(a: &Vector3<f64>) -> Option<usize> {
    (0..3).find(|&k| a[k] == 1.0 && a[(k + 1) % 3] == 0.0 && a[(k + 2) % 3] == 0.0)
}

/// The rotation matrix and translation of an isometry.
fn fixed_parts(t: &Isometry3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
    (t.rotation.to_rotation_matrix().into_inner(), t.translation.vector)
}

/// Rotation by the angle with cosine `c` and sine `s` about unit axis `a` (Rodrigues).
fn rodrigues(a: &Vector3<f64>, c: f64, s: f64) -> Matrix3<f64> {
    let k = a.cross_matrix();
    Matrix3::identity() * c + k * s + a * a.transpose() * (1.0 - c)
}

/// The isometry of a running frame.
fn isometry(r: &Matrix3<f64>, t: &Vector3<f64>) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Isometry3::from_parts(Translation3::from(*t), rotation)
}
