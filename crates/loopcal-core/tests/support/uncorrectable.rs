//! The pose whose readings no correction closes, shared by the implicit-loop tests of
//! `loopcal-core` and of the command line (which includes this file by its path).

use loopcal_core::campaign::PoseRecord;

/// The PUMA tracker setup text (`puma560_dh.toml`) made a pose campaign fitted by
/// implicit-loop: noise-free joints, a known base, `a2` and `d3` identified.
pub fn implicit_loop_pose_text(puma_dh: &str) -> String {
    puma_dh
        .replace("kind = \"position\"", "kind = \"pose\"")
        .replace("joint_sigma = 0.0", "joint_sigma = 0.0\nsigma_angle = 1.0e-4")
        .replace("parameters = \"auto\"", "parameters = [\"a2\", \"d3\"]")
        .replace(
            "[identify]",
            "[robot.base]\nxyz = [0.1, 0.2, 0.0]\nrpy = [0.0, 0.0, 0.3]\n\n[identify]",
        )
        + "\n[method]\nestimator = \"implicit-loop\"\n"
}

/// Turns a pose reading's orientation a quarter turn about the world x axis.
pub fn quarter_turn(p: &mut PoseRecord) {
    let v = &mut p.reading.values;
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[3], v[4], v[5], v[6]));
    let t = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::FRAC_PI_2) * q;
    let t = t.quaternion();
    v[3..7].copy_from_slice(&[t.w, t.i, t.j, t.k]);
}
