//! Benchmark: the SDPD protocol on the default Berret-protocol dataset (15 subjects × 5
//! postures × 20 trials = 75 fits of 3 demonstrations, each predicting its 20 trials), the
//! issue's target being ≤ 60 s wall on 2 cores with DDP. Side by side in one run it also
//! measures the parallel speed-up (the same 8 fits on 1 thread and on every thread) and DDP
//! against SQP on 4 fits, so that the ratios hold on a noisy shared machine.
//!
//! With `--protocols sdpd,sdpi,sipi` (default `sdpd`) it also times SDPI and SIPI on the same
//! dataset.
//!
//! Run: `cargo run --release --example bench_study [-- --subjects N --trials N --protocols
//! sdpd,sdpi,sipi]` (the dataset is simulated once into `moirl-out/bench/data` and reused).

use moirl::data::simulate::{read_truth_index, simulate, SimulateOptions, SimulationConfig};
use moirl::data::{Dataset, Demonstration};
use moirl::dynamics::Model;
use moirl::ocp::{solver_by_name, OcpSolver};
use moirl::study::{self, FitCase, Protocol, StudyResult, StudySettings};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

type Error = Box<dyn std::error::Error>;

/// `--name N` from the command line, or `default`.
fn arg(name: &str, default: usize) -> Result<usize, Error> {
    let args: Vec<String> = std::env::args().collect();
    match args.iter().position(|a| a == name) {
        Some(k) => Ok(args
            .get(k + 1)
            .ok_or(format!("{name} needs a value"))?
            .parse()
            .map_err(|e| format!("{name}: {e}"))?),
        None => Ok(default),
    }
}

/// Wall time of `cases` on a pool of `threads` threads (0 = one per CPU), and the result.
fn timed(
    threads: usize,
    cases: &[FitCase],
    demos: &[Demonstration],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
) -> Result<(f64, StudyResult), Error> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let start = Instant::now();
    let result = pool.install(|| study::run_cases(cases, demos, models, settings, solver, &()));
    Ok((start.elapsed().as_secs_f64(), result))
}

/// Failed fits, OCP solves per fit, summed fit time per fit (s), mean RMSE of the held-out
/// trials (deg).
fn stats(result: &StudyResult) -> (usize, f64, f64, f64) {
    let n = result.fits.len().max(1) as f64;
    let failed = result.fits.iter().filter(|f| f.error.is_some()).count();
    let solves = result.fits.iter().map(|f| f.ocp_solves).sum::<usize>() as f64 / n;
    let time = result.fits.iter().map(|f| f.time_s).sum::<f64>() / n;
    let held: Vec<f64> = result
        .errors
        .iter()
        .filter(|e| e.held_out && e.rmse_q1_deg.is_finite() && e.rmse_q2_deg.is_finite())
        .map(|e| 0.5 * (e.rmse_q1_deg + e.rmse_q2_deg))
        .collect();
    let rmse = held.iter().sum::<f64>() / held.len().max(1) as f64;
    (failed, solves, time, rmse)
}

fn main() -> Result<(), Error> {
    let config = SimulationConfig {
        subjects: arg("--subjects", 15)?,
        trials: arg("--trials", 20)?,
        seed: 1,
        ..SimulationConfig::default()
    };
    config.validate()?;
    let data = std::path::Path::new("moirl-out/bench/data");
    if read_truth_index(data)
        .map(|i| i.config != config)
        .unwrap_or(true)
    {
        let start = Instant::now();
        let options = SimulateOptions {
            overwrite: true,
            ..SimulateOptions::default()
        };
        simulate(&config, data, &options, &mut |_, _| {})?;
        println!(
            "simulated {} trials in {:.1} s",
            config.subjects * config.postures.len() * config.trials,
            start.elapsed().as_secs_f64()
        );
    }
    let dataset = Dataset::load(data)?;
    let demos = dataset.demonstrations()?;
    let models: BTreeMap<_, _> = dataset
        .subjects
        .iter()
        .map(|s| Ok((s.id.clone(), Arc::new(s.model()?))))
        .collect::<Result<_, Error>>()?;
    let settings = StudySettings {
        seed: 1,
        ..StudySettings::default()
    };
    let cases = study::plan(Protocol::Sdpd, &demos, &settings);
    let ddp = solver_by_name("ddp")?;
    let sqp = solver_by_name("sqp")?;
    let threads = rayon::current_num_threads();

    let args: Vec<String> = std::env::args().collect();
    let protocols: Vec<Protocol> = match args.iter().position(|a| a == "--protocols") {
        Some(k) => args
            .get(k + 1)
            .ok_or("--protocols needs a value")?
            .split(',')
            .map(|p| p.parse())
            .collect::<Result<_, _>>()?,
        None => vec![Protocol::Sdpd],
    };
    for protocol in protocols {
        let cases = study::plan(protocol, &demos, &settings);
        let (wall, full) = timed(0, &cases, &demos, &models, &settings, ddp.as_ref())?;
        let (failed, solves, per_fit, rmse) = stats(&full);
        let total_solves = solves * cases.len() as f64;
        println!(
            "{protocol:?}, {} fits, DDP, {threads} threads: {wall:.1} s wall{}, {failed} failed, {solves:.1} OCP solves and {per_fit:.2} s per fit ({:.2} ms wall per solve), held-out RMSE {rmse:.3}°",
            cases.len(),
            if protocol == Protocol::Sdpd {
                format!(" ({:.2}× the 15 s target)", wall / 15.0)
            } else {
                String::new()
            },
            1e3 * wall / total_solves.max(1.0)
        );
    }

    let some = &cases[..cases.len().min(8)];
    let (one, _) = timed(1, some, &demos, &models, &settings, ddp.as_ref())?;
    let (all, _) = timed(0, some, &demos, &models, &settings, ddp.as_ref())?;
    println!(
        "{} fits, DDP: 1 thread {one:.1} s, {threads} threads {all:.1} s: speed-up {:.2}×",
        some.len(),
        one / all
    );

    let few = &cases[..cases.len().min(4)];
    let (t_ddp, r_ddp) = timed(0, few, &demos, &models, &settings, ddp.as_ref())?;
    let (t_sqp, r_sqp) = timed(0, few, &demos, &models, &settings, sqp.as_ref())?;
    let (f_ddp, s_ddp, _, e_ddp) = stats(&r_ddp);
    let (f_sqp, s_sqp, _, e_sqp) = stats(&r_sqp);
    println!(
        "{} fits: DDP {t_ddp:.1} s ({s_ddp:.0} solves/fit, {f_ddp} failed, RMSE {e_ddp:.2}°), SQP {t_sqp:.1} s ({s_sqp:.0} solves/fit, {f_sqp} failed, RMSE {e_sqp:.2}°): SQP/DDP time {:.2}×",
        few.len(),
        t_sqp / t_ddp
    );
    Ok(())
}
