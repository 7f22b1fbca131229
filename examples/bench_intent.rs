//! Intent inference benchmark: median target error (cm) and remainder RMSE (deg) per method ×
//! observed fraction, and the latency of a streaming update of the DOC-based estimator.
//!
//! ```text
//! moirl simulate --out /tmp/sim --subjects 2 --postures 2 --trials 3 --format joints
//! cargo run --release --example bench_intent -- /tmp/sim /tmp/sim/truth/profile.json --rest
//! cargo run --release --example bench_intent -- /work/shared/devset \
//!     /work/shared/devset/truth/profile.json --rest --max-trials 20
//! ```
//!
//! ProMP learns from the subject's other trials (leave-one-out); the DOC-based inference uses the
//! given schedule. The true target is read only to score.

use moirl::cost::WeightSchedule;
use moirl::data::Dataset;
use moirl::intent::doc::{DocInference, IntentSettings, StreamingEstimator};
use moirl::intent::promp::ProMp;
use moirl::intent::{min_jerk, remainder_rmse_deg, Observation, Prediction};
use moirl::ocp::solver_by_name;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

/// Target errors (cm) and remainder RMSEs (deg) per (method, fraction index).
type Table = BTreeMap<(&'static str, usize), (Vec<f64>, Vec<f64>)>;

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        return Err("usage: bench_intent DATASET SCHEDULE [--rest] [--max-trials N]".into());
    }
    let rest = args.iter().any(|a| a == "--rest");
    let max_trials: usize = args
        .iter()
        .position(|a| a == "--max-trials")
        .and_then(|i| args.get(i + 1))
        .map_or(Ok(usize::MAX), |s| s.parse())?;
    let dataset = Dataset::load(&args[0])?;
    let demos = dataset.demonstrations()?;
    let schedule = WeightSchedule::from_file(&args[1])?;
    let mut models = BTreeMap::new();
    for s in &dataset.subjects {
        models.insert(s.id.clone(), Arc::new(s.model()?));
    }
    let solver = solver_by_name("ddp")?;
    let fractions = [0.2, 0.4, 0.5, 0.6, 0.8];
    let mut table: Table = BTreeMap::new();
    let mut latency = Vec::new();
    let step = (demos.len() / max_trials.min(demos.len()).max(1)).max(1);
    for (i, d) in demos.iter().enumerate().step_by(step) {
        let model = models[&d.subject].clone();
        let frame = model.frame_id("hand")?;
        let others: Vec<&_> = demos
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != i && o.subject == d.subject)
            .map(|(_, o)| o)
            .collect();
        let t_max = others.iter().map(|o| o.t_d()).max().unwrap_or(2 * d.t_d()) * 3 / 2;
        let promp = ProMp::learn(
            &others
                .iter()
                .map(|o| o.q.iter().map(|q| q.to_vec()).collect())
                .collect::<Vec<_>>(),
            12,
            1e-6,
            3e-4,
        )?;
        let full = Observation {
            dt: d.dt,
            q: d.q.iter().map(|q| q.to_vec()).collect(),
            v: d.v.iter().map(|v| v.to_vec()).collect(),
        };
        let settings = IntentSettings {
            target_range: (-10.0, 10.0),
            horizon_range: (3, t_max),
            ..IntentSettings::default()
        };
        let template = || moirl::study::trial_problem(d, model.clone(), schedule.clone(), rest);
        for (fi, &f) in fractions.iter().enumerate() {
            let k = Observation::samples_at_fraction(f, full.len())?;
            let obs = full.prefix(k);
            let mut inf = DocInference::new(template()?, solver.as_ref(), settings.clone())?;
            let results: [(&'static str, Option<Prediction>); 3] = [
                ("moirl", inf.estimate(&obs).ok().map(|e| e.prediction)),
                (
                    "min_jerk",
                    min_jerk::estimate(&model, frame, 0, &obs, (3, t_max)).ok(),
                ),
                ("promp", promp.estimate(&model, frame, 0, &obs).ok()),
            ];
            for (m, p) in results {
                let e = table.entry((m, fi)).or_default();
                e.0.push(
                    p.as_ref()
                        .map_or(f64::NAN, |p| 100.0 * (p.target - d.target).abs()),
                );
                e.1.push(p.map_or(f64::NAN, |p| remainder_rmse_deg(&p.q, &full.q, k)));
            }
        }
        // streaming: one update per sample from K = 3 to 80 % of the movement
        let mut stream =
            StreamingEstimator::new(DocInference::new(template()?, solver.as_ref(), settings)?);
        let end = Observation::samples_at_fraction(0.8, full.len())?;
        for k in 1..end {
            let t0 = Instant::now();
            let first = stream.last().is_none();
            stream.push(&full.q[k], &full.v[k])?;
            if !first {
                latency.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        eprintln!("{} done", d.id());
    }
    println!("| method | fraction | median target error (cm) | median remainder RMSE (deg) | n |");
    println!("|---|---|---|---|---|");
    for m in ["moirl", "min_jerk", "promp"] {
        for (fi, f) in fractions.iter().enumerate() {
            if let Some((te, rr)) = table.get(&(m, fi)) {
                println!(
                    "| {m} | {f} | {:.2} | {:.2} | {} |",
                    median(te.clone()),
                    median(rr.clone()),
                    te.len()
                );
            }
        }
    }
    let mut l = latency.clone();
    l.sort_by(f64::total_cmp);
    if !l.is_empty() {
        println!(
            "streaming update latency (DOC-based, warm-started): median {:.1} ms, 90th percentile {:.1} ms, max {:.1} ms over {} updates",
            l[l.len() / 2],
            l[l.len() * 9 / 10],
            l[l.len() - 1],
            l.len()
        );
    }
    Ok(())
}
