//! Demonstrations: the dataset format on disk, motion-capture readers and writers, and the
//! pipeline from recordings to demonstrations on the model's time grid.
//!
//! - [`dataset`]: a folder with `manifest.toml` and trial files; [`Dataset::load`] validates
//!   it whole (every file parsed and checked) before anything is computed.
//! - [`csv_io`], [`mocap`]: joint and marker CSV, C3D and TRC files (readers check every value;
//!   writers for generators and tests).
//! - [`samples`]: the recorded samples ([`Recording`]) and their plausibility checks.
//! - [`kinematics`]: planar IK/FK of the shoulder–elbow arm, segment-length estimation.
//! - [`filter`], [`signal`]: zero-phase Butterworth filtering, differentiation, onset/offset
//!   detection, resampling.
//! - [`pipeline`]: recording → [`Demonstration`] (states at `T_d + 1` knots `dt` apart, with
//!   the subject's arm and target).
//!
//! Units are SI throughout (s, m, rad, rad/s, kg); the world frame is the study's: x forward
//! (towards the bar), y lateral, z up; angles follow the generated URDF (see [`kinematics`]).
//! Every error names the file, the line (or C3D frame) and the field at fault ([`DataError`]).
//!
//! A generator writes a dataset with the same types the loader reads:
//!
//! ```
//! use moirl::data::kinematics::{markers_from_joints, SegmentLengths};
//! use moirl::data::{
//!     write_trial, Dataset, JointSamples, Manifest, Recording, SubjectEntry, TrialEntry, TrialKind,
//! };
//! use moirl::dynamics::human_arm::Sex;
//!
//! let dir = std::env::temp_dir().join(format!("moirl-doc-dataset-{}", std::process::id()));
//! let lengths = SegmentLengths { upper_arm: 0.3, forearm: 0.26, hand: 0.18 };
//! // A smooth reach at 100 Hz with rest before and after (q in rad).
//! let time: Vec<f64> = (0..150).map(|i| i as f64 * 0.01).collect();
//! let q: Vec<[f64; 2]> = time
//!     .iter()
//!     .map(|&t| {
//!         let s = ((t - 0.3) / 0.8).clamp(0.0, 1.0);
//!         let s = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
//!         [0.2 + 0.7 * s, 1.6 - 0.9 * s]
//!     })
//!     .collect();
//! let markers = markers_from_joints(&time, &q, &lengths, [0.0, 0.0, 1.2]);
//! let mut manifest = Manifest::default();
//! manifest.subjects.push(SubjectEntry {
//!     id: "S01".into(),
//!     sex: Some(Sex::Male),
//!     body_mass: Some(70.0),
//!     upper_arm: None, // estimated from the markers
//!     forearm: None,
//!     hand: None,
//!     target: None, // 0.85 × arm length
//! });
//! for (trial, kind, rec) in [
//!     (1, TrialKind::Joints, Recording::Joints(JointSamples { time: time.clone(), q: q.iter().map(|q| q.to_vec()).collect(), v: None })),
//!     (2, TrialKind::Markers, Recording::Markers(markers)),
//! ] {
//!     let entry = TrialEntry {
//!         subject: "S01".into(),
//!         posture: "P1".into(),
//!         trial,
//!         file: format!("S01/P1_{trial:02}.csv"),
//!         kind,
//!         target: None, // the subject's target
//!     };
//!     write_trial(&dir, &entry, &rec, &manifest.markers).unwrap();
//!     manifest.trials.push(entry);
//! }
//! manifest.save(&dir).unwrap();
//!
//! let dataset = Dataset::load(&dir).unwrap();
//! assert!((dataset.subjects[0].arm.unwrap().upper_arm - 0.3).abs() < 1e-9);
//! let demos = dataset.demonstrations().unwrap();
//! assert_eq!(demos.len(), 2);
//! assert_eq!(demos[0].q.len(), demos[0].t_d() + 1);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

pub mod csv_io;
pub mod dataset;
pub mod error;
pub mod filter;
pub mod kinematics;
pub mod mocap;
pub mod pipeline;
pub mod samples;
pub mod signal;
pub mod simulate;

pub use csv_io::{
    read_joint_csv, read_marker_csv, read_marker_csv_with, write_joint_csv, write_marker_csv,
    write_marker_csv_with,
};
pub use dataset::{
    read_recording, write_trial, Anthropometrics, Dataset, LengthSource, Manifest, Subject,
    SubjectEntry, Trial, TrialEntry, TrialKind,
};
pub use error::{DataError, Location};
pub use filter::Butterworth;
pub use kinematics::{inverse_kinematics, planar_ik, SegmentLengths};
pub use mocap::{read_c3d, read_trc, write_c3d, write_trc, Axis, LengthUnit, MarkerConfig};
pub use pipeline::{process_recording, Demonstration, PipelineConfig, SpeedSignal};
pub use samples::{JointSamples, Marker, MarkerSamples, Recording};
pub use signal::{Interpolation, Movement};
pub use simulate::{simulate, SimulateOptions, SimulationConfig, SimulationSummary};
