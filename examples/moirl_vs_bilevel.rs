//! The IRL algorithms side by side from code: MO-IRL, gradient IRL (exact merit gradient from
//! the solution sensitivities), the derivative-free bilevel baseline (N_w = 1) and gradient IRL
//! with N_w = 1 (the exact-gradient bilevel), on the same SDPI demonstrations of a dataset
//! (default: a small simulated Berret-protocol dataset; or the folder given as argument, e.g.
//! `../shared/devset`; `--rest` for the DOC with v_T = 0). Prints the comparison (final merit,
//! RMSE, OCP solves, wall time) and the two measures: OCP solves gradient IRL needs to
//! reach the derivative-free bilevel's final merit, and on how many fits gradient IRL ends
//! below MO-IRL. The merit-against-solves curves go to `moirl-out/compare/curves.csv`.
//!
//! Run: `cargo run --release --example moirl_vs_bilevel [-- DATASET [--rest]]`

use moirl::data::simulate::{simulate, SimulateOptions, SimulationConfig};
use moirl::data::Dataset;
use moirl::ocp::solver_by_name;
use moirl::study::{self, AlgorithmRun, Protocol, StudySettings};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Final merit of every fit of a run, in case order.
fn finals(run: &AlgorithmRun) -> Vec<f64> {
    run.result
        .fits
        .iter()
        .map(|f| f.history.last().map_or(f64::NAN, |h| h.merit))
        .collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rest = args.iter().any(|a| a == "--rest");
    let out = std::path::Path::new("moirl-out/compare");
    let data = match args.iter().find(|a| !a.starts_with("--")) {
        Some(dir) => std::path::PathBuf::from(dir),
        None => {
            let data = out.join("data");
            let config = SimulationConfig {
                subjects: 2,
                trials: 3,
                seed: 5,
                ..SimulationConfig::default()
            };
            let options = SimulateOptions {
                overwrite: true,
                ..SimulateOptions::default()
            };
            simulate(&config, &data, &options, &mut |_, _| {})?;
            data
        }
    };
    std::fs::create_dir_all(out)?;
    let dataset = Dataset::load(&data)?;
    let demos = dataset.demonstrations()?;
    let models: BTreeMap<_, _> = dataset
        .subjects
        .iter()
        .map(|s| Ok((s.id.clone(), Arc::new(s.model()?))))
        .collect::<Result<_, Box<dyn std::error::Error>>>()?;
    let solver = solver_by_name("ddp")?;
    let base = StudySettings {
        seed: 1,
        rest,
        ..Default::default()
    };
    let cases = study::plan(Protocol::Sdpi, &demos, &base);
    let runs = study::compare_algorithms(&cases, &demos, &models, &base, solver.as_ref(), &());
    let refs: Vec<_> = runs.iter().map(|r| (r.name, &r.result, r.wall_s)).collect();
    let (table, curves) = study::compare_report(&refs);
    std::fs::write(out.join("curves.csv"), curves)?;
    println!("{} (SDPI, rest = {rest})\n\n{table}", data.display());
    let by = |name: &str| runs.iter().find(|r| r.name == name).unwrap();
    let (moirl, gradient, bilevel, fixed) = (
        by("moirl"),
        by("gradient"),
        by("bilevel"),
        by("gradient_fixed"),
    );
    // solves the exact-gradient fixed-weight fit needs to reach bilevel's final merit, per fit
    for (i, (fb, ff)) in bilevel
        .result
        .fits
        .iter()
        .zip(&fixed.result.fits)
        .enumerate()
    {
        let target = fb.history.last().map_or(f64::NAN, |h| h.merit);
        let reached = ff.history.iter().find(|h| h.merit <= target * (1.0 + 1e-6));
        match reached {
            Some(h) => println!(
                "fit {i}: gradient (N_w = 1) reaches bilevel's merit {target:.4e} in {} solves, bilevel in {} ({:.1}× fewer)",
                h.ocp_solves,
                fb.ocp_solves,
                fb.ocp_solves as f64 / h.ocp_solves.max(1) as f64
            ),
            None => println!(
                "fit {i}: gradient (N_w = 1) ends at {:.4e}, above bilevel's {target:.4e}",
                ff.history.last().map_or(f64::NAN, |h| h.merit)
            ),
        }
    }
    let below = finals(gradient)
        .iter()
        .zip(finals(moirl))
        .filter(|(g, m)| *g < m)
        .count();
    println!(
        "gradient IRL ends below MO-IRL on {below} of {} fits",
        gradient.result.fits.len()
    );
    Ok(())
}
