//! DH and MDH tables of the Robotics Toolbox for Python 1.5.0 (`tests/data/tables/`):
//! loopcal's [`SerialArm`] chains against the toolbox's own forward kinematics, the CSV
//! tables against the JSON models, and every table through URDF and back.
//!
//! The toolbox's link transform (`DHLink.A`), with `offset` added to the joint variable:
//!
//! ```text
//!     revolute  (sigma 0):  theta = q + offset, d = link.d      (link.theta unused)
//!     prismatic (sigma 1):  theta = link.theta, d = q + offset  (link.d unused)
//!     DH:  Rz(theta) Tz(d) Tx(a) Rx(alpha);   MDH:  Rx(alpha) Tx(a) Rz(theta) Tz(d)
//!     fkine(q) = base A_1(q_1) ... A_n(q_n) tool
//! ```
//!
//! so a loopcal row has `theta = offset` (revolute) or `theta = link.theta, d = offset`
//! (prismatic).
//!
//! The JSON does not record the toolbox's `flip` flag (`q -> -q + offset`), which Jaco and
//! Mico set on joint 1 (`RevoluteDH(alpha=pi/2, a=0, d=D1, flip=True)` in their model
//! files); [`FLIPPED`] lists it, and [`arm`] writes such a joint as one with the opposite
//! axis (exact, no gain):
//!
//! ```text
//!     Rz(offset - q) Tz(d) Tx(a) Rx(alpha) = Rx(pi) Rz(q - offset) Tz(-d) Tx(a) Rx(alpha + pi)
//! ```
//!
//! the leading Rx(pi) going into the base (joint 1) or the previous row's alpha.

mod support;

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use loopcal_core::io::urdf::{parse_chain, serial_to_urdf};
use loopcal_core::model::convert::{change_convention, urdf_to_serial};
use loopcal_core::model::serial::{Convention, DhRow, SerialArm};
use loopcal_core::model::{Frame6, JointType};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;
use support::fk;

/// Toolbox link (`models` -> `links` in the JSON).
#[derive(Debug, Deserialize)]
struct Link {
    sigma: u8,
    theta: f64,
    d: f64,
    a: f64,
    alpha: f64,
    offset: f64,
    qlim: Option<[f64; 2]>,
}

/// One forward-kinematics vector computed by the toolbox.
#[derive(Debug, Deserialize)]
struct FkVector {
    label: String,
    q: Vec<f64>,
    #[serde(rename = "T")]
    t: [[f64; 4]; 4],
}

/// One toolbox model.
#[derive(Debug, Deserialize)]
struct Model {
    name: String,
    mdh: bool,
    n: usize,
    links: Vec<Link>,
    base: [[f64; 4]; 4],
    tool: [[f64; 4]; 4],
    #[serde(default)]
    fk_vectors: Vec<FkVector>,
}

fn data(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tables").join(file)
}

fn models() -> BTreeMap<String, Model> {
    let text = std::fs::read_to_string(data("rtb_dh_models.json")).expect("rtb_dh_models.json");
    serde_json::from_str(&text).expect("rtb_dh_models.json parses")
}

fn matrix4(m: &[[f64; 4]; 4]) -> Matrix4<f64> {
    Matrix4::from_fn(|i, j| m[i][j])
}

/// The isometry of a 4x4 homogeneous matrix (checked to be one).
fn isometry(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    assert!(
        (r.transpose() * r - Matrix3::identity()).norm() < 1e-12 && r.determinant() > 0.0,
        "not a rotation: {r}"
    );
    assert_eq!(m[3], [0.0, 0.0, 0.0, 1.0]);
    Isometry3::from_parts(
        Translation3::new(m[0][3], m[1][3], m[2][3]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// Joints (0-based) that the toolbox model defines with `flip=True`.
const FLIPPED: &[(&str, usize)] = &[("Jaco", 0), ("Mico", 0)];

/// A loopcal arm of a toolbox model, or why it is not one.
fn arm(m: &Model) -> Result<SerialArm, String> {
    arm_with(m, FLIPPED)
}

/// [`arm`] with the given flipped joints.
fn arm_with(m: &Model, flipped: &[(&str, usize)]) -> Result<SerialArm, String> {
    if m.links.len() != m.n {
        return Err(format!("{} links for n = {}", m.links.len(), m.n));
    }
    let mut joints = Vec::new();
    for (i, l) in m.links.iter().enumerate() {
        let row = match l.sigma {
            0 => {
                // The toolbox ignores link.theta of a revolute link.
                assert_eq!(l.theta, 0.0, "{} link {i}: revolute with theta", m.name);
                DhRow::new(JointType::Revolute, l.a, l.alpha, l.d, l.offset)
            }
            1 => {
                // ... and link.d of a prismatic one.
                assert_eq!(l.d, 0.0, "{} link {i}: prismatic with d", m.name);
                DhRow::new(JointType::Prismatic, l.a, l.alpha, l.offset, l.theta)
            }
            s => return Err(format!("link {i} has sigma {s}")),
        };
        joints.push(row);
    }
    let mut base = isometry(&m.base);
    for &(_, i) in flipped.iter().filter(|f| f.0 == m.name) {
        assert!(!m.mdh && joints[i].joint_type == JointType::Revolute);
        let row = &mut joints[i];
        (row.theta, row.d, row.alpha) = (-row.theta, -row.d, row.alpha + PI);
        match i {
            0 => base *= UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
            _ => joints[i - 1].alpha += PI,
        }
    }
    Ok(SerialArm {
        convention: if m.mdh { Convention::Mdh } else { Convention::Dh },
        joints,
        base: Frame6::from_isometry(&base),
        tools: vec![Frame6::from_isometry(&isometry(&m.tool))],
        tool_ids: vec![1],
        gains: vec![],
    })
}

/// Largest element-wise difference of two 4x4 transforms.
fn max_diff(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
    (a - b).abs().max()
}

#[test]
fn serial_arms_match_toolbox_forward_kinematics() {
    let models = models();
    assert_eq!(models.len(), 24);
    let (mut tested, mut skipped) = (Vec::new(), Vec::new());
    let mut worst = (0.0f64, String::new());
    let mut vectors = 0;
    for (key, m) in &models {
        if m.fk_vectors.is_empty() {
            skipped.push(format!("{key} (no forward-kinematics vectors)"));
            continue;
        }
        let arm = match arm(m) {
            Ok(a) => a,
            Err(why) => {
                skipped.push(format!("{key} ({why})"));
                continue;
            }
        };
        let mut model_max = 0.0f64;
        for v in &m.fk_vectors {
            assert_eq!(v.q.len(), m.n, "{key} {}", v.label);
            let got = fk(&arm, &v.q).to_homogeneous();
            let e = max_diff(&got, &matrix4(&v.t));
            assert!(
                e < 1e-9,
                "{key} {}: off by {e:e}\nloopcal {got}\ntoolbox {}",
                v.label,
                matrix4(&v.t)
            );
            model_max = model_max.max(e);
            vectors += 1;
        }
        if model_max > worst.0 {
            worst = (model_max, key.clone());
        }
        tested.push(format!("{key} ({}, {model_max:.1e})", m.fk_vectors.len()));
    }
    eprintln!("tested {} models, {vectors} vectors: {}", tested.len(), tested.join(", "));
    eprintln!("skipped: {}", skipped.join(", "));
    eprintln!("max element error {:e} ({})", worst.0, worst.1);
    assert_eq!(tested.len(), 16);
    // Without their flipped joint 1, Jaco and Mico do not match (the check has teeth).
    for key in ["Jaco", "Mico"] {
        let m = &models[key];
        let plain = arm_with(m, &[]).unwrap();
        let e = m
            .fk_vectors
            .iter()
            .map(|v| max_diff(&fk(&plain, &v.q).to_homogeneous(), &matrix4(&v.t)))
            .fold(0.0, f64::max);
        assert!(e > 0.1, "{key}: {e}");
    }
}

/// `dh_<Model>.csv` holds the same tables (rounded to 10 significant digits), convention,
/// base and tool as the JSON.
#[test]
fn csv_tables_agree_with_json() {
    let models = models();
    let mut files = 0;
    for entry in std::fs::read_dir(data("")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let Some(key) = name.strip_prefix("dh_").and_then(|n| n.strip_suffix(".csv")) else {
            continue;
        };
        let m = &models[key];
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        let head = lines.next().unwrap();
        let mdh = head.contains("convention=MDH");
        assert!(mdh || head.contains("convention=standard DH"), "{head}");
        assert_eq!(mdh, m.mdh, "{name}");
        let frames = lines.next().unwrap();
        let (base, tool) = frames.strip_prefix("# base=").and_then(|f| f.split_once(" tool=")).unwrap();
        let base: [[f64; 4]; 4] = serde_json::from_str(base).unwrap();
        let tool: [[f64; 4]; 4] = serde_json::from_str(tool).unwrap();
        assert!(max_diff(&matrix4(&base), &matrix4(&m.base)) < 1e-9, "{name}");
        assert!(max_diff(&matrix4(&tool), &matrix4(&m.tool)) < 1e-9, "{name}");
        assert_eq!(lines.next().unwrap(), "joint,type,theta,d,a,alpha,offset,qlim_lo,qlim_hi");
        let rows: Vec<&str> = lines.filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(rows.len(), m.n, "{name}");
        for (i, (row, l)) in rows.iter().zip(&m.links).enumerate() {
            let f: Vec<&str> = row.split(',').collect();
            assert_eq!(f.len(), 9, "{name} row {i}");
            assert_eq!(f[0], (i + 1).to_string());
            assert_eq!(f[1], if l.sigma == 0 { "R" } else { "P" }, "{name} row {i}");
            let num = |k: usize| f[k].parse::<f64>().unwrap();
            let (lo, hi) = l.qlim.map_or((f64::NAN, f64::NAN), |q| (q[0], q[1]));
            for (k, want) in [l.theta, l.d, l.a, l.alpha, l.offset, lo, hi].into_iter().enumerate() {
                let got = num(k + 2);
                let ok = if want.is_nan() {
                    got.is_nan()
                } else {
                    (got - want).abs() <= 1e-9 * want.abs().max(1.0)
                };
                assert!(ok, "{name} row {i} column {}: {got} vs {want}", k + 2);
            }
        }
        files += 1;
    }
    assert_eq!(files, 16);
}

/// A random reading within the toolbox's limits (±pi for revolute joints without).
fn random_q(m: &Model, rng: &mut ChaCha8Rng) -> Vec<f64> {
    m.links
        .iter()
        .map(|l| match l.qlim {
            Some([lo, hi]) if lo < hi => rng.random_range(lo..hi),
            _ if l.sigma == 1 => rng.random_range(0.0..1.0),
            _ => rng.random_range(-PI..PI),
        })
        .collect()
}

/// Position (m) and rotation (rad) difference.
fn pose_diff(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector)
        .norm()
        .max(a.rotation.angle_to(&b.rotation))
}

/// Every toolbox table (all 24, also those without toolbox FK vectors) -> URDF text ->
/// `parse_chain` -> forward kinematics equal; and the URDF back to DH and MDH tables, and
/// each table to the other convention, with the same forward kinematics.
#[test]
fn tables_through_urdf_and_back() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut worst = [0.0f64; 4];
    for (key, m) in &models() {
        let arm = arm(m).unwrap();
        let text = serial_to_urdf(&arm, key);
        let urdf = parse_chain(&text, Path::new(key), "base_link", "tool0").unwrap_or_else(|e| panic!("{key}: {e}\n{text}"));
        assert_eq!(urdf.num_movable(), m.n);
        let dh = urdf_to_serial(&urdf, Convention::Dh).unwrap_or_else(|e| panic!("{key}: {e}"));
        let mdh = urdf_to_serial(&urdf, Convention::Mdh).unwrap_or_else(|e| panic!("{key}: {e}"));
        let other = change_convention(&arm, if m.mdh { Convention::Dh } else { Convention::Mdh }).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_ne!(other.convention, arm.convention);
        let mut configs = vec![vec![0.0; m.n]];
        configs.extend((0..20).map(|_| random_q(m, &mut rng)));
        configs.extend(m.fk_vectors.iter().map(|v| v.q.clone()));
        for q in &configs {
            let want = fk(&arm, q);
            let errs = [
                pose_diff(&urdf.forward_kinematics(q), &want),
                pose_diff(&fk(&dh, q), &want),
                pose_diff(&fk(&mdh, q), &want),
                pose_diff(&fk(&other, q), &want),
            ];
            for (w, e) in worst.iter_mut().zip(errs) {
                assert!(e < 1e-9, "{key} at {q:?}: {errs:?}");
                *w = w.max(e);
            }
        }
    }
    eprintln!(
        "max error (m or rad): table -> URDF {:e}, -> DH {:e}, -> MDH {:e}, other convention {:e}",
        worst[0], worst[1], worst[2], worst[3]
    );
}

/// The URDF of a table has the documented frames: `link{i}` at q = 0 is DH frame i-1
/// (frame i for MDH).
#[test]
fn urdf_link_frames_are_the_table_frames() {
    let models = models();
    for key in ["Puma560", "Panda", "Stanford", "AL5D"] {
        let m = &models[key];
        let arm = arm(m).unwrap();
        let urdf = parse_chain(&serial_to_urdf(&arm, key), Path::new(key), "base_link", "tool0").unwrap();
        let mut t = arm.base.isometry();
        let mut link = Isometry3::identity();
        for (i, row) in arm.joints.iter().enumerate() {
            link *= urdf.joints[i].origin();
            let a = |v: f64| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), v);
            let z = |v: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v);
            let dh = Isometry3::from_parts(Translation3::identity(), z(row.theta))
                * Isometry3::translation(row.a, 0.0, row.d)
                * Isometry3::from_parts(Translation3::identity(), a(row.alpha));
            let mdh = Isometry3::from_parts(Translation3::identity(), a(row.alpha))
                * Isometry3::translation(row.a, 0.0, 0.0)
                * Isometry3::from_parts(Translation3::identity(), z(row.theta))
                * Isometry3::translation(0.0, 0.0, row.d);
            if arm.convention == Convention::Dh {
                // DH: link{i+1} = frame i, then step to frame i+1.
                assert!(pose_diff(&link, &t) < 1e-12, "{key} link{}", i + 1);
                t *= dh;
            } else {
                t *= mdh;
                assert!(pose_diff(&link, &t) < 1e-12, "{key} link{}", i + 1);
            }
        }
    }
}
