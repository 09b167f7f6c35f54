//! The sensors of the screw-axis study: the paper's (seed 003, sections 3.1-3.3) and a set
//! where every sensor is equally good, each stated as accuracy (an error per pose that
//! averaging does not remove) and per-sample noise (which it does).

use loopcal_core::loops::Noise;
use loopcal_core::sim::Encoder;

/// The six IREDs of the open-loop calibration frame (section 3.1: "in the shape of a
/// rectangle"), 0.2 m by 0.1 m about the frame origin (m).
pub const FRAME_MARKERS: [[f64; 3]; 6] = [
    [-0.1, -0.05, 0.0],
    [0.0, -0.05, 0.0],
    [0.1, -0.05, 0.0],
    [-0.1, 0.05, 0.0],
    [0.0, 0.05, 0.0],
    [0.1, 0.05, 0.0],
];

/// Full scales of the wrist force/torque sensor (Assurance Technology FT 500/3000: 500 lbf
/// and 3000 lbf in), in N and N m.
pub const FT_FULL_SCALE: (f64, f64) = (2224.0, 339.0);

/// Full scale of a joint torque sensor (N m): the study's assumption for the Sarcos arm's
/// hydraulic joints (the paper gives the resolution, 1 part in 2000, not the range).
pub const JOINT_TORQUE_FULL_SCALE: f64 = 300.0;

/// One set of sensors.
#[derive(Debug, Clone)]
pub struct Sensors {
    /// What the set is.
    pub label: &'static str,
    /// Optical tracker: accuracy and per-sample noise of one marker (m).
    pub optical: (f64, f64),
    /// Magnetic tracker: accuracy (m, rad); its per-sample noise is half of it.
    pub magnetic: (f64, f64),
    /// Wrist force/torque sensor: coupling error and per-reading noise, as shares of full
    /// scale.
    pub ft: (f64, f64),
    /// Joint torque sensors: noise as a share of full scale.
    pub torque: f64,
    /// Joint angle sensors, and their noise in counts.
    pub encoder: Encoder,
    /// See `encoder`.
    pub encoder_noise_counts: f64,
}

impl Sensors {
    /// The paper's: Optotrak 0.1-0.15 mm (section 3.1), Bird 2.5 mm and 0.5 degrees
    /// (section 3.2), a wrist sensor of about 1 % of full scale with 1 part in 4000 of
    /// noise, joint torque sensors with 2 counts of noise at 1 part in 2000 (section 3.3),
    /// RVDTs through 12-bit converters with 2 % linearity and 2 bits of noise.
    pub fn paper() -> Self {
        Sensors {
            label: "the paper's sensors",
            optical: (0.125e-3, 0.0625e-3),
            magnetic: (2.5e-3, 0.5f64.to_radians()),
            ft: (0.01, 2.5e-4),
            torque: 1e-3,
            encoder: Encoder { bits: 12, linearity: 0.02 },
            encoder_noise_counts: 2.0,
        }
    }

    /// Every sensor at 1 part in 10^4 of its working range: trackers 0.1 mm (and 0.1 mrad),
    /// the wrist and joint torque sensors 10^-4 of full scale, 17-bit encoders (the arm's
    /// 100,000-count optical encoders) with 10^-4 linearity.
    pub fn equal() -> Self {
        Sensors {
            label: "every sensor equally good (1 part in 10^4)",
            optical: (1e-4, 0.5e-4),
            magnetic: (1e-4, 1e-4),
            ft: (1e-4, 1e-4),
            torque: 1e-4,
            encoder: Encoder { bits: 17, linearity: 1e-4 },
            encoder_noise_counts: 2.0,
        }
    }

    /// The joint reading noise over a joint range `(lo, hi)` (rad).
    pub fn joint_sigma(&self, (lo, hi): (f64, f64)) -> f64 {
        self.encoder_noise_counts * (hi - lo) / 2f64.powi(self.encoder.bits as i32)
    }
}

/// The pose noise of a frame registered from `markers` each seen with std dev `sigma`
/// (least-squares rigid registration, first order): position sigma / sqrt(N) at the
/// markers' centroid; rotation about axis k sigma / sqrt(sum_i d_ik^2), d_ik the distance of
/// marker i from that axis, with the three axes' variances averaged into one angle noise.
pub fn frame_noise(markers: &[[f64; 3]], sigma: f64) -> Noise {
    let n = markers.len() as f64;
    let c: Vec<f64> = (0..3).map(|k| markers.iter().map(|m| m[k]).sum::<f64>() / n).collect();
    let inertia = |k: usize| -> f64 {
        markers
            .iter()
            .map(|m| (0..3).filter(|&i| i != k).map(|i| (m[i] - c[i]).powi(2)).sum::<f64>())
            .sum()
    };
    let mean_inverse = (0..3).map(|k| 1.0 / inertia(k)).sum::<f64>() / 3.0;
    Noise {
        sigma: sigma / n.sqrt(),
        sigma_angle: sigma * mean_inverse.sqrt(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three markers on the axes at distance r: position sigma/sqrt(3); by symmetry every
    /// axis through the centroid has the same sum of squared distances (12 r^2 / 9).
    #[test]
    fn frame_noise_of_a_symmetric_triad() {
        let r = 0.2;
        let s = 1e-4;
        let n = frame_noise(&[[r, 0.0, 0.0], [0.0, r, 0.0], [0.0, 0.0, r]], s);
        assert!((n.sigma - s / 3f64.sqrt()).abs() < 1e-15);
        // Centroid (r/3, r/3, r/3): distances from the axes through it, summed exactly.
        let c = r / 3.0;
        let i = 2.0 * ((r - c).powi(2) + c * c) + 2.0 * c * c;
        assert!((n.sigma_angle - s / i.sqrt()).abs() < 1e-12, "{}", n.sigma_angle);
    }

    /// 12 bits over 3 rad with 2 counts of noise: 2 x 3 / 4096 rad.
    #[test]
    fn joint_noise_is_counts_of_the_converter() {
        let s = Sensors::paper();
        assert!((s.joint_sigma((-1.5, 1.5)) - 6.0 / 4096.0).abs() < 1e-15);
    }
}
