//! Figures: every figure is written as PNG and SVG from small synthetic data, and degenerate
//! inputs (no data, NaN, a single window, constant values) never panic.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use moirl::plot::{
    box_figure, joint_figure, merit_figure, profile_figure, BoxSeries, JointTrace, MeritCurve,
    ProfilePanel,
};

/// A fresh folder under the system temporary directory.
fn scratch(test: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "moirl-plot-{test}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Checks the two files of a figure and returns the SVG text.
fn check_files(paths: &[PathBuf], stem: &Path) -> String {
    let png = PathBuf::from(format!("{}.png", stem.display()));
    let svg = PathBuf::from(format!("{}.svg", stem.display()));
    assert_eq!(paths, [png.clone(), svg.clone()]);
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    assert!(bytes.len() > 5_000, "PNG too small: {} bytes", bytes.len());
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"), "not an SVG");
    // No temporary files are left behind.
    let leftovers = std::fs::read_dir(stem.parent().unwrap())
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            name.to_string_lossy().contains(".tmp-")
        })
        .count();
    assert_eq!(leftovers, 0);
    text
}

const FEATURES: [&str; 7] = [
    "hand_velocity",
    "energy",
    "geodesic",
    "joint_acceleration",
    "torque_change",
    "joint_velocity",
    "torque",
];

fn features() -> Vec<String> {
    FEATURES.iter().map(|s| s.to_string()).collect()
}

/// A panel of `n_windows` windows with smoothly varying weights and their shares.
fn panel(title: &str, n_windows: usize, phase: f64) -> ProfilePanel {
    let weights: Vec<Vec<f64>> = (0..n_windows)
        .map(|s| {
            let t = (s as f64 + 0.5) / n_windows as f64;
            (0..FEATURES.len())
                .map(|i| {
                    let w = 0.5 + 0.5 * (3.0 * t + i as f64 * 0.9 + phase).sin();
                    w * (1.0 - 0.1 * i as f64)
                })
                .collect()
        })
        .collect();
    let shares = weights
        .iter()
        .map(|row| {
            let total: f64 = row.iter().sum();
            row.iter().map(|w| w / total).collect()
        })
        .collect();
    ProfilePanel {
        title: title.into(),
        weights,
        shares,
    }
}

fn panels() -> Vec<ProfilePanel> {
    (0..5)
        .map(|p| panel(&format!("P{}", p + 1), 10, p as f64 * 0.7))
        .collect()
}

/// Deterministic pseudo-random numbers in [0, 1).
fn noise(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn box_data() -> (Vec<String>, Vec<BoxSeries>) {
    let groups = (1..=5).map(|p| format!("P{p}")).collect();
    let series = ["sdpd", "sdpi", "sipi", "baseline"]
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let mut rand = noise(k as u64 + 1);
            BoxSeries {
                name: name.to_string(),
                values: (0..5)
                    .map(|g| {
                        let centre = 6.0 + 2.0 * k as f64 + g as f64;
                        let mut v: Vec<f64> =
                            (0..12).map(|_| centre + 6.0 * (rand() - 0.5)).collect();
                        if g == 2 {
                            v.push(centre + 11.0); // an outlier
                        }
                        v
                    })
                    .collect(),
            }
        })
        .collect();
    (groups, series)
}

fn joint_traces() -> Vec<JointTrace> {
    let trace = |name: &str, lag: f64, bias: f64| JointTrace {
        name: name.into(),
        dt: 0.01,
        q_deg: (0..80)
            .map(|i| {
                let s = ((i as f64 / 79.0 - lag).clamp(0.0, 1.0) * std::f64::consts::PI).cos();
                let s = 0.5 - 0.5 * s; // 0 → 1, smooth
                [-20.0 + 80.0 * s + bias, 90.0 - 60.0 * s - bias]
            })
            .collect(),
    };
    vec![
        trace("recorded", 0.0, 0.0),
        trace("sdpd", 0.03, 2.0),
        trace("sdpi", -0.04, -3.0),
        trace("baseline", 0.08, 5.0),
    ]
}

fn merit_curves() -> Vec<MeritCurve> {
    let mut curves = vec![];
    for c in 0..3 {
        let mut rand = noise(10 + c);
        curves.push(MeritCurve {
            algorithm: "moirl".into(),
            points: (0..8)
                .map(|i| {
                    let x = 3.0 + i as f64 * 37.0 / 7.0;
                    let m = 10f64.powf(-1.0 - 2.0 * i as f64 / 7.0 + 0.2 * rand());
                    (x.round(), m)
                })
                .collect(),
        });
    }
    for c in 0..3 {
        let mut rand = noise(20 + c);
        curves.push(MeritCurve {
            algorithm: "bilevel".into(),
            points: (0..100)
                .map(|i| {
                    let x = 1.0 + i as f64 * 599.0 / 99.0;
                    let m = 10f64.powf(-0.5 - 2.2 * (i as f64 / 99.0).sqrt() + 0.15 * rand());
                    (x.round(), m)
                })
                .collect(),
        });
    }
    curves
}

#[test]
fn profile_figure_writes_png_and_svg() {
    let dir = scratch("profile");
    let stem = dir.join("weights_by_posture");
    let paths = profile_figure(&stem, "Learned weights", &features(), &panels()).unwrap();
    let svg = check_files(&paths, &stem);
    assert!(svg.contains("Learned weights"));
    assert!(svg.contains("joint_acceleration"));
    assert!(svg.contains("P5"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn box_figure_writes_png_and_svg() {
    let dir = scratch("box");
    let stem = dir.join("sub").join("rmse");
    let (groups, series) = box_data();
    let paths = box_figure(&stem, "RMSE by posture", "RMSE (deg)", &groups, &series).unwrap();
    let svg = check_files(&paths, &stem);
    assert!(svg.contains("RMSE by posture"));
    assert!(svg.contains("baseline"));
    assert!(svg.contains("RMSE (deg)"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn joint_figure_writes_png_and_svg() {
    let dir = scratch("joint");
    let stem = dir.join("trial.v1");
    let paths = joint_figure(&stem, "S1 P1 trial 3", &joint_traces()).unwrap();
    let svg = check_files(&paths, &stem);
    assert!(svg.contains("S1 P1 trial 3"));
    assert!(svg.contains("recorded"));
    assert!(svg.contains("time (s)"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn merit_figure_writes_png_and_svg() {
    let dir = scratch("merit");
    let stem = dir.join("merit");
    let paths = merit_figure(&stem, "Merit against OCP solves", &merit_curves()).unwrap();
    let svg = check_files(&paths, &stem);
    assert!(svg.contains("Merit against OCP solves"));
    assert!(svg.contains("bilevel"));
    // One legend entry per algorithm, not per curve.
    assert_eq!(svg.lines().filter(|l| l.trim() == "moirl").count(), 1);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn degenerate_inputs_never_panic() {
    let dir = scratch("degenerate");
    let nan = f64::NAN;
    let f = features();
    let ok_or_err = |r: Result<Vec<PathBuf>, moirl::plot::PlotError>| match r {
        Ok(paths) => assert!(paths.iter().all(|p| p.exists())),
        Err(e) => assert!(!e.file.is_empty()),
    };

    // Profiles: no panels, no windows, a single window, constant and NaN weights, ragged rows.
    ok_or_err(profile_figure(&dir.join("p0"), "none", &f, &[]));
    ok_or_err(profile_figure(
        &dir.join("p1"),
        "",
        &[],
        &[panel("empty", 0, 0.0)],
    ));
    ok_or_err(profile_figure(
        &dir.join("p2"),
        "one",
        &f,
        &[panel("P1", 1, 0.0)],
    ));
    let constant = ProfilePanel {
        title: "constant".into(),
        weights: vec![vec![1.0; 7]; 4],
        shares: vec![vec![0.0; 7]; 4],
    };
    let broken = ProfilePanel {
        title: "broken".into(),
        weights: vec![vec![nan; 7], vec![1.0, f64::INFINITY], vec![]],
        shares: vec![vec![nan, 2.0, -1.0], vec![1e300; 9]],
    };
    ok_or_err(profile_figure(
        &dir.join("p3"),
        "c",
        &f,
        &[constant, broken],
    ));

    // Boxes: no groups, no series, empty and NaN groups, a single and constant samples.
    ok_or_err(box_figure(&dir.join("b0"), "none", "RMSE (deg)", &[], &[]));
    let series = vec![
        BoxSeries {
            name: "empty".into(),
            values: vec![vec![], vec![nan, f64::INFINITY]],
        },
        BoxSeries {
            name: "one".into(),
            values: vec![vec![3.0], vec![2.0; 5], vec![0.0]],
        },
    ];
    ok_or_err(box_figure(
        &dir.join("b1"),
        "t",
        "y",
        &["A".into()],
        &series,
    ));
    ok_or_err(box_figure(
        &dir.join("b2"),
        "t",
        "y",
        &["A".into()],
        &series[..1],
    ));

    // Joints: no traces, empty traces, NaN angles, bad time steps, one knot.
    ok_or_err(joint_figure(&dir.join("j0"), "none", &[]));
    let traces = vec![
        JointTrace {
            name: "recorded".into(),
            dt: 0.01,
            q_deg: vec![[nan, 1.0], [2.0, nan], [3.0, 3.0]],
        },
        JointTrace {
            name: "bad dt".into(),
            dt: nan,
            q_deg: vec![[1.0, 1.0]; 5],
        },
        JointTrace {
            name: "one knot".into(),
            dt: 0.01,
            q_deg: vec![[5.0, 5.0]],
        },
    ];
    ok_or_err(joint_figure(&dir.join("j1"), "t", &traces));
    ok_or_err(joint_figure(&dir.join("j2"), "t", &traces[2..]));

    // Merits: no curves, only non-positive merits, one point, constant merits.
    ok_or_err(merit_figure(&dir.join("m0"), "none", &[]));
    let curves = vec![
        MeritCurve {
            algorithm: "a".into(),
            points: vec![(1.0, 0.0), (2.0, -1.0), (nan, 1.0), (3.0, nan)],
        },
        MeritCurve {
            algorithm: "b".into(),
            points: vec![(5.0, 1e-2)],
        },
    ];
    ok_or_err(merit_figure(&dir.join("m1"), "t", &curves[..1]));
    ok_or_err(merit_figure(&dir.join("m2"), "t", &curves));
    let flat = MeritCurve {
        algorithm: "c".into(),
        points: vec![(0.0, 0.5), (0.0, 0.5)],
    };
    ok_or_err(merit_figure(&dir.join("m3"), "t", &[flat]));
    std::fs::remove_dir_all(dir).ok();
}

/// Renders the figures with realistic data into /tmp/plotcheck for looking at them
/// (`cargo test --release --test plot -- --ignored`).
#[test]
#[ignore]
fn render_for_inspection() {
    let dir = Path::new("/tmp/plotcheck");
    let (groups, series) = box_data();
    profile_figure(
        &dir.join("profile"),
        "Learned weights by posture",
        &features(),
        &panels(),
    )
    .unwrap();
    box_figure(
        &dir.join("box"),
        "Joint RMSE by posture",
        "RMSE (deg)",
        &groups,
        &series,
    )
    .unwrap();
    joint_figure(&dir.join("joint"), "S1 · P3 · trial 2", &joint_traces()).unwrap();
    merit_figure(
        &dir.join("merit"),
        "IRL merit against OCP solves",
        &merit_curves(),
    )
    .unwrap();
}

#[test]
fn unwritable_folder_is_an_error_naming_the_file() {
    let dir = scratch("unwritable");
    let blocker = dir.join("not_a_folder");
    std::fs::write(&blocker, b"x").unwrap();
    let stem = blocker.join("merit");
    let err = merit_figure(&stem, "t", &merit_curves()).unwrap_err();
    assert!(err.file.contains("merit."), "{err}");
    assert!(err.to_string().contains("not_a_folder"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}
