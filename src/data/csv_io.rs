//! The joint and marker CSV formats: readers that check every value, and writers.
//!
//! - Joint CSV: header `time,q1,q2` (s, rad), optionally followed by `v1,v2` (rad/s).
//! - Marker CSV: header `time,shoulder_x,shoulder_y,shoulder_z,elbow_x,elbow_y,elbow_z,
//!   wrist_x,wrist_y,wrist_z` (s, m), optionally `finger_x,finger_y,finger_z`. With a
//!   [`MarkerConfig`] (the manifest's `[markers]`), the columns are `<label>_x, <label>_y,
//!   <label>_z` with its labels (`RSHO_x, …`) and the coordinates are along the laboratory's
//!   axes, turned into the world frame (x forward, y lateral, z up) by
//!   [`MarkerConfig::to_world`]; the default configuration is the world frame itself with the
//!   labels `shoulder`, `elbow`, `wrist`, `finger`.
//!
//! Columns are found by name (any order); every column of the format must be there, optional
//! groups entirely or not at all, and no other column is allowed. Fields are trimmed; lines
//! starting with `#` are comments. One row per sample; an empty field is a missing sample and,
//! like `NaN` or a non-number, an error naming the file, line and column. The times are checked
//! by [`check_time`] (strictly increasing, no gaps), the values for plausibility
//! ([`check_joint_values`], [`check_marker_values`]: degrees, millimetres).

use super::error::{DataError, Location};
use super::mocap::{check_sagittal_plane, Axis, MarkerConfig};
use super::samples::{
    check_joint_values, check_marker_values, check_time, JointSamples, Marker, MarkerSamples,
};
use std::fs::File;
use std::io::Write;
use std::path::Path;

/// Columns of the joint CSV format, required then optional.
pub const JOINT_COLUMNS: [&str; 5] = ["time", "q1", "q2", "v1", "v2"];

/// The column of marker `m`'s coordinate `axis` (0 = x, 1 = y, 2 = z) in a marker CSV file,
/// e.g. `elbow_z`.
pub fn marker_column(m: Marker, axis: usize) -> String {
    format!("{}_{}", m.name(), ["x", "y", "z"][axis])
}

/// The column of marker `m`'s coordinate along the laboratory axis `lab_axis` (0 = x, 1 = y,
/// 2 = z) in a marker CSV file read with `config`: `<label>_<axis>`, e.g. `RELB_z`.
pub fn labelled_marker_column(config: &MarkerConfig, m: Marker, lab_axis: usize) -> String {
    format!("{}_{}", config.label(m).trim(), ["x", "y", "z"][lab_axis])
}

/// A parsed numeric table: columns by header position, and the location of every row.
struct Table {
    header: Vec<String>,
    columns: Vec<Vec<f64>>,
    rows: Vec<Location>,
}

impl Table {
    fn column(&self, name: &str) -> Option<&[f64]> {
        self.header
            .iter()
            .position(|h| h == name)
            .map(|i| self.columns[i].as_slice())
    }
}

fn csv_error(file: &str, e: &csv::Error) -> DataError {
    let location = e
        .position()
        .map(|p| Location::Line(p.line() as usize))
        .unwrap_or(Location::File);
    let reason = match e.kind() {
        csv::ErrorKind::UnequalLengths {
            expected_len, len, ..
        } => format!("row has {len} fields, the header has {expected_len}"),
        _ => e.to_string(),
    };
    DataError::invalid(file, location, "row", reason)
}

/// A header check: `(field, reason)` for a header it rejects.
type HeaderCheck<'a> = &'a dyn Fn(&[String]) -> Result<(), (String, String)>;

/// Reads a numeric CSV table whose header `check_header` accepts; `expected` shows a valid
/// header in the error for a file without one.
fn read_table(path: &Path, expected: &str, check_header: HeaderCheck) -> Result<Table, DataError> {
    let file = path.display().to_string();
    let f = File::open(path).map_err(|e| DataError::read(&file, e))?;
    // fields are trimmed here (`str::trim`, as `csv::Trim::All` does) rather than by the
    // reader, which would rebuild every record
    let mut reader = csv::ReaderBuilder::new().comment(Some(b'#')).from_reader(f);
    let header_record = reader.headers().map_err(|e| csv_error(&file, &e))?;
    let header_line = header_record
        .position()
        .map_or(1, |p| p.line().max(1) as usize);
    let header: Vec<String> = header_record.iter().map(|h| h.trim().to_string()).collect();
    if header.iter().all(|h| h.is_empty()) {
        return Err(DataError::invalid(
            &file,
            Location::Line(1),
            "header",
            "empty file: expected a header line naming the columns",
        ));
    }
    if header.iter().all(|h| h.parse::<f64>().is_ok()) {
        return Err(DataError::invalid(
            &file,
            Location::Line(header_line),
            "header",
            format!(
                "no header line: the first line holds numbers ({}), where the column names are expected (e.g. {expected})",
                header.join(",")
            ),
        ));
    }
    for (i, h) in header.iter().enumerate() {
        if header[..i].contains(h) {
            return Err(DataError::invalid(
                &file,
                Location::Line(header_line),
                h.as_str(),
                "duplicate column",
            ));
        }
    }
    check_header(&header).map_err(|(field, reason)| {
        DataError::invalid(&file, Location::Line(header_line), field, reason)
    })?;
    let mut columns = vec![Vec::new(); header.len()];
    let mut rows = Vec::new();
    // one record, reused for every row
    let mut record = csv::StringRecord::new();
    while reader
        .read_record(&mut record)
        .map_err(|e| csv_error(&file, &e))?
    {
        let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
        let loc = Location::Line(line);
        for (j, field) in record.iter().enumerate() {
            let field = field.trim();
            let name = header[j].as_str();
            if field.is_empty() {
                return Err(DataError::invalid(
                    &file,
                    loc,
                    name,
                    "empty value (missing sample)",
                ));
            }
            let x: f64 = field.parse().map_err(|_| {
                DataError::invalid(&file, loc, name, format!("'{field}' is not a number"))
            })?;
            if !x.is_finite() {
                return Err(DataError::invalid(
                    &file,
                    loc,
                    name,
                    format!("{x} is not a finite number (missing or invalid sample)"),
                ));
            }
            columns[j].push(x);
        }
        rows.push(loc);
    }
    Ok(Table {
        header,
        columns,
        rows,
    })
}

/// Checks that `header` names no column outside `required` and the optional groups.
fn check_unknown(
    header: &[String],
    required: &[String],
    optional_groups: &[Vec<String>],
    format: &str,
) -> Result<(), (String, String)> {
    for h in header {
        let known = required.contains(h) || optional_groups.iter().any(|g| g.contains(h));
        if !known {
            let mut all: Vec<String> = required.to_vec();
            for g in optional_groups {
                all.extend(g.iter().map(|c| format!("[{c}]")));
            }
            return Err((
                h.clone(),
                format!(
                    "unexpected column (a {format} has the columns {})",
                    all.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that `header` holds exactly the `required` columns and, for each optional group,
/// all of its columns or none.
fn check_columns(
    header: &[String],
    required: &[String],
    optional_groups: &[Vec<String>],
    format: &str,
) -> Result<(), (String, String)> {
    check_unknown(header, required, optional_groups, format)?;
    for r in required {
        if !header.contains(r) {
            return Err((
                r.clone(),
                format!("missing column (required in a {format})"),
            ));
        }
    }
    for g in optional_groups {
        let present = g.iter().filter(|c| header.contains(c)).count();
        if present > 0 && present < g.len() {
            let missing = g.iter().find(|c| !header.contains(c)).expect("one missing");
            return Err((
                missing.clone(),
                format!(
                    "missing column: the optional columns {} come together",
                    g.join(", ")
                ),
            ));
        }
    }
    Ok(())
}

/// Reads a joint CSV file (see the module documentation) and checks it: times by
/// [`check_time`], angles and velocities by [`check_joint_values`].
pub fn read_joint_csv(path: &Path) -> Result<JointSamples, DataError> {
    let file = path.display().to_string();
    let table = read_table(
        path,
        "time,q1,q2 or time,q1,q2,v1,v2; with n joints time,q1…qn[,v1…vn]",
        &|h| {
            let n = joint_count(h);
            let names = |p: char| (1..=n).map(|j| format!("{p}{j}")).collect::<Vec<_>>();
            let mut required = vec!["time".to_string()];
            required.extend(names('q'));
            if n == 0 {
                return Err((
                    "q1".into(),
                    "missing column (required in a joint CSV file)".into(),
                ));
            }
            check_columns(h, &required, &[names('v')], "joint CSV file")
        },
    )?;
    let n = joint_count(&table.header);
    let col = |name: &str| table.column(name).expect("checked header");
    let time = col("time").to_vec();
    let rows = |p: char| -> Vec<Vec<f64>> {
        let cols: Vec<&[f64]> = (1..=n).map(|j| col(&format!("{p}{j}"))).collect();
        (0..time.len())
            .map(|i| cols.iter().map(|c| c[i]).collect())
            .collect()
    };
    let q = rows('q');
    let v = table.column("v1").map(|_| rows('v'));
    check_time(&time, &table.rows, &file, "time")?;
    let samples = JointSamples { time, q, v };
    check_joint_values(&samples, &table.rows, &file)?;
    check_velocities_match(&samples, &file)?;
    Ok(samples)
}

/// The number of joints of a joint CSV header: n for columns `q1…qn` (the largest `qj` with
/// every `q1…qj` present).
fn joint_count(header: &[String]) -> usize {
    (1..)
        .take_while(|j| header.iter().any(|h| *h == format!("q{j}")))
        .count()
}

/// Checks that a joint file's own velocities are those of its angles: for each joint `j`, the
/// running trapezoidal integral `∫_{t_0}^{t_i} v_j dt` must follow `q_j(t_i) − q_j(t_0)`
/// within `max(0.5 · max_i |q_j(t_i) − q_j(t_0)|, 0.05 rad)` at every sample (robust to noise
/// in either; velocities of zeros beside a moving angle, or of another joint, fail).
fn check_velocities_match(samples: &JointSamples, file: &str) -> Result<(), DataError> {
    let Some(v) = &samples.v else { return Ok(()) };
    let (t, q) = (&samples.time, &samples.q);
    for j in 0..q.first().map_or(0, |r| r.len()) {
        let (mut integral, mut span, mut worst) = (0.0_f64, 0.0_f64, 0.0_f64);
        for i in 1..t.len().min(q.len()).min(v.len()) {
            integral += 0.5 * (v[i - 1][j] + v[i][j]) * (t[i] - t[i - 1]);
            let moved = q[i][j] - q[0][j];
            span = span.max(moved.abs());
            worst = worst.max((integral - moved).abs());
        }
        let tolerance = (0.5 * span).max(0.05);
        if worst > tolerance {
            return Err(DataError::invalid(
                file,
                Location::File,
                format!("v{}", j + 1),
                format!(
                    "v{0} contradicts q{0}: q{0} moves up to {span:.3} rad from its first sample, \
                     but the integral of v{0} departs from it by up to {worst:.3} rad (more than \
                     {tolerance:.3} rad): v1, v2 must be the velocities of q1, q2 in rad/s (or \
                     leave the v columns out: they are then computed from q)",
                    j + 1
                ),
            ));
        }
    }
    Ok(())
}

/// Reads a marker CSV file in the world frame with the default column names (see the module
/// documentation): [`read_marker_csv_with`] and [`MarkerConfig::default`].
pub fn read_marker_csv(path: &Path) -> Result<MarkerSamples, DataError> {
    read_marker_csv_with(path, &MarkerConfig::default())
}

/// Reads a marker CSV file whose columns carry `config`'s labels and whose coordinates are
/// along the laboratory axes of `config` (see the module documentation), converted to the
/// world frame, and checks it: times by [`check_time`], positions by [`check_marker_values`]
/// (errors name the file's own columns) and the arm's plane by [`check_sagittal_plane`].
pub fn read_marker_csv_with(
    path: &Path,
    config: &MarkerConfig,
) -> Result<MarkerSamples, DataError> {
    let file = path.display().to_string();
    let group = |m: Marker| {
        (0..3)
            .map(|a| labelled_marker_column(config, m, a))
            .collect::<Vec<_>>()
    };
    let mut required = vec!["time".to_string()];
    for m in Marker::REQUIRED {
        required.extend(group(m));
    }
    let optional = vec![group(Marker::Finger)];
    let relabelled = *config != MarkerConfig::default();
    let expected = required.join(",");
    let table = read_table(path, &expected, &|h| {
        check_unknown(h, &required, &optional, "marker CSV file")?;
        // Marker by marker: all three columns absent is a missing marker, some a missing column.
        for m in Marker::REQUIRED {
            let cols = group(m);
            let missing: Vec<&String> = cols.iter().filter(|c| !h.contains(c)).collect();
            if missing.len() == cols.len() {
                let hint = if relabelled {
                    format!(
                        "; the manifest's [markers] {} = \"{}\" names them",
                        m.name(),
                        config.label(m)
                    )
                } else {
                    String::new()
                };
                return Err((
                    m.name().to_string(),
                    format!(
                        "missing marker (its columns {} are absent{hint})",
                        cols.join(", ")
                    ),
                ));
            }
            if let Some(c) = missing.first() {
                return Err((
                    c.to_string(),
                    format!("missing column (the {} marker needs x, y and z)", m.name()),
                ));
            }
        }
        check_columns(h, &required, &optional, "marker CSV file")
    })?;
    let col = |name: &str| table.column(name).expect("checked header");
    let points = |m: Marker| -> Option<Vec<[f64; 3]>> {
        let c: Vec<&[f64]> = (0..3)
            .map(|a| table.column(&labelled_marker_column(config, m, a)))
            .collect::<Option<_>>()?;
        Some(
            (0..c[0].len())
                .map(|i| config.to_world([c[0][i], c[1][i], c[2][i]]))
                .collect(),
        )
    };
    let samples = MarkerSamples {
        time: col("time").to_vec(),
        shoulder: points(Marker::Shoulder).expect("checked header"),
        elbow: points(Marker::Elbow).expect("checked header"),
        wrist: points(Marker::Wrist).expect("checked header"),
        finger: points(Marker::Finger),
    };
    check_time(&samples.time, &table.rows, &file, "time")?;
    // world axis a is the file's column of the laboratory axis mapped to it
    check_marker_values(&samples, &table.rows, &file, &|m, a| {
        labelled_marker_column(config, m, config.lab_axis(a).index())
    })?;
    check_sagittal_plane(&samples, config, &file, &table.rows)?;
    Ok(samples)
}

fn write_rows(path: &Path, header: &[String], rows: &[Vec<f64>]) -> Result<(), DataError> {
    let file = path.display().to_string();
    let to_io = |e: csv::Error| match e.into_kind() {
        csv::ErrorKind::Io(io) => DataError::write(&file, io),
        other => DataError::write(&file, std::io::Error::other(format!("{other:?}"))),
    };
    let f = File::create(path).map_err(|e| DataError::write(&file, e))?;
    let mut w = csv::Writer::from_writer(f);
    w.write_record(header).map_err(to_io)?;
    for r in rows {
        // `Display` of f64 is the shortest string that reads back to the same value.
        w.write_record(r.iter().map(|x| x.to_string()))
            .map_err(to_io)?;
    }
    let mut f = w
        .into_inner()
        .map_err(|e| DataError::write(&file, std::io::Error::other(e.to_string())))?;
    f.flush().map_err(|e| DataError::write(&file, e))
}

/// Writes `samples` as a joint CSV file (`time,q1,q2[,v1,v2]`), numbers with round-trip
/// precision. Errors when the columns have different lengths.
pub fn write_joint_csv(path: &Path, samples: &JointSamples) -> Result<(), DataError> {
    let file = path.display().to_string();
    let n = samples.time.len();
    if samples.q.len() != n || samples.v.as_ref().is_some_and(|v| v.len() != n) {
        return Err(DataError::invalid(
            &file,
            Location::File,
            "q",
            format!("q and v must have one row per time sample ({n})"),
        ));
    }
    let nq = samples.q.first().map_or(0, |r| r.len());
    if let Some(i) = samples.q.iter().position(|r| r.len() != nq) {
        return Err(DataError::invalid(
            &file,
            Location::File,
            "q",
            format!("row {i} has {} joints, row 0 has {nq}", samples.q[i].len()),
        ));
    }
    if let Some(i) = samples
        .v
        .as_ref()
        .and_then(|v| v.iter().position(|r| r.len() != nq))
    {
        return Err(DataError::invalid(
            &file,
            Location::File,
            "v",
            format!("row {i} does not have the {nq} joints of q"),
        ));
    }
    let mut header = vec!["time".to_string()];
    header.extend((1..=nq).map(|j| format!("q{j}")));
    if samples.v.is_some() {
        header.extend((1..=nq).map(|j| format!("v{j}")));
    }
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut r = vec![samples.time[i]];
            r.extend_from_slice(&samples.q[i]);
            if let Some(v) = &samples.v {
                r.extend_from_slice(&v[i]);
            }
            r
        })
        .collect();
    write_rows(path, &header, &rows)
}

/// Writes `samples` as a marker CSV file (`time,shoulder_x,…,wrist_z[,finger_x,…]`) in the
/// world frame: [`write_marker_csv_with`] and [`MarkerConfig::default`].
pub fn write_marker_csv(path: &Path, samples: &MarkerSamples) -> Result<(), DataError> {
    write_marker_csv_with(path, samples, &MarkerConfig::default())
}

/// Writes `samples` (world frame, m) as a marker CSV file with `config`'s labels
/// (`<label>_x,…`) and laboratory axes ([`MarkerConfig::to_lab`]), numbers with round-trip
/// precision, so that [`read_marker_csv_with`] with the same `config` reads them back. Errors
/// when the columns have different lengths.
pub fn write_marker_csv_with(
    path: &Path,
    samples: &MarkerSamples,
    config: &MarkerConfig,
) -> Result<(), DataError> {
    let file = path.display().to_string();
    samples
        .check_lengths()
        .map_err(|reason| DataError::invalid(&file, Location::File, "markers", reason))?;
    let markers: Vec<Marker> = Marker::ALL
        .into_iter()
        .filter(|m| samples.marker(*m).is_some())
        .collect();
    let mut header = vec!["time".to_string()];
    for m in &markers {
        header.extend((0..3).map(|a| labelled_marker_column(config, *m, a)));
    }
    let identity = config.forward == Axis::X && config.up == Axis::Z;
    let rows: Vec<Vec<f64>> = (0..samples.len())
        .map(|i| {
            let mut r = vec![samples.time[i]];
            for m in &markers {
                let w = samples.marker(*m).expect("present")[i];
                // the default axes write the values exactly as given
                r.extend_from_slice(&if identity { w } else { config.to_lab(w) });
            }
            r
        })
        .collect();
    write_rows(path, &header, &rows)
}
