//! `plane`: a touch probe holds the tool point on one of several unknown planes (C = 1, no
//! reading but the plane's id): f = n̂ . p - offset with n̂ = n / |n|. Own parameters per
//! plane k: `plane{k}.nx`, `plane{k}.ny`, `plane{k}.nz`, `plane{k}.offset` (the normal's
//! length is a gauge that `auto` names).

use nalgebra::{Isometry3, Vector3};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use super::local::v3;
use super::shared::random_dir;
use super::{
    Closure, Column, ColumnError, ColumnUnit, Columns, Description, EndJoint, Flags, Local, LoopKind, OwnParameter, OwnSlot, Reading,
    UnitVector,
};
use crate::geometry::fit::principal_axes;
use crate::params::Quantity;

/// The `plane` kind.
#[derive(Debug)]
pub struct Plane;

const NAMES: [(&str, Quantity); 4] = [
    ("nx", Quantity::Ratio),
    ("ny", Quantity::Ratio),
    ("nz", Quantity::Ratio),
    ("offset", Quantity::Length),
];

/// The plane id of a reading.
fn id(r: &Reading) -> usize {
    r.values.first().map_or(0, |&v| v as usize)
}

fn plane(id: usize, values: [f64; 4]) -> Vec<OwnParameter> {
    NAMES
        .iter()
        .zip(values)
        .map(|((n, q), v)| OwnParameter::new(format!("plane{id}.{n}"), *q, v))
        .collect()
}

/// What the `plane` kind is.
const DESCRIPTION: Description = Description {
    name: "plane",
    equations: 1,
    end_joint: EndJoint { freedom: 5, sensed: 0 },
    flags: Flags {
        own_geometry: true,
        ..Flags::NONE
    },
    columns: Columns {
        marker_point: false,
        extra: &[Column {
            name: "plane",
            unit: ColumnUnit::Label("plane id"),
            default: Some(0.0),
        }],
        per_joint: &[],
    },
    reading_noise: &[],
};

impl LoopKind for Plane {
    fn describe(&self) -> &Description {
        &DESCRIPTION
    }
    fn unit_vectors(&self) -> &'static [UnitVector] {
        &[UnitVector {
            components: ["nx", "ny", "nz"],
            sign_from: Some("offset"),
        }]
    }
    fn guess_quantity(&self, name: &str) -> Option<Quantity> {
        let (id, short) = name.strip_prefix("plane")?.split_once('.')?;
        id.parse::<usize>().ok()?;
        NAMES.iter().find(|(n, _)| *n == short).map(|(_, q)| *q)
    }
    /// Per plane id in the data (sorted): the total-least-squares plane of its predicted
    /// points.
    fn start(&self, data: &[(Isometry3<f64>, &Reading)]) -> Vec<OwnParameter> {
        let mut ids: Vec<usize> = data.iter().map(|(_, r)| id(r)).collect();
        ids.sort_unstable();
        ids.dedup();
        let mut out = Vec::new();
        for k in ids {
            let own: Vec<Vector3<f64>> = data.iter().filter(|(_, r)| id(r) == k).map(|(f, _)| f.translation.vector).collect();
            let (c, axes) = principal_axes(&own);
            let n = axes[2];
            out.extend(plane(k, [n.x, n.y, n.z, n.dot(&c)]));
        }
        out
    }
    /// `instances` planes with random normals through points near the tool point.
    fn simulated(&self, f0: &Isometry3<f64>, instances: usize, rng: &mut dyn RngCore) -> Vec<OwnParameter> {
        let p0 = f0.translation.vector;
        let mut out = Vec::new();
        for k in 0..instances.max(1) {
            let n = random_dir(rng);
            let c = p0 + Vector3::from_fn(|_, _| 0.05 * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng));
            // The sign of the report: offset >= 0 (the normal points away from the origin).
            let s = if n.dot(&c) < 0.0 { -1.0 } else { 1.0 };
            out.extend(plane(k, [s * n.x, s * n.y, s * n.z, s * n.dot(&c)]));
        }
        out
    }
    fn closure(&self, own: &[OwnSlot], _phi: &[f64]) -> Box<dyn Closure> {
        let planes = own
            .chunks(4)
            .filter_map(|c| {
                let id = c[0].name.strip_prefix("plane")?.split_once('.')?.0.parse::<usize>().ok()?;
                Some((id, [c[0].index, c[1].index, c[2].index, c[3].index]))
            })
            .collect();
        Box::new(PlaneClosure { planes })
    }
}

/// Plane ids and the indices of their four parameters.
#[derive(Debug)]
struct PlaneClosure {
    planes: Vec<(usize, [usize; 4])>,
}

impl Closure for PlaneClosure {
    fn evaluate(&self, phi: &[f64], frame: &Isometry3<f64>, r: &Reading, lever: f64) -> Local {
        let p = frame.translation.vector;
        let mut l = Local::new(1, lever);
        let Some((_, idx)) = self.planes.iter().find(|(k, _)| *k == id(r)) else {
            // A plane this block does not know (refused by `check` before any fit).
            l.r[0] = f64::NAN;
            return l;
        };
        l.set_theta(idx);
        let n = v3(phi, &idx[..3]);
        let nn = n.norm().max(f64::MIN_POSITIVE);
        let nh = n / nn;
        l.r[0] = nh.dot(&p) - phi[idx[3]];
        l.dp[0] = nh;
        let dn = (p - nh * nh.dot(&p)) / nn;
        for j in 0..3 {
            l.dtheta[0][j] = dn[j];
        }
        l.dtheta[0][3] = -1.0;
        l
    }
    /// Touches alternate between the planes.
    fn constraint_reading(&self, i: usize) -> Reading {
        let ids: Vec<usize> = self.planes.iter().map(|(k, _)| *k).collect();
        Reading::new(vec![ids.get(i % ids.len().max(1)).copied().unwrap_or(0) as f64])
    }
    fn check(&self, r: &Reading) -> Result<(), ColumnError> {
        let k = id(r);
        if self.planes.iter().any(|(p, _)| *p == k) {
            Ok(())
        } else {
            Err(ColumnError {
                column: "plane",
                message: format!("plane {k} is not in the calibration data, so its geometry is unknown"),
            })
        }
    }
}
