//! ISO 9283 pose accuracy and repeatability against values known by construction.

mod support;

use loopcal_core::analysis::iso9283::iso9283;
use loopcal_core::calibrate::prepare::prepare;
use loopcal_core::campaign::{Campaign, PoseRecord, Reading};
use nalgebra::Vector3;
use support::load_setup;

#[test]
fn accuracy_and_repeatability_of_constructed_visits() {
    let s = load_setup("puma560_dh.toml");
    let (model, layout) = s.spec.robot.build();
    let phi = layout.nominal();
    // Three commanded poses, each visited four times around a barycentre offset by `a`
    // from the commanded point, at distances 1, 1, 2, 2 mm from the barycentre.
    let a = Vector3::new(3e-4, -2e-4, 1e-4);
    let offsets = [
        Vector3::new(1e-3, 0.0, 0.0),
        Vector3::new(-1e-3, 0.0, 0.0),
        Vector3::new(0.0, 2e-3, 0.0),
        Vector3::new(0.0, -2e-3, 0.0),
    ];
    let mut poses = Vec::new();
    for (t, q) in [
        [0.1, 0.5, -0.3, 0.2, 0.4, 0.0],
        [-0.6, 1.0, -1.2, 0.5, -0.3, 0.8],
        [1.2, 0.2, -0.8, -0.4, 0.6, -1.0],
    ]
    .iter()
    .enumerate()
    {
        let commanded = model.tool_frame(&phi, q, 0).translation.vector;
        for (v, d) in offsets.iter().enumerate() {
            let x = commanded + a + d;
            poses.push(PoseRecord {
                target: Some(format!("P{}", t + 1).into()),
                ..PoseRecord::new(
                    format!("{t}-{v}"),
                    (poses.len() + 2) as u32,
                    q.as_slice(),
                    Reading::new(vec![x.x, x.y, x.z]),
                )
            });
        }
    }
    // Registration needs points; the base is known here (identity) for the figures.
    let mut spec = s.spec.clone();
    spec.base_known = true;
    let p = prepare(&spec, &Campaign::of(poses.clone()), None).unwrap();
    let iso = iso9283(&*model, &p.loops, &phi, &phi, &poses).expect("three targets");
    assert_eq!(iso.targets.len(), 3);
    // l = 1, 1, 2, 2 mm: mean 1.5 mm, S_l = sqrt((4 * 0.25) / 3) mm.
    let rp = 1.5e-3 + 3.0 * (1.0f64 / 3.0).sqrt() * 1e-3;
    for t in &iso.targets {
        assert_eq!(t.visits, 4);
        assert!((t.ap_after - a.norm()).abs() < 1e-12, "{t:?}");
        assert!((t.ap_axes_after[0] - a.x).abs() < 1e-12 && (t.ap_axes_after[1] - a.y).abs() < 1e-12);
        assert!((t.rp - rp).abs() < 1e-12, "{} vs {rp}", t.rp);
        // x: +-1 mm twice and 0 twice, S_x = sqrt(2/3) mm; y: +-2 mm, S_y = sqrt(8/3) mm.
        let expect = [3.0 * (2.0f64 / 3.0).sqrt() * 1e-3, 3.0 * (8.0f64 / 3.0).sqrt() * 1e-3, 0.0];
        assert!(t.rp_axes.iter().zip(&expect).all(|(a, b)| (a - b).abs() < 1e-12), "{:?}", t.rp_axes);
    }
    assert!((iso.ap_axes_after[1] - a.y.abs()).abs() < 1e-12 && (iso.rp_axes[1] - 3.0 * (8.0f64 / 3.0).sqrt() * 1e-3).abs() < 1e-12);
    assert!((iso.rp - rp).abs() < 1e-12 && (iso.ap_after - a.norm()).abs() < 1e-12);
    // Poses without targets give none.
    let untargeted: Vec<PoseRecord> = poses.into_iter().map(|p| PoseRecord { target: None, ..p }).collect();
    assert!(iso9283(&*model, &p.loops, &phi, &phi, &untargeted).is_none());
}
