//! The heavy-load planar arm of seed 002 (model `planar3`, its x, y `position` kind, the
//! lifted start for dth3, `aco`), checked against synthetic truth recovered from seeded
//! simulated data and against the same arm written as a DH chain.

use std::path::Path;

use loopcal_core::calibrate::{calibrate, Outcome};
use loopcal_core::campaign::{Campaign, PoseRecord};
use loopcal_core::io::setup::{self, Setup};
use loopcal_core::loops::planar_position::PLANAR_POSITION;
use loopcal_core::sim::{simulate, SimOptions, Simulated};

/// The paper's arm (0.35 m links, reflector link 0), tracker in the arm's frame.
const PLANAR: &str = r#"
[robot]
model = "planar3"
lengths = [0.35, 0.35, 0.0]
[robot.base]
xyz = [0.0, 0.0, 0.0]
rpy = [0.0, 0.0, 0.0]
[measurement]
kind = "position"
sigma = 2.0e-5
data = "data.csv"
[identify]
parameters = ["dl1", "dl2", "dl3", "dth1", "dth2", "dth3"]
"#;

/// True errors of the paper's magnitude (links about 1 mm, joints 0.005-0.02 rad).
fn truth() -> Vec<(String, f64)> {
    [
        ("dl1", 1.1e-3),
        ("dl2", -0.8e-3),
        ("dl3", 1.2e-3),
        ("dth1", 0.006),
        ("dth2", -0.012),
        ("dth3", 0.02),
    ]
    .iter()
    .map(|(n, v)| (n.to_string(), *v))
    .collect()
}

fn parse(text: &str) -> Setup {
    setup::parse(text, Path::new("/tmp/planar/setup.toml")).expect("setup parses")
}

fn campaign(s: &Setup, poses: usize, seed: u64) -> Simulated {
    simulate(
        &s.spec,
        &SimOptions {
            poses,
            seed,
            truth: truth(),
            ..SimOptions::default()
        },
    )
}

fn value(o: &Outcome, name: &str) -> (f64, f64) {
    let k = o.layout.index_of(name).expect(name);
    (o.estimate[k], o.std[k])
}

/// `lm` from the lifted start recovers all six error sources, dth3 included, within four
/// standard errors, and says what it did; the nominal start alone would not see dth3.
#[test]
fn lm_recovers_the_six_error_sources_with_the_lifted_start() {
    let s = parse(PLANAR);
    let sim = campaign(&s, 300, 11);
    let o = calibrate(&s.spec, &Campaign::of(sim.calibration.clone()), None).expect("calibrates");
    for (name, t) in truth() {
        let (e, sd) = value(&o, &name);
        assert!(sd > 0.0 && ((e - t) / sd).abs() < 4.0, "{name}: {e} vs {t} (std {sd})");
    }
    assert!(o.notes.iter().any(|n| n.contains("2-vector (u, v)")), "{:?}", o.notes);
    // The objective of result.json: the sum of Euclidean errors at the estimate, about
    // N sigma sqrt(pi/2) for 2-D Gaussian noise.
    let obj = o.objective.expect("position data have an objective");
    let expected = 300.0 * 2.0e-5 * (std::f64::consts::PI / 2.0).sqrt();
    assert!((obj / expected - 1.0).abs() < 0.15, "objective {obj} vs {expected}");
}

/// `aco` (a small colony) lowers the paper's objective from the nominal's, is seeded
/// (the same answer on 1 and 2 threads, another seed another answer), reports its history
/// (non-increasing) and Gauss-Newton standard errors; `lm` reaches a lower objective.
#[test]
fn aco_is_seeded_parallel_and_converges() {
    let text = format!("{PLANAR}\n[method]\nestimator = \"aco\"\nants = 300\niterations = 60\nseed = 9\n");
    let s = parse(&text);
    let sim = campaign(&s, 120, 5);
    let data = Campaign::of(sim.calibration.clone());
    let run = |threads: usize, seed: u64| {
        let mut spec = s.spec.clone();
        spec.options.aco.seed = seed;
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| calibrate(&spec, &data, None).expect("aco calibrates"))
    };
    let (a, b, c) = (run(1, 9), run(2, 9), run(2, 10));
    assert_eq!(a.estimate, b.estimate, "same seed, other thread count");
    assert_ne!(a.estimate, c.estimate, "another seed");
    let history = &a.solve.trace.as_ref().expect("aco has a history").objective;
    assert_eq!(history.len(), 60);
    assert!(history.windows(2).all(|w| w[1] <= w[0]));
    let nominal: f64 = {
        let (model, layout) = s.spec.robot.build();
        loopcal_core::estimate::aco::objective(&*model, &a.loops, &data.poses, &layout.nominal()).unwrap()
    };
    let obj = a.objective.unwrap();
    assert!((obj - history[59]).abs() < 1e-12 * obj);
    assert!(obj < 0.2 * nominal, "aco {obj} vs nominal {nominal}");
    assert!(a.free.iter().all(|&k| a.std[k] > 0.0));
    let mut lm_spec = s.spec.clone();
    lm_spec.options.estimator = loopcal_core::estimate::registry::find("lm").unwrap();
    let lm = calibrate(&lm_spec, &data, None).unwrap();
    assert!(lm.objective.unwrap() < obj, "lm {} vs aco {obj}", lm.objective.unwrap());
}

/// The same arm as a DH chain: three revolute joints with parallel z axes (a_i the link
/// lengths, alpha = d = 0), the base rolled by pi so that the chain's angles turn
/// clockwise seen from +z, measured in x, y by the planar `position` kind.
///
/// The paper's angles are absolute (each th_i from the y axis); a DH chain's are relative.
/// With phi_i the DH frame i's x axis angle (from x, counter-clockwise in the chain's
/// plane), phi_i = a_i - pi/2 for the paper's absolute link angle a_i = th_i + dth_i, so
/// the DH readings are q_1 = th_1 and q_i = th_i - th_{i-1} (i = 2, 3), and the offsets
/// theta1 = -pi/2 + dth1, theta_i = dth_i - dth_{i-1}; the lengths a_i = l_i + dl_i
/// (a3 = dl3, started at 1 mm: the DH chain has no lifted start).
const DH: &str = r#"
[robot]
convention = "dh"
[robot.base]
xyz = [0.0, 0.0, 0.0]
rpy = [3.141592653589793, 0.0, 0.0]
[[robot.joints]]
type = "revolute"
a = 0.35
theta = -1.5707963267948966
[[robot.joints]]
type = "revolute"
a = 0.35
[[robot.joints]]
type = "revolute"
a = 0.001
[measurement]
kind = "position"
sigma = 2.0e-5
data = "data.csv"
[identify]
parameters = ["a1", "a2", "a3", "theta1", "theta2", "theta3"]
"#;

/// One simulated data set calibrated both ways: the same positions predicted (to 1e-9 m)
/// and the parameters related by the mapping above.
#[test]
fn planar3_and_its_dh_chain_calibrate_alike() {
    let planar = parse(PLANAR);
    let sim = campaign(&planar, 200, 21);
    let a = calibrate(&planar.spec, &Campaign::of(sim.calibration.clone()), None).expect("planar3");
    let mut dh = parse(DH);
    dh.spec.blocks[0].kind = &PLANAR_POSITION;
    let relative: Vec<PoseRecord> = sim
        .calibration
        .iter()
        .map(|p| PoseRecord {
            q: vec![p.q[0], p.q[1] - p.q[0], p.q[2] - p.q[1]].into(),
            ..p.clone()
        })
        .collect();
    let b = calibrate(&dh.spec, &Campaign::of(relative.clone()), None).expect("dh");
    for (p, r) in sim.calibration.iter().zip(&relative) {
        let pa = a.model.tool_frame(&a.estimate, &p.q, 0).translation.vector;
        let pb = b.model.tool_frame(&b.estimate, &r.q, 0).translation.vector;
        assert!((pa.xy() - pb.xy()).norm() < 1e-9, "{pa} vs {pb}");
        assert!(pb.z.abs() < 1e-12);
    }
    let v = |o: &Outcome, n: &str| value(o, n).0;
    for i in 1..=3 {
        let l = [0.35, 0.35, 0.0][i - 1];
        assert!((v(&b, &format!("a{i}")) - (l + v(&a, &format!("dl{i}")))).abs() < 1e-9, "a{i}");
    }
    let half_pi = std::f64::consts::FRAC_PI_2;
    assert!((v(&b, "theta1") - (-half_pi + v(&a, "dth1"))).abs() < 1e-7);
    assert!((v(&b, "theta2") - (v(&a, "dth2") - v(&a, "dth1"))).abs() < 1e-7);
    assert!((v(&b, "theta3") - (v(&a, "dth3") - v(&a, "dth2"))).abs() < 1e-6);
}

/// Bad planar input: one message naming the file and field, never a panic.
#[test]
fn bad_planar_setups_are_refused_by_field() {
    let err = |text: &str| setup::parse(text, Path::new("/tmp/planar/setup.toml")).unwrap_err().to_string();
    let e = err(&PLANAR.replace("[0.35, 0.35, 0.0]", "[0.35, 0.35]"));
    assert!(
        e.contains("robot.lengths") && e.contains("3 values") && e.contains("setup.toml"),
        "{e}"
    );
    let aco = |extra: &str| format!("{PLANAR}\n[method]\nestimator = \"aco\"\n{extra}\n");
    let e = err(&aco("bounds = { dl = 0.0, dth = 0.05 }"));
    assert!(e.contains("method.bounds.dl") && e.contains("positive"), "{e}");
    let e = err(&aco("bounds = { dl = 0.005, dth = -0.05 }"));
    assert!(e.contains("method.bounds.dth"), "{e}");
    let e = err(&aco("loss = \"huber\""));
    assert!(e.contains("method.loss") && e.contains("`aco`"), "{e}");
    let e = err(&aco("ants = 0"));
    assert!(e.contains("method.ants") && e.contains("positive whole number"), "{e}");
    let e = err(&format!("{PLANAR}\n[method]\nants = 10\n"));
    assert!(e.contains("method.ants") && e.contains("aco"), "{e}");
    let e = err(&PLANAR.replace("kind = \"position\"", "kind = \"pose\"\nsigma_angle = 1e-4"));
    assert!(e.contains("measurement.kind") && e.contains("planar3"), "{e}");
    let e = err(&PLANAR.replace("rpy = [0.0, 0.0, 0.0]", "rpy = [0.1, 0.0, 0.0]"));
    assert!(e.contains("robot.base"), "{e}");
}

/// A planar CSV without `y`: refused naming the file, line 1 and the column.
#[test]
fn planar_csv_missing_y_is_refused() {
    let dir = std::env::temp_dir().join(format!("loopcal-planar-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("setup.toml"), PLANAR).unwrap();
    std::fs::write(dir.join("data.csv"), "id,q1,q2,q3,x\n1,0.1,0.2,0.3,0.5\n").unwrap();
    let s = setup::load(&dir.join("setup.toml")).unwrap();
    let e = s.load_data().unwrap_err().to_string();
    assert!(e.contains("data.csv") && e.contains("line 1") && e.contains("`y`"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `lm` on the paper's objective (`loss = "distance"`, IRLS with weights 1 / |e_i|)
/// reaches a sum of Euclidean errors no larger than plain least squares', which minimises
/// the sum of squares instead; both land near the truth.
#[test]
fn distance_loss_minimises_the_papers_objective() {
    let s = parse(PLANAR);
    let sim = campaign(&s, 250, 8);
    let data = Campaign::of(sim.calibration.clone());
    let plain = calibrate(&s.spec, &data, None).unwrap();
    let l1 = parse(&format!("{PLANAR}\n[method]\nloss = \"distance\"\n"));
    let robust = calibrate(&l1.spec, &data, None).unwrap();
    let (a, b) = (plain.objective.unwrap(), robust.objective.unwrap());
    assert!(b <= a * (1.0 + 1e-12), "distance loss {b} vs least squares {a}");
    for (name, t) in truth() {
        let (e, _) = value(&robust, &name);
        let (_, sd) = value(&plain, &name);
        assert!(((e - t) / sd).abs() < 5.0, "{name}: {e} vs {t}");
    }
}
