//! `moirl compare` through the binary, on a one-trial simulated dataset with coarse knots (dt =
//! 0.03 s, so that its four algorithms run in seconds): `predictions.csv` holds every
//! algorithm's predictions in the long format of `learn` (plus the algorithm), its rows agree
//! with each algorithm's `rmse_<algorithm>.csv`, and the output folder rules: a comparison's
//! own folder is written again, a foreign non-empty folder is refused and left as it was.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::moirl;

fn ok(args: &[&str]) -> Output {
    let out = moirl(args);
    assert!(
        out.status.success(),
        "moirl {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-compare-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// RMSE (deg) of `predicted` against `recorded` (rad).
fn rmse_deg(pairs: &[(f64, f64)]) -> f64 {
    let ms = pairs.iter().map(|(p, r)| (p - r).powi(2)).sum::<f64>() / pairs.len() as f64;
    ms.sqrt().to_degrees()
}

#[test]
fn compare_writes_every_algorithms_predictions_and_keeps_to_its_own_folder() {
    let data = temp("data");
    ok(&[
        "simulate",
        "--out",
        s(&data),
        "--subjects",
        "1",
        "--postures",
        "1",
        "--trials",
        "1",
        "--seed",
        "5",
        "--quiet",
    ]);
    let manifest = data.join("manifest.toml");
    let text = read(&manifest);
    assert!(text.contains("\ndt = 0.01\n"), "{text}");
    std::fs::write(&manifest, text.replace("\ndt = 0.01\n", "\ndt = 0.03\n")).unwrap();
    let out = temp("out");
    let compare = [
        "compare",
        "--dataset",
        s(&data),
        "--protocol",
        "sdpi",
        "--windows",
        "1",
        "--out",
        s(&out),
        "--quiet",
    ];
    ok(&compare);
    // the arm calibration is learn's default, and recorded
    let described: serde_json::Value =
        serde_json::from_str(&read(&out.join("comparison.json"))).unwrap();
    assert_eq!(described["calibration"], "end_posture", "{described}");

    let csv = read(&out.join("predictions.csv"));
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("algorithm,protocol,fit,subject,posture,trial,held_out,knot,t_s,q1,q2,recorded_q1,recorded_q2")
    );
    // algorithm → (knot, t, q1, q2, recorded q1, recorded q2) of the one trial
    let mut rows: BTreeMap<String, Vec<[f64; 6]>> = BTreeMap::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 13, "{line}");
        assert_eq!(
            &f[1..7],
            ["sdpi", "sdpi/S01", "S01", "P1", "1", "false"],
            "{line}"
        );
        let x: Vec<f64> = f[7..].iter().map(|v| v.parse().unwrap()).collect();
        rows.entry(f[0].to_string())
            .or_default()
            .push([x[0], x[1], x[2], x[3], x[4], x[5]]);
    }
    let names: Vec<&str> = rows.keys().map(String::as_str).collect();
    assert_eq!(names, ["bilevel", "gradient", "gradient_fixed", "moirl"]);
    let recorded = &rows["moirl"];
    assert!(recorded.len() > 10, "{} knots", recorded.len());
    for (name, r) in &rows {
        // every knot 0…T_d once, at t = knot · dt, against the same recording
        assert_eq!(r.len(), recorded.len(), "{name}");
        for (k, row) in r.iter().enumerate() {
            assert_eq!(row[0], k as f64, "{name}");
            assert!((row[1] - 0.03 * k as f64).abs() < 1e-9, "{name}: {row:?}");
            assert_eq!((row[4], row[5]), (recorded[k][4], recorded[k][5]), "{name}");
        }
        // the predictions are the ones the RMSE table was computed from
        let table = read(&out.join(format!("rmse_{name}.csv")));
        let cells: Vec<f64> = table.lines().nth(1).unwrap().split(',').collect::<Vec<_>>()[5..]
            .iter()
            .map(|v| v.parse().unwrap())
            .collect();
        let q1: Vec<(f64, f64)> = r.iter().map(|x| (x[2], x[4])).collect();
        let q2: Vec<(f64, f64)> = r.iter().map(|x| (x[3], x[5])).collect();
        for (got, want) in [(rmse_deg(&q1), cells[0]), (rmse_deg(&q2), cells[1])] {
            assert!((got - want).abs() < 1e-5, "{name}: {got} against {want}");
        }
    }

    // its own folder: written again
    std::fs::remove_file(out.join("predictions.csv")).unwrap();
    ok(&compare);
    assert_eq!(
        read(&out.join("predictions.csv")).lines().count(),
        csv.lines().count()
    );

    // a foreign non-empty folder: refused, nothing written
    let foreign = temp("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let mut args = compare.to_vec();
    args[8] = s(&foreign);
    let refused = moirl(&args);
    assert!(!refused.status.success());
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(e.contains("--force") && e.contains(s(&foreign)), "{e}");
    let left: Vec<_> = std::fs::read_dir(&foreign).unwrap().collect();
    assert_eq!(left.len(), 1);
    assert_eq!(read(&foreign.join("notes.txt")), "mine");

    // --calibration: off is recorded; a bad name is refused, naming the flag, nothing written
    let uncalibrated = temp("uncalibrated");
    let mut args = compare.to_vec();
    args[8] = s(&uncalibrated);
    args.extend(["--calibration", "off"]);
    ok(&args);
    let described: serde_json::Value =
        serde_json::from_str(&read(&uncalibrated.join("comparison.json"))).unwrap();
    assert_eq!(described["calibration"], "off", "{described}");
    let bad = temp("bad-calibration");
    let mut args = compare.to_vec();
    args[8] = s(&bad);
    args.extend(["--calibration", "segments"]);
    let refused = moirl(&args);
    assert!(!refused.status.success());
    let e = String::from_utf8_lossy(&refused.stderr);
    assert!(e.contains("--calibration") && e.contains("segments"), "{e}");
    assert!(!bad.join("comparison.json").exists());
    for d in [&data, &out, &foreign, &uncalibrated, &bad] {
        std::fs::remove_dir_all(d).ok();
    }
}
