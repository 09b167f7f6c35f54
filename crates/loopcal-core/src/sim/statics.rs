//! Simulated campaigns of the Jacobian measurement method (`wrench`, `twist`): at each
//! configuration the arm's endpoint is held through a 6-axis sensor (or moves freely for
//! twists) and the joints apply torques (or rates); the readings follow tau = J^T w + g and
//! [v; w] = J qd with J the true arm's Jacobian at the sensor origin in the sensor frame.
//! The measurement frame is the sensor frame at the first configuration (as the method
//! derives it): the truth's base is expressed there, and the validation data are tool
//! points (the sensor origin) in that frame.

use compact_str::ToCompactString;
use nalgebra::{DMatrix, DVector, Vector6};
use rand::{Rng, RngCore};

use super::{random_q, unit, SimOptions, Simulated};
use crate::calibrate::Spec;
use crate::campaign::{PoseRecord, Reading};
use crate::model::{Frame6, FrameDerivatives, JointType, Kinematics};
use crate::params::Layout;

/// Rows per independent direction and sign at each configuration: ± applications.
pub const SIGNS: usize = 2;

/// A noise key of the setup (0 when absent).
fn sigma(spec: &Spec, key: &str) -> f64 {
    spec.instrument_sigmas.iter().find(|(k, _)| k == key).map_or(0.0, |(_, v)| *v)
}

/// J at the sensor origin in the sensor frame (rows v, w) of `model` at `phi`, `q`, and
/// the sensor's frame.
pub fn sensor_jacobian(model: &dyn Kinematics, phi: &[f64], q: &[f64]) -> (DMatrix<f64>, nalgebra::Isometry3<f64>) {
    let ws = model.workspace(phi);
    let mut d = FrameDerivatives::for_model(model);
    ws.derivatives(q, 0, &mut d);
    let rt = d.frame.rotation.inverse();
    let n = q.len();
    let mut j = DMatrix::zeros(6, n);
    for k in 0..n {
        let (v, w) = (rt * d.dp_dq[k], rt * d.dw_dq[k]);
        for i in 0..3 {
            j[(i, k)] = v[i];
            j[(3 + i, k)] = w[i];
        }
    }
    (j, d.frame)
}

/// The campaign (module documentation): rows over `opts.configurations` (their joint
/// values) or over `opts.poses` / (2 min(n, 6)) random configurations (at least one),
/// 2 min(n, 6) rows each, and `opts.validation_poses` tool points.
pub fn campaign(spec: &Spec, opts: &SimOptions, layout: Layout, mut truth: Vec<f64>, rng: &mut dyn RngCore) -> Simulated {
    let (model, _) = spec.robot.build();
    let model = &*model;
    let n = spec.limits.len();
    let r = n.min(6);
    let twist = spec.blocks[0].kind.name() == "twist";
    let per = SIGNS * r;
    let configs = (opts.poses / per).max(1);
    let nrobot = model.num_params();
    // The given configurations, or random ones away from the limits; then the sensor frame
    // at the first one.
    let qs: Vec<Vec<f64>> = match &opts.configurations {
        Some(list) if !list.is_empty() => list.iter().map(|(_, q)| q.clone()).collect(),
        _ => (0..configs)
            .map(|_| {
                spec.limits
                    .iter()
                    .map(|&(lo, hi)| {
                        let m = 0.5 * (lo + hi);
                        m + 0.6 * (rng.random_range(lo..hi) - m)
                    })
                    .collect()
            })
            .collect(),
    };
    // Express the truth's base in the sensor frame at the first configuration.
    let s1 = model.tool_frame(&truth[..nrobot], &qs[0], 0);
    let base_names = ["base.x", "base.y", "base.z", "base.roll", "base.pitch", "base.yaw"];
    let base_index: Vec<Option<usize>> = base_names.iter().map(|b| layout.index_of(b)).collect();
    if base_index.iter().all(|i| i.is_some()) {
        let old = Frame6 {
            xyz: [
                truth[base_index[0].unwrap_or(0)],
                truth[base_index[1].unwrap_or(0)],
                truth[base_index[2].unwrap_or(0)],
            ],
            rpy: [
                truth[base_index[3].unwrap_or(0)],
                truth[base_index[4].unwrap_or(0)],
                truth[base_index[5].unwrap_or(0)],
            ],
        };
        let new = Frame6::from_isometry(&(s1.inverse() * old.isometry()));
        for (k, v) in base_index.iter().zip(new.xyz.iter().chain(new.rpy.iter())) {
            if let Some(k) = k {
                truth[*k] = *v;
            }
        }
    }
    let phi = &truth[..nrobot];
    let (st, sf, sm) = (sigma(spec, "sigma_torque"), sigma(spec, "sigma_force"), sigma(spec, "sigma_moment"));
    let (sv, sw) = (sigma(spec, "sigma_velocity"), sigma(spec, "sigma_angular_velocity"));
    let types = spec.robot.joint_types();
    let srate: Vec<f64> = types
        .iter()
        .map(|t| match t {
            JointType::Revolute => sigma(spec, "sigma_rate"),
            JointType::Prismatic => sigma(spec, "sigma_rate_prismatic"),
        })
        .collect();
    let noisy = !opts.noise_free;
    let load = &opts.statics;
    // The wrist sensor's coupling, S E S^-1 (one per campaign).
    let scale = Vector6::from_fn(|i, _| if i < 3 { load.full_scale.0 } else { load.full_scale.1 });
    let coupling = if load.coupling > 0.0 {
        nalgebra::Matrix6::from_fn(|i, k| load.coupling * unit(rng) * scale[i] / scale[k])
    } else {
        nalgebra::Matrix6::zeros()
    };
    let mut calibration = Vec::new();
    for (c, q) in qs.iter().enumerate() {
        let (j, _) = sensor_jacobian(model, phi, q);
        let jt = j.transpose();
        let pinv = jt.clone().pseudo_inverse(1e-12).unwrap_or_else(|_| DMatrix::zeros(6, n));
        let gravity = DVector::from_fn(n, |_, _| 5.0 * unit(rng));
        let q_read: Vec<f64> = q
            .iter()
            .zip(&spec.joint_sigma)
            .map(|(v, s)| v + if noisy { s * unit(rng) } else { 0.0 })
            .collect();
        for row in 0..per {
            let sign = if row % 2 == 0 { 1.0 } else { -1.0 };
            let dir = row / 2;
            let (six, per_joint) = if twist {
                let mut qd = DVector::zeros(n);
                qd[dir % n] = sign * (0.2 + 0.1 * (row / (2 * n)) as f64);
                for k in 0..n {
                    qd[k] += 0.05 * unit(rng);
                }
                let t = &j * &qd;
                let t = Vector6::from_fn(|i, _| t[i] + if noisy { (if i < 3 { sv } else { sw }) * unit(rng) } else { 0.0 });
                let qd_read = DVector::from_fn(n, |k, _| qd[k] + if noisy { srate[k] * unit(rng) } else { 0.0 });
                (t, qd_read)
            } else {
                let w = if n <= 6 {
                    let mut tau = DVector::zeros(n);
                    tau[dir % n] = sign * load.torque;
                    Vector6::from_column_slice((&pinv * tau).as_slice())
                } else {
                    let mut w = Vector6::zeros();
                    w[dir % 6] = sign * if dir % 6 < 3 { load.force } else { load.moment };
                    w
                };
                let tau = &jt * DVector::from_column_slice(w.as_slice()) + &gravity;
                let tau = tau.map(|v| v + if noisy { st * unit(rng) } else { 0.0 });
                let read = if noisy { w + coupling * w } else { w };
                let w = Vector6::from_fn(|i, _| read[i] + if noisy { (if i < 3 { sf } else { sm }) * unit(rng) } else { 0.0 });
                (w, tau)
            };
            let mut values = vec![c as f64 + 1.0];
            values.extend(six.iter());
            values.extend(per_joint.iter());
            let line = calibration.len() + 2;
            calibration.push(PoseRecord::new(
                (line - 1).to_compact_string(),
                line as u32,
                q_read.as_slice(),
                Reading::new(values),
            ));
        }
    }
    // Validation: the sensor origin at random configurations, in the measurement frame.
    let sigma_p = spec.blocks.get(1).map_or(0.0, |b| b.noise.sigma);
    let validation = (0..opts.validation_poses)
        .map(|i| {
            let q = random_q(&spec.limits, rng);
            let p = model.tool_frame(phi, &q, 0).translation.vector;
            let p = p.map(|v| v + if opts.validation_noise { sigma_p * unit(rng) } else { 0.0 });
            PoseRecord {
                block: 1,
                ..PoseRecord::new((i + 1).to_compact_string(), (i + 2) as u32, q, Reading::new(vec![p.x, p.y, p.z]))
            }
        })
        .collect();
    let robot_only = Layout {
        params: layout.params[..nrobot].to_vec(),
    };
    let true_robot = spec.robot.with_values(&robot_only, &truth[..nrobot]);
    Simulated {
        layout,
        truth,
        true_robot,
        calibration,
        validation,
        planted_outliers: Vec::new(),
    }
}
