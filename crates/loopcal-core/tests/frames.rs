//! Pose data given as the marker points of a calibration frame (seed 003's six IREDs): each
//! row's pose from its markers by rigid registration, with the residuals reported.

mod support;

use loopcal_core::calibrate::calibrate;
use loopcal_core::io::setup;
use loopcal_core::sim::{simulate, SimOptions};
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use support::setup_file;

/// Six markers in a 100 x 60 mm rectangle, two of them raised (mm).
const FRAME: [[f64; 3]; 6] = [
    [0.0, 0.0, 0.0],
    [100.0, 0.0, 0.0],
    [100.0, 60.0, 0.0],
    [0.0, 60.0, 0.0],
    [50.0, 0.0, 20.0],
    [50.0, 60.0, 20.0],
];

/// Marker rows of `poses` (pose readings) with noise `sigma` (m) per coordinate, in m.
fn marker_csv(poses: &[loopcal_core::campaign::PoseRecord], sigma: f64, rng: &mut ChaCha8Rng) -> String {
    let n = poses[0].q.len();
    let mut s = String::from("id");
    for j in 1..=n {
        s += &format!(",q{j}");
    }
    for k in 1..=FRAME.len() {
        s += &format!(",x{k},y{k},z{k}");
    }
    s.push('\n');
    for p in poses {
        let v = &p.reading.values;
        let t = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(v[0], v[1], v[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(v[3], v[4], v[5], v[6])),
        );
        s += &p.id;
        for q in &p.q {
            s += &format!(",{q}");
        }
        for a in FRAME {
            let m = (t * Point3::from(Vector3::from(a) * 1e-3)).coords;
            for c in 0..3 {
                let e: f64 = StandardNormal.sample(&mut *rng);
                s += &format!(",{}", m[c] + sigma * e);
            }
        }
        s.push('\n');
    }
    s
}

/// A Panda pose campaign measured as six markers (σ = 0.1 mm each): the registration's
/// residual RMS per marker is σ sqrt(3 (1 - 6 / 18)) (six degrees of freedom fitted to 18
/// coordinates), and
/// the calibration from the registered poses reaches the validation accuracy of a pose
/// measurement of the same noise.
#[test]
fn poses_from_marker_frames() {
    let dir = std::env::temp_dir().join(format!("loopcal-frames-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = setup::load(&setup_file("panda_mdh_pose.toml")).unwrap();
    let sim = simulate(
        &base.spec,
        &SimOptions {
            poses: 120,
            noise_free: true,
            seed: 6,
            ..Default::default()
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let sigma = 1e-4;
    std::fs::write(dir.join("calibration.csv"), marker_csv(&sim.calibration, sigma, &mut rng)).unwrap();
    std::fs::write(dir.join("validation.csv"), marker_csv(&sim.validation, 0.0, &mut rng)).unwrap();
    let text = std::fs::read_to_string(setup_file("panda_mdh_pose.toml")).unwrap();
    let frame: Vec<String> = FRAME
        .iter()
        .map(|p| format!("[{}, {}, {}]", p[0] * 1e-3, p[1] * 1e-3, p[2] * 1e-3))
        .collect();
    let text = text.replace(
        "data = \"unused.csv\"",
        &format!("data = \"calibration.csv\"\nframe_markers = [{}]", frame.join(", ")),
    ) + "\n[validation]\ndata = \"validation.csv\"\n";
    let path = dir.join("frames.toml");
    std::fs::write(&path, &text).unwrap();
    let s = setup::load(&path).unwrap_or_else(|e| panic!("{e}\n{text}"));
    let (calib, valid) = s.load_data().unwrap();
    let fit = calib.marker_fit.clone().unwrap();
    // RMS 3-D distance per marker: 3 sigma² per marker, less the 6 fitted of 18.
    let expect = sigma * (3.0 * (1.0 - 6.0 / 18.0f64)).sqrt();
    eprintln!(
        "marker residual RMS {:.3e} m (expected {expect:.3e}), worst row {:.3e} m at line {}",
        fit.rms, fit.max, fit.max_line
    );
    assert_eq!((fit.rows, fit.markers), (120, 6));
    assert!((fit.rms / expect - 1.0).abs() < 0.1, "{} vs {expect}", fit.rms);
    let o = calibrate(&s.spec, &calib, valid.as_ref()).unwrap();
    let v = o.validation.as_ref().unwrap().1.rms;
    eprintln!("validation {:.1} um after calibration from registered poses", v * 1e6);
    assert!(v < 1e-4, "{v}");
    assert!(o.marker_fit.is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Frame markers need `pose` data and at least three markers off one line.
#[test]
fn bad_frame_markers_are_refused() {
    let text = std::fs::read_to_string(setup_file("puma560_dh.toml")).unwrap();
    let with = |kind: &str, markers: &str| {
        text.replace(
            "kind = \"position\"",
            &format!("kind = \"{kind}\"\nsigma_angle = 1.0e-4\nframe_markers = {markers}"),
        )
    };
    let e = setup::parse(&with("position", "[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]"), &setup_file("x.toml"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("frame_markers") && e.contains("pose"), "{e}");
    let e = setup::parse(&with("pose", "[[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]"), &setup_file("x.toml"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("frame_markers") && e.contains("one line"), "{e}");
    let e = setup::parse(&with("pose", "[[0, 0], [0.1, 0, 0], [0, 0.1, 0]]"), &setup_file("x.toml"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("frame_markers[1]"), "{e}");
}
