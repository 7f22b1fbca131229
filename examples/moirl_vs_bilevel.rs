//! MO-IRL against the bilevel baseline from code: simulate a small Berret-protocol dataset,
//! plan the SDPI fits (one per subject, one demonstration per posture), run both algorithms on
//! the same demonstrations, and print the comparison (final merit, RMSE, OCP solves, wall time);
//! the merit-against-solves curves go to `moirl-out/compare/curves.csv`.
//!
//! Run: `cargo run --release --example moirl_vs_bilevel`

use moirl::data::simulate::{simulate, SimulateOptions, SimulationConfig};
use moirl::data::Dataset;
use moirl::ocp::solver_by_name;
use moirl::study::{self, Protocol, StudySettings};
use std::collections::BTreeMap;
use std::sync::Arc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::Path::new("moirl-out/compare");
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
        ..Default::default()
    };
    let cases = study::plan(Protocol::Sdpi, &demos, &base);
    let runs = study::compare_algorithms(&cases, &demos, &models, &base, solver.as_ref(), &());
    let refs: Vec<_> = runs.iter().map(|r| (r.name, &r.result, r.wall_s)).collect();
    let (table, curves) = study::compare_report(&refs);
    std::fs::write(out.join("curves.csv"), curves)?;
    println!("{table}");
    Ok(())
}
