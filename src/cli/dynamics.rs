//! `moirl dynamics`: rigid-body quantities of a URDF model at given samples, printed as JSON in
//! the format of the Pinocchio reference files (`tests/data/ur5_dynamics.json`): `joint_names`,
//! `frames`, and per sample `mass_matrix`, `rnea`, `aba`, `nle`, `gravity_torque`,
//! `frames.{name}.position` / `.linear_velocity` (world frame; velocity of the frame origin,
//! world-aligned), `daba_dq`, `daba_dv`, `daba_dtau` — matrices as lists of rows.

use super::CliResult;
use clap::Args;
use moirl::dynamics::{load_urdf, Data};
use nalgebra::DMatrix;
use serde::Deserialize;
use serde_json::{json, Map, Value};
use std::path::PathBuf;

/// Arguments of `moirl dynamics`.
#[derive(Args, Debug)]
pub struct DynamicsArgs {
    /// The URDF model.
    #[arg(long)]
    urdf: PathBuf,
    /// Comma-separated frame names whose position and velocity to report.
    #[arg(long, value_delimiter = ',', default_value = "")]
    frames: Vec<String>,
    /// JSON file `{"samples": [{"q": [...], "v": [...], "a": [...], "tau": [...]}]}`.
    #[arg(long)]
    input: PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Samples {
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct Sample {
    q: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    tau: Vec<f64>,
}

fn rows(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|r| json!(m.row(r).iter().collect::<Vec<_>>()))
            .collect(),
    )
}

/// Runs `moirl dynamics`: rigid-body quantities per sample, as JSON on stdout.
pub fn run(args: DynamicsArgs) -> CliResult {
    let model = load_urdf(&args.urdf)?;
    for w in &model.warnings {
        eprintln!("warning: {w}");
    }
    let frames: Vec<&String> = args.frames.iter().filter(|f| !f.is_empty()).collect();
    let frame_ids = frames
        .iter()
        .map(|f| model.frame_id(f).map_err(|e| format!("--frames: {e}")))
        .collect::<Result<Vec<_>, _>>()?;
    let input_name = args.input.display().to_string();
    let text = std::fs::read_to_string(&args.input).map_err(|e| format!("{input_name}: {e}"))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{input_name}: {e}"))?;
    if !value.is_object() {
        let found = match &value {
            serde_json::Value::Array(_) => "a list: wrap it as {\"samples\": [...]}",
            _ => "no object",
        };
        return Err(format!(
            "{input_name}: expected an object {{\"samples\": [{{\"q\": [...], \"v\": [...], \"a\": [...], \"tau\": [...]}}]}}, found {found}"
        )
        .into());
    }
    let input: Samples = serde_json::from_value(value).map_err(|e| format!("{input_name}: {e}"))?;
    let mut data = Data::<f64>::new(&model);
    let mut out = Vec::with_capacity(input.samples.len());
    for (i, s) in input.samples.iter().enumerate() {
        for (field, x) in [("q", &s.q), ("v", &s.v), ("a", &s.a), ("tau", &s.tau)] {
            model
                .check_vector(field, x)
                .map_err(|e| format!("{input_name}: samples[{i}]: {e}"))?;
        }
        let mass_matrix = rows(model.crba(&mut data, &s.q));
        let rnea = model.rnea(&mut data, &s.q, &s.v, &s.a).as_slice().to_vec();
        let mut frame_values = Map::new();
        for (name, &id) in frames.iter().zip(&frame_ids) {
            frame_values.insert(
                name.to_string(),
                json!({
                    "position": model.frame_position(&data, id).as_slice(),
                    "linear_velocity": model.frame_linear_velocity(&data, id).as_slice(),
                }),
            );
        }
        let nle = model
            .nonlinear_effects(&mut data, &s.q, &s.v)
            .as_slice()
            .to_vec();
        let gravity = model.gravity_torque(&mut data, &s.q).as_slice().to_vec();
        if !model.forward_dynamics_derivatives(&mut data, &s.q, &s.v, &s.tau) {
            return Err(
                format!("{input_name}: samples[{i}]: the mass matrix is singular at q").into(),
            );
        }
        out.push(json!({
            "q": s.q, "v": s.v, "a": s.a, "tau": s.tau,
            "mass_matrix": mass_matrix,
            "rnea": rnea,
            "aba": data.ddq.as_slice(),
            "nle": nle,
            "gravity_torque": gravity,
            "frames": frame_values,
            "daba_dq": rows(&data.da_dq),
            "daba_dv": rows(&data.da_dv),
            "daba_dtau": rows(&data.mass_inverse),
        }));
    }
    let doc = json!({
        "generator": concat!("moirl ", env!("CARGO_PKG_VERSION")),
        "urdf": args.urdf.file_name().map(|f| f.to_string_lossy().to_string()),
        "gravity": model.gravity.as_slice(),
        "joint_names": model.joint_names(),
        "frames": frames,
        "samples": out,
    });
    println!("{}", serde_json::to_string_pretty(&doc)?);
    Ok(())
}
