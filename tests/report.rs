//! The run's report (`moirl report`, and the page `learn` and `infer --run` write): on a tiny
//! simulated run, the page holds every trial, the recorded arm's embedded positions are the
//! forward kinematics of the recorded joint angles, nothing is fetched, the file is replaced
//! whole; the GIF is an animation; a malformed run folder, intent file or dataset is an error
//! naming the file. The skeletons of the planar arm and of the UR5.

use serde_json::Value;
use std::path::{Path, PathBuf};

mod common;
use common::moirl;

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-report-{}-{name}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

fn fails_naming(out: std::process::Output, what: &str) -> String {
    assert!(!out.status.success(), "should fail naming {what}");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(err.contains(what), "error should name {what}: {err}");
    err
}

/// The JSON embedded in a report page.
fn json_value(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn page_data(html: &str) -> Value {
    let start = r#"<script type="application/json" id="moirl-data">"#;
    let a = html.find(start).expect("data element") + start.len();
    let b = a + html[a..]
        .find("</script>")
        .expect("end of the data element");
    serde_json::from_str(&html[a..b]).expect("the embedded data are JSON")
}

#[test]
fn report_of_a_run_holds_every_trial_and_the_models_kinematics() {
    let data = temp("data");
    ok(&moirl(&[
        "simulate",
        "--out",
        s(&data),
        "--subjects",
        "1",
        "--postures",
        "2",
        "--trials",
        "2",
        "--seed",
        "3",
        "--format",
        "joints",
        "--quiet",
    ]));
    let run = temp("run");
    ok(&moirl(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--windows",
        "2",
        "--out",
        s(&run),
        "--quiet",
    ]));
    // learn wrote the page
    let default_page = run.join("report.html");
    assert!(default_page.is_file(), "learn writes report.html");

    let page = run.join("page").join("r.html");
    std::fs::create_dir_all(page.parent().unwrap()).unwrap();
    std::fs::write(&page, "an older page").unwrap();
    let stdout = ok(&moirl(&[
        "report",
        s(&run),
        "--out",
        s(&page),
        "--gif",
        "S01/P2/1",
    ]));
    assert!(stdout.contains("r.html"), "{stdout}");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.starts_with("<!doctype html>"), "replaced whole");
    // written through a temporary file and a rename: nothing left beside it
    let leftovers: Vec<String> = std::fs::read_dir(page.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // self-contained: no external script, style, image or fetch
    for bad in [
        "<script src",
        "<link rel=\"stylesheet\"",
        "<img",
        "fetch(",
        "XMLHttpRequest",
        "import(",
    ] {
        assert!(!html.contains(bad), "the page uses {bad}");
    }

    let d = page_data(&html);
    let recordings: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("recordings.json")).unwrap())
            .unwrap();
    let rec = recordings["trials"].as_array().unwrap();
    let trials = d["trials"].as_array().unwrap();
    let ids = |v: &[Value]| {
        v.iter()
            .map(|t| t["id"].as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    assert_eq!(ids(trials), ids(rec), "every trial of the run, in order");
    assert_eq!(trials.len(), 4);
    assert_eq!(
        d["dims"], 2,
        "the planar arm is drawn in the sagittal plane"
    );
    assert_eq!(d["stride"], 1, "a small run keeps every knot");
    let sk = &d["skeletons"][0];
    let names: Vec<&str> = sk["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    let at = |n: &str| {
        names
            .iter()
            .position(|x| *x == n)
            .unwrap_or_else(|| panic!("no point {n} in {names:?}"))
    };
    let (sh, el, wr) = (at("shoulder"), at("elbow"), at("wrist"));
    let unit = d["position_unit"].as_f64().unwrap();
    let np = names.len();
    for (t, r) in trials.iter().zip(rec) {
        let q = r["q"].as_array().unwrap();
        assert_eq!(t["knots"].as_u64().unwrap() as usize, q.len());
        let p: Vec<f64> = t["recorded"]["p"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() * unit)
            .collect();
        assert_eq!(p.len(), q.len() * np * 2);
        for (k, qk) in q.iter().enumerate() {
            let (q1, q2) = (qk[0].as_f64().unwrap(), qk[1].as_f64().unwrap());
            let xz = |i: usize| (p[(k * np + i) * 2], p[(k * np + i) * 2 + 1]);
            let (s0, e0, w0) = (xz(sh), xz(el), xz(wr));
            // q1 = 0 hangs the upper arm down (−z), positive forwards (+x); q2 relative
            let a1 = (e0.0 - s0.0).atan2(-(e0.1 - s0.1));
            let a12 = (w0.0 - e0.0).atan2(-(w0.1 - e0.1));
            assert!(
                (a1 - q1).abs() < 1e-3 && (a12 - q1 - q2).abs() < 1e-3,
                "{} knot {k}: drawn {a1} {a12}, recorded {q1} {}",
                t["id"],
                q1 + q2
            );
        }
        // the SIPI fit and the oracle predict every trial
        let protocols: Vec<&str> = t["predictions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["protocol"].as_str().unwrap())
            .collect();
        assert_eq!(protocols, ["sipi", "oracle"], "{}", t["id"]);
        let target = t["target"][0].as_f64().unwrap();
        assert!(target > 0.3 && target < 1.0, "the bar's x: {target}");
    }
    let tables: Vec<&str> = d["tables"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["id"].as_str().unwrap())
        .collect();
    for want in ["protocols", "postures", "truth", "trials"] {
        assert!(tables.contains(&want), "table {want} in {tables:?}");
    }
    assert!(d["fits"]
        .as_array()
        .unwrap()
        .iter()
        .any(|f| !f["merit"].as_array().unwrap().is_empty()));

    // the GIF: an animated GIF89a of several frames
    let gif = std::fs::read(page.parent().unwrap().join("trial_S01_P2_1.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a"));
    let frames = gif.windows(2).filter(|w| w == &[0x21, 0xF9]).count();
    assert!(frames > 5, "{frames} frames");

    // an unknown trial for the GIF
    fails_naming(
        moirl(&["report", s(&run), "--gif", "S09/P1/1", "--out", s(&page)]),
        "S01/P1/1",
    );

    // infer --run: completions.csv and a page with the inference in its folder
    let intent = temp("intent");
    ok(&moirl(&[
        "infer",
        "--dataset",
        s(&data),
        "--run",
        s(&run),
        "--methods",
        "promp,min_jerk",
        "--fractions",
        "0.5",
        "--out",
        s(&intent),
    ]));
    let completions = std::fs::read_to_string(intent.join("completions.csv")).unwrap();
    assert!(
        completions.starts_with("subject,posture,trial,fraction,method,observed,knot,t_s,q1,q2\n")
    );
    // with --calibration end_posture, infer --run takes the factor the fit learned on: the
    // prior's mean end point (forward kinematics about the shoulder at x = 0) scales with it
    let prior_mean = |tag: &str| -> Vec<f64> {
        let out = temp(&format!("intent-{tag}"));
        ok(&moirl(&[
            "infer",
            "--dataset",
            s(&data),
            "--run",
            s(&run),
            "--methods",
            "prior_mean",
            "--fractions",
            "0.5",
            "--calibration",
            "end_posture",
            "--out",
            s(&out),
        ]));
        let csv = std::fs::read_to_string(out.join("intent.csv")).unwrap();
        std::fs::remove_dir_all(&out).ok();
        csv.lines()
            .skip(1)
            .map(|l| l.split(',').nth(5).unwrap().parse().unwrap())
            .collect()
    };
    let sipi_case = run.join("cases").join("sipi.json");
    let original = std::fs::read_to_string(&sipi_case).unwrap();
    let mut case: Value = serde_json::from_str(&original).unwrap();
    let k = case["outcome"]["arm_scales"]["S01"].as_f64().unwrap();
    let fitted = prior_mean("fitted");
    case["outcome"]["arm_scales"]["S01"] = serde_json::json!(1.1 * k);
    std::fs::write(&sipi_case, case.to_string()).unwrap();
    let longer = prior_mean("longer");
    std::fs::write(&sipi_case, &original).unwrap();
    assert!(!fitted.is_empty());
    for (a, b) in fitted.iter().zip(&longer) {
        assert!((b / a - 1.1).abs() < 1e-4, "{a} → {b}");
    }
    let ip = page_data(&std::fs::read_to_string(intent.join("report.html")).unwrap());
    let i = &ip["intent"];
    assert_eq!(i["methods"], serde_json::json!(["min_jerk", "promp"]));
    assert!(!i["completions"].as_array().unwrap().is_empty());
    // the report of the run with that inference, and a malformed intent.csv
    ok(&moirl(&[
        "report",
        s(&run),
        "--intent",
        s(&intent),
        "--out",
        s(&page),
    ]));
    let csv = std::fs::read_to_string(intent.join("intent.csv")).unwrap();
    std::fs::write(
        intent.join("intent.csv"),
        csv.replacen(",0.5,", ",half,", 1),
    )
    .unwrap();
    fails_naming(
        moirl(&["report", s(&run), "--intent", s(&intent), "--out", s(&page)]),
        "intent.csv: line 2",
    );

    // a dataset that has moved: named, and --dataset finds it
    let moved = temp("moved");
    std::fs::rename(&data, &moved).unwrap();
    fails_naming(moirl(&["report", s(&run), "--out", s(&page)]), "--dataset");
    ok(&moirl(&[
        "report",
        s(&run),
        "--dataset",
        s(&moved),
        "--out",
        s(&page),
    ]));
    // another dataset is not the run's
    let other = temp("other");
    ok(&moirl(&[
        "simulate",
        "--out",
        s(&other),
        "--subjects",
        "1",
        "--postures",
        "2",
        "--trials",
        "2",
        "--seed",
        "4",
        "--format",
        "joints",
        "--quiet",
    ]));
    fails_naming(
        moirl(&["report", s(&run), "--dataset", s(&other), "--out", s(&page)]),
        "dataset_digest",
    );

    // a prediction is drawn on the arm its fit calibrated: an arm scaled by 1.1 in the SIPI
    // case file draws its upper arm 1.1 times the recorded track's
    let case = run.join("cases").join("sipi.json");
    let case_text = std::fs::read_to_string(&case).unwrap();
    let mut scaled: Value = serde_json::from_str(&case_text).unwrap();
    scaled["outcome"]["arm_scales"] = serde_json::json!({"S01": 1.1});
    std::fs::write(&case, scaled.to_string()).unwrap();
    ok(&moirl(&[
        "report",
        s(&run),
        "--dataset",
        s(&moved),
        "--out",
        s(&page),
    ]));
    let d = page_data(&std::fs::read_to_string(&page).unwrap());
    let t = &d["trials"][0];
    let upper = |track: &Value| {
        let p: Vec<f64> = track["p"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() * unit)
            .collect();
        let (a, b) = ((p[sh * 2], p[sh * 2 + 1]), (p[el * 2], p[el * 2 + 1]));
        (b.0 - a.0).hypot(b.1 - a.1)
    };
    let preds = t["predictions"].as_array().unwrap();
    let sipi = preds.iter().find(|p| p["protocol"] == "sipi").unwrap();
    let oracle = preds.iter().find(|p| p["protocol"] == "oracle").unwrap();
    let ratio = upper(&sipi["track"]) / upper(&t["recorded"]);
    assert!((ratio - 1.1).abs() < 1e-3, "drawn ratio {ratio}");
    // the oracle's own factor (from every trial, ≈ 1 on the learner's simulated arm)
    let k = json_value(&run.join("cases").join("oracle.json"))["outcome"]["arm_scales"]["S01"]
        .as_f64()
        .unwrap();
    let ratio = upper(&oracle["track"]) / upper(&t["recorded"]);
    assert!((ratio - k).abs() < 1e-3, "oracle drawn {ratio}, k {k}");
    std::fs::write(&case, &case_text).unwrap();

    // malformed run folders: the file is named
    let before = std::fs::read(&page).unwrap();
    let rec_file = run.join("recordings.json");
    let text = std::fs::read_to_string(&rec_file).unwrap();
    let mut bad: Value = serde_json::from_str(&text).unwrap();
    bad["trials"][1]["q"][3] = serde_json::json!([0.1, 0.2, 0.3]);
    std::fs::write(&rec_file, bad.to_string()).unwrap();
    let err = fails_naming(
        moirl(&["report", s(&run), "--dataset", s(&moved), "--out", s(&page)]),
        "recordings.json",
    );
    assert!(err.contains("knot 3"), "{err}");
    assert_eq!(
        std::fs::read(&page).unwrap(),
        before,
        "a failed report leaves the page as it was"
    );
    std::fs::write(&rec_file, &text).unwrap();
    std::fs::write(&case, &case_text[..case_text.len() / 2]).unwrap();
    fails_naming(
        moirl(&["report", s(&run), "--dataset", s(&moved), "--out", s(&page)]),
        "sipi.json",
    );
    std::fs::write(&case, &case_text).unwrap();
    fails_naming(moirl(&["report", s(&moved)]), "not a run folder");
    for dir in [run, moved, other, intent] {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn skeletons_of_the_planar_arm_and_the_ur5() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots");
    let arm = moirl::dynamics::load_urdf(root.join("human_arm_planar.urdf")).unwrap();
    let sk = moirl::report::Skeleton::of(&arm, "hand").unwrap();
    assert_eq!(sk.names, ["shoulder", "elbow", "wrist", "hand"]);
    // the hand hangs from the wrist, the wrist from the elbow
    assert_eq!(sk.segments, [[0, 1], [1, 2], [2, 3]]);
    assert_eq!(sk.names[sk.end], "hand");
    let mut data = moirl::dynamics::Data::new(&arm);
    let p = sk.positions(&arm, &mut data, &[0.0, 0.0]);
    // hanging down: shoulder at the origin, elbow 0.30 m and wrist 0.57 m below
    assert!(
        (p[1][2] + 0.30).abs() < 1e-12 && (p[2][2] + 0.57).abs() < 1e-12,
        "{p:?}"
    );
    let p = sk.positions(&arm, &mut data, &[std::f64::consts::FRAC_PI_2, 0.0]);
    assert!(
        (p[1][0] - 0.30).abs() < 1e-12 && p[1][2].abs() < 1e-12,
        "q1 = π/2 points forwards: {p:?}"
    );

    let ur5 = moirl::dynamics::load_urdf(root.join("ur5_robot.urdf")).unwrap();
    let sk = moirl::report::Skeleton::of(&ur5, "tool0").unwrap();
    // tool0 is where ee_link is (the same point, drawn once)
    assert!(
        ["tool0", "ee_link"].contains(&sk.names[sk.end].as_str()),
        "{:?}",
        sk.names
    );
    // a chain from the base (the shoulder pan sits above the world origin) to the tool
    assert_eq!(sk.kinds.iter().filter(|k| **k == "joint").count(), 6);
    assert_eq!(sk.names[7], "base");
    assert_eq!(
        sk.segments,
        [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [7, 0]]
    );
    assert!(moirl::report::Skeleton::of(&ur5, "nowhere")
        .unwrap_err()
        .contains("nowhere"));
}
