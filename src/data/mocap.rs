//! Motion-capture files: C3D (read and written with the `c3dio` crate) and TRC (read here,
//! written with `c3dio`'s TRC writer), with configurable marker labels and laboratory axes.
//!
//! Conversions on reading, to the study's world frame in metres (as in a marker CSV file):
//! - lengths scale by the file's unit (C3D `POINT:UNITS`, TRC `Units`): `mm` → ×0.001,
//!   `cm` → ×0.01, `m` (or empty) → ×1; the result is then checked by
//!   [`check_marker_values`], so a file that says `m` but holds millimetres is reported;
//! - axes: the laboratory's `forward` and `up` axes (see [`MarkerConfig`]) become world x and
//!   z, and world `y = z × x` (right-handed), i.e. `p_world = (f·p, (u × f)·p, u·p)`;
//! - time: C3D frame `i` (0-based among the stored frames) is at `t = i / POINT:RATE`; TRC
//!   rows carry their own `Time`.
//!
//! A marker sample that is not reconstructed — a C3D point whose fourth word (cameras and
//! residual) is negative (the C3D convention for an invalid point; read from the file's bytes,
//! since `c3dio` keeps only the word's low byte), a non-finite coordinate, an empty TRC field —
//! is a gap and an error naming the file, the frame (C3D) or line (TRC) and the marker label.
//! A C3D file whose data section holds fewer frames than its header declares is truncated and
//! an error. Value errors name the file's column (`RSHO Y`: the laboratory axis).

use super::error::{DataError, Location};
use super::samples::{check_marker_values, check_time, Marker, MarkerSamples};
use c3dio::{C3d, C3dParseError, MarkerPoint, Trc};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A signed laboratory axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Axis {
    /// +x.
    #[serde(rename = "x", alias = "+x")]
    X,
    /// −x.
    #[serde(rename = "-x")]
    NegX,
    /// +y.
    #[serde(rename = "y", alias = "+y")]
    Y,
    /// −y.
    #[serde(rename = "-y")]
    NegY,
    /// +z.
    #[serde(rename = "z", alias = "+z")]
    Z,
    /// −z.
    #[serde(rename = "-z")]
    NegZ,
}

impl Axis {
    /// The unit vector of the axis in laboratory coordinates.
    pub fn vector(self) -> [f64; 3] {
        match self {
            Axis::X => [1.0, 0.0, 0.0],
            Axis::NegX => [-1.0, 0.0, 0.0],
            Axis::Y => [0.0, 1.0, 0.0],
            Axis::NegY => [0.0, -1.0, 0.0],
            Axis::Z => [0.0, 0.0, 1.0],
            Axis::NegZ => [0.0, 0.0, -1.0],
        }
    }

    /// Index of the axis (0 = x, 1 = y, 2 = z), ignoring the sign.
    pub fn index(self) -> usize {
        match self {
            Axis::X | Axis::NegX => 0,
            Axis::Y | Axis::NegY => 1,
            Axis::Z | Axis::NegZ => 2,
        }
    }

    /// The axis as the manifest writes it: `x`, `-x`, `y`, `-y`, `z`, `-z`.
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::NegX => "-x",
            Axis::Y => "y",
            Axis::NegY => "-y",
            Axis::Z => "z",
            Axis::NegZ => "-z",
        }
    }

    /// The signed axis along the unit vector `v` (one entry ±1, the others 0).
    fn of_vector(v: [f64; 3]) -> Axis {
        let i = (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0);
        match (i, v[i] >= 0.0) {
            (0, true) => Axis::X,
            (0, false) => Axis::NegX,
            (1, true) => Axis::Y,
            (1, false) => Axis::NegY,
            (2, true) => Axis::Z,
            _ => Axis::NegZ,
        }
    }
}

/// Largest angle (degrees) between an arm segment and the world's sagittal x–z plane at the
/// first and at the last sample of a marker recording (see [`check_sagittal_plane`]).
pub const MAX_OUT_OF_PLANE_DEG: f64 = 45.0;

/// How markers are found in marker files (the manifest's `[markers]` table), for every marker
/// format: marker CSV, C3D and TRC.
///
/// In C3D and TRC files labels match case-insensitively after trimming, and also match a label
/// with a subject prefix (`Subject01:RSHO` matches `RSHO`); in a marker CSV file the columns of a
/// marker are `<label>_x`, `<label>_y`, `<label>_z` (exactly, e.g. `RSHO_x`), its coordinates
/// along the laboratory's x, y and z axes. Defaults: labels `shoulder`, `elbow`, `wrist`,
/// `finger` (the finger marker is optional in the file), `forward = "x"`, `up = "z"` (the
/// laboratory frame is the world frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarkerConfig {
    /// Label of the shoulder marker.
    pub shoulder: String,
    /// Label of the elbow marker.
    pub elbow: String,
    /// Label of the wrist marker.
    pub wrist: String,
    /// Label of the fingertip marker (optional in the files).
    pub finger: String,
    /// The laboratory axis pointing forward (world +x, towards the bar).
    pub forward: Axis,
    /// The laboratory axis pointing up (world +z, against gravity).
    pub up: Axis,
}

impl Default for MarkerConfig {
    fn default() -> Self {
        MarkerConfig {
            shoulder: "shoulder".into(),
            elbow: "elbow".into(),
            wrist: "wrist".into(),
            finger: "finger".into(),
            forward: Axis::X,
            up: Axis::Z,
        }
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl MarkerConfig {
    /// The label configured for marker `m`.
    pub fn label(&self, m: Marker) -> &str {
        match m {
            Marker::Shoulder => &self.shoulder,
            Marker::Elbow => &self.elbow,
            Marker::Wrist => &self.wrist,
            Marker::Finger => &self.finger,
        }
    }

    /// Checks the settings: labels non-empty and distinct, `forward` and `up` on different
    /// axes. Returns `(field, reason)` on failure.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (i, m) in Marker::ALL.iter().enumerate() {
            let l = self.label(*m).trim();
            if l.is_empty() {
                return Err((m.name().into(), "empty marker label".into()));
            }
            for other in &Marker::ALL[..i] {
                if self.label(*other).trim().eq_ignore_ascii_case(l) {
                    return Err((
                        m.name().into(),
                        format!("label '{l}' is also the {} marker's label", other.name()),
                    ));
                }
            }
        }
        if self.forward.index() == self.up.index() {
            return Err((
                "up".into(),
                format!(
                    "forward ({:?}) and up ({:?}) must be different axes",
                    self.forward, self.up
                ),
            ));
        }
        Ok(())
    }

    /// The laboratory axis mapped to world y: `up × forward`.
    fn lateral(&self) -> [f64; 3] {
        cross(self.up.vector(), self.forward.vector())
    }

    /// The laboratory axis that becomes world axis `world` (0 = x forward, 1 = y lateral,
    /// 2 = z up): `forward`, `up × forward` or `up`.
    pub fn lab_axis(&self, world: usize) -> Axis {
        match world {
            0 => self.forward,
            1 => Axis::of_vector(self.lateral()),
            _ => self.up,
        }
    }

    /// Laboratory coordinates → world coordinates (x forward, y = z × x, z up).
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        [
            dot(self.forward.vector(), p),
            dot(self.lateral(), p),
            dot(self.up.vector(), p),
        ]
    }

    /// World coordinates → laboratory coordinates (the inverse of [`MarkerConfig::to_world`]).
    pub fn to_lab(&self, w: [f64; 3]) -> [f64; 3] {
        let (f, l, u) = (self.forward.vector(), self.lateral(), self.up.vector());
        [
            w[0] * f[0] + w[1] * l[0] + w[2] * u[0],
            w[0] * f[1] + w[1] * l[1] + w[2] * u[1],
            w[0] * f[2] + w[1] * l[2] + w[2] * u[2],
        ]
    }
}

/// A length unit of a motion-capture file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LengthUnit {
    /// Metres (`m`).
    Metre,
    /// Centimetres (`cm`).
    Centimetre,
    /// Millimetres (`mm`), the usual C3D unit.
    Millimetre,
}

impl LengthUnit {
    /// Metres per unit.
    pub fn metres(self) -> f64 {
        match self {
            LengthUnit::Metre => 1.0,
            LengthUnit::Centimetre => 0.01,
            LengthUnit::Millimetre => 0.001,
        }
    }

    /// The unit string written to files (`m`, `cm`, `mm`).
    pub fn symbol(self) -> &'static str {
        match self {
            LengthUnit::Metre => "m",
            LengthUnit::Centimetre => "cm",
            LengthUnit::Millimetre => "mm",
        }
    }

    /// Parses a unit string (case-insensitive, trimmed); an empty string is metres.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "" | "m" => Some(LengthUnit::Metre),
            "cm" => Some(LengthUnit::Centimetre),
            "mm" => Some(LengthUnit::Millimetre),
            _ => None,
        }
    }
}

/// Whether the file label `label` names `wanted` (trimmed, case-insensitive, optional
/// `prefix:`).
fn label_matches(label: &str, wanted: &str) -> bool {
    let l = label.trim();
    let w = wanted.trim();
    l.eq_ignore_ascii_case(w)
        || l.rsplit_once(':')
            .is_some_and(|(_, suffix)| suffix.trim().eq_ignore_ascii_case(w))
}

/// Column index of each marker among `labels` (`None` for an absent finger marker), or the
/// missing-marker error.
fn find_markers(
    labels: &[String],
    config: &MarkerConfig,
    file: &str,
) -> Result<[Option<usize>; 4], DataError> {
    let mut idx = [None; 4];
    for (k, m) in Marker::ALL.iter().enumerate() {
        idx[k] = labels
            .iter()
            .position(|l| label_matches(l, config.label(*m)));
        if idx[k].is_none() && *m != Marker::Finger {
            let known: Vec<&str> = labels.iter().map(|l| l.trim()).collect();
            return Err(DataError::invalid(
                file,
                Location::File,
                config.label(*m),
                format!(
                    "missing marker: no label '{}' for the {} marker (labels in the file: {}; \
                     set [markers] {} = \"…\" in the manifest)",
                    config.label(*m),
                    m.name(),
                    known.join(", "),
                    m.name()
                ),
            ));
        }
    }
    Ok(idx)
}

/// Checks that the arm of a marker recording (world frame, m) lies in the sagittal x–z plane
/// that the planar inverse kinematics needs: at the first and at the last sample the angle
/// between each segment (shoulder→elbow, elbow→wrist) and that plane, `atan(|d_y| / |(d_x,
/// d_z)|)` with `d` the segment's vector, must not exceed [`MAX_OUT_OF_PLANE_DEG`]. A
/// recording whose laboratory axes are not the manifest's `[markers] forward` / `up` fails here
/// (an arm at rest or at the bar points along the wrong axis) with an error naming the file,
/// the sample's location, the axes in use and the laboratory axis the segment lies along.
pub fn check_sagittal_plane(
    samples: &MarkerSamples,
    config: &MarkerConfig,
    file: &str,
    locations: &[Location],
) -> Result<(), DataError> {
    let n = samples.len();
    if n == 0
        || [&samples.shoulder, &samples.elbow, &samples.wrist]
            .iter()
            .any(|m| m.len() != n)
    {
        return Ok(());
    }
    for (i, when) in [(0, "first"), (n - 1, "last")] {
        let segments = [
            (
                "upper arm (shoulder→elbow)",
                samples.shoulder[i],
                samples.elbow[i],
            ),
            ("forearm (elbow→wrist)", samples.elbow[i], samples.wrist[i]),
        ];
        for (name, from, to) in segments {
            let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
            let in_plane = d[0].hypot(d[2]);
            let angle = d[1].abs().atan2(in_plane).to_degrees();
            if angle <= MAX_OUT_OF_PLANE_DEG {
                continue;
            }
            // the laboratory axis the segment points along
            let along = config.to_lab(d);
            let k = (0..3)
                .max_by(|&a, &b| along[a].abs().total_cmp(&along[b].abs()))
                .unwrap_or(0);
            let axis = ["x", "y", "z"][k];
            return Err(DataError::invalid(
                file,
                locations.get(i).copied().unwrap_or(Location::File),
                "markers",
                format!(
                    "at the {when} sample the {name} lies {angle:.0}° out of the sagittal x–z \
                     plane ({:.3} m along world y, the laboratory's {} axis, against {in_plane:.3} m \
                     in the plane; at most {MAX_OUT_OF_PLANE_DEG}°): the planar arm must move in \
                     the x–z plane. The manifest's [markers] take the laboratory axes \
                     forward = \"{}\", up = \"{}\"; the {name} lies along the laboratory's \
                     {axis} axis here — set forward and up to the laboratory's axes",
                    d[1].abs(),
                    config.lab_axis(1).name(),
                    config.forward.name(),
                    config.up.name(),
                ),
            ));
        }
    }
    Ok(())
}

/// The file's column of a marker's world coordinate `axis` (0 forward, 1 lateral, 2 up): the
/// laboratory axis it is read from (`RSHO Y` with the laboratory's Y forward).
fn file_column(config: &MarkerConfig, label: &str, axis: usize) -> String {
    format!("{label} {}", ["X", "Y", "Z"][config.lab_axis(axis).index()])
}

/// Reads the shoulder, elbow, wrist (and, if labelled, finger) markers of a C3D file with
/// `c3dio`, converted to world coordinates in metres (see the module documentation) and
/// checked like a marker CSV file.
pub fn read_c3d(path: &Path, config: &MarkerConfig) -> Result<MarkerSamples, DataError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| DataError::read(&file, e))?;
    let malformed = |reason: String| DataError::invalid(&file, Location::File, "C3D", reason);
    // c3dio indexes into the byte stream; a truncated or corrupt file must not abort the load.
    let parsed = std::panic::catch_unwind(|| C3d::from_bytes(&bytes).map_err(Box::new))
        .map_err(|_| malformed("malformed C3D file (the parser failed)".into()))?;
    let c3d = parsed.map_err(|e| match *e {
        C3dParseError::ReadError(io) => DataError::read(&file, io),
        e => malformed(format!("not a readable C3D file: {e:?}")),
    })?;
    let points = &c3d.points;
    let (frames, cols) = points.size();
    let labels: Vec<String> = points.labels.iter().take(cols).cloned().collect();
    let idx = find_markers(&labels, config, &file)?;
    let units: String = points.units.iter().collect();
    let unit = LengthUnit::parse(units.trim_matches(char::from(0))).ok_or_else(|| {
        DataError::invalid(
            &file,
            Location::File,
            "POINT:UNITS",
            format!(
                "unknown length unit '{}' (expected mm, cm or m)",
                units.trim()
            ),
        )
    })?;
    let rate = f64::from(points.frame_rate);
    if !(rate.is_finite() && rate > 0.0) {
        return Err(DataError::invalid(
            &file,
            Location::File,
            "POINT:RATE",
            format!("frame rate {rate} Hz must be positive"),
        ));
    }
    let scale = unit.metres();
    let words = C3dPointWords::locate(&bytes, &c3d, cols).map_err(malformed)?;
    // c3dio reads as many frames as the data section holds whole
    let declared = usize::from(points.last_frame) + 1;
    let declared = declared.saturating_sub(usize::from(points.first_frame));
    if points.last_frame < u16::MAX && frames < declared {
        return Err(malformed(format!(
            "truncated: the header declares frames {}–{} ({declared}), the data section holds {frames}",
            points.first_frame, points.last_frame
        )));
    }
    let mut out: [Vec<[f64; 3]>; 4] = Default::default();
    for (k, m) in Marker::ALL.iter().enumerate() {
        let Some(c) = idx[k] else { continue };
        for i in 0..frames {
            let p: &MarkerPoint = &points.points[(i, c)];
            let xyz = [p[0], p[1], p[2]].map(f64::from);
            if words.invalid(&bytes, i, c) || xyz.iter().any(|x| !x.is_finite()) {
                return Err(DataError::invalid(
                    &file,
                    Location::Frame(i + 1),
                    config.label(*m),
                    format!(
                        "the {} marker is missing in this frame (not reconstructed: a negative \
                         residual word): a gap in the recording",
                        m.name(),
                    ),
                ));
            }
            out[k].push(config.to_world(xyz.map(|x| x * scale)));
        }
    }
    let [shoulder, elbow, wrist, finger] = out;
    let samples = MarkerSamples {
        time: (0..frames).map(|i| i as f64 / rate).collect(),
        shoulder,
        elbow,
        wrist,
        finger: idx[3].map(|_| finger),
    };
    let locations: Vec<Location> = (1..=frames).map(Location::Frame).collect();
    check_time(&samples.time, &locations, &file, "frames")?;
    check_marker_values(&samples, &locations, &file, &|m, a| {
        file_column(config, config.label(m), a)
    })?;
    check_sagittal_plane(&samples, config, &file, &locations)?;
    Ok(samples)
}

/// Where the points' fourth words (cameras and residual) lie in a C3D file's bytes. The C3D
/// specification marks a point invalid (not reconstructed) when that word is negative: an
/// int16, or in float files a float32 holding an integer. `c3dio` keeps only the word's low
/// byte as a signed residual, so it reads −256 (0xFF00) or 0x8000 as a residual of 0 (valid)
/// and a valid residual of 200 as −56 (invalid); the sign is read here from the bytes instead.
struct C3dPointWords {
    /// Byte offset of the data section (block `header[16..18]`, 512-byte blocks from 1).
    start: usize,
    /// Bytes per frame: the points' 4 words and the analog samples.
    frame_bytes: usize,
    /// Bytes per word: 4 in float files, 2 in integer files (a point is 4 words).
    word: usize,
    /// Offset, within the fourth word, of the byte that holds its sign bit (bit 7): its most
    /// significant byte (IEEE float and int16 little-endian on Intel, big-endian on SGI MIPS;
    /// DEC floats keep the sign in the word's second byte).
    sign_byte: usize,
}

impl C3dPointWords {
    /// The layout of the points of `c3d`, parsed from `bytes`, with `cols` points per frame.
    fn locate(bytes: &[u8], c3d: &C3d, cols: usize) -> Result<Self, String> {
        let byte = |i: usize| {
            bytes
                .get(i)
                .copied()
                .ok_or_else(|| format!("malformed C3D file (byte {i} is past its end)"))
        };
        let parameter_block = usize::from(byte(0)?);
        // the processor type is the fourth byte of the parameter section: 84 Intel, 85 DEC,
        // 86 SGI MIPS
        let processor = byte((parameter_block.max(1) - 1) * 512 + 3)?;
        let big_endian = processor == 0x56;
        let (lo, hi) = (byte(16)?, byte(17)?);
        let data_block = usize::from(if big_endian {
            u16::from_be_bytes([lo, hi])
        } else {
            u16::from_le_bytes([lo, hi])
        });
        let start = data_block.max(1).saturating_sub(1) * 512;
        let (word, sign_byte) = match c3d.points.format {
            c3dio::DataFormat::Float => (
                4,
                match processor {
                    0x55 => 1,
                    0x56 => 0,
                    _ => 3,
                },
            ),
            c3dio::DataFormat::Integer => (2, usize::from(!big_endian)),
        };
        let frame_bytes = (4 * cols + usize::from(c3d.analog.samples_per_frame)) * word;
        Ok(Self {
            start,
            frame_bytes,
            word,
            sign_byte,
        })
    }

    /// Byte offset of the fourth word of point `c` in frame `i` (both from 0).
    fn fourth_word(&self, i: usize, c: usize) -> usize {
        self.start + i * self.frame_bytes + (4 * c + 3) * self.word
    }

    /// Whether point `c` of frame `i` (from 0) is invalid: its fourth word is negative.
    fn invalid(&self, bytes: &[u8], i: usize, c: usize) -> bool {
        let at = self.fourth_word(i, c) + self.sign_byte;
        bytes.get(at).is_none_or(|b| b & 0x80 != 0)
    }
}

/// The `c3dio` structure holding `samples` (world frame, m) as a float-format C3D in
/// laboratory axes and `unit`, with `config`'s labels; a non-finite sample is written as an
/// invalid point (residual −1). The frame rate is `1 / median sampling interval`.
fn build_c3d(
    file: &str,
    samples: &MarkerSamples,
    config: &MarkerConfig,
    unit: LengthUnit,
) -> Result<(C3d, Vec<(usize, usize)>), DataError> {
    samples
        .check_lengths()
        .map_err(|reason| DataError::invalid(file, Location::File, "markers", reason))?;
    let rows: Vec<Location> = (1..=samples.len()).map(Location::Frame).collect();
    let h = check_time(&samples.time, &rows, file, "time")?;
    let markers: Vec<Marker> = Marker::ALL
        .into_iter()
        .filter(|m| samples.marker(*m).is_some())
        .collect();
    let n = samples.len();
    if n > usize::from(u16::MAX) {
        return Err(DataError::invalid(
            file,
            Location::File,
            "time",
            format!("{n} frames: a C3D header holds at most {}", u16::MAX),
        ));
    }
    let mut c3d = C3d::new();
    let mut gaps = Vec::new();
    for i in 0..n {
        let row: Vec<MarkerPoint> = markers
            .iter()
            .enumerate()
            .map(|(c, m)| {
                let lab = config
                    .to_lab(samples.marker(*m).expect("present")[i])
                    .map(|x| x / unit.metres());
                if lab.iter().all(|x| x.is_finite()) {
                    MarkerPoint::new(lab[0] as f32, lab[1] as f32, lab[2] as f32)
                } else {
                    gaps.push((i, c));
                    let mut invalid = MarkerPoint::new(0.0, 0.0, 0.0);
                    invalid.residual = -1.0;
                    invalid
                }
            })
            .collect();
        // `Points` dereferences to its frame × marker grid; the first row sets its width.
        c3d.points.push_row(row);
    }
    for g in [
        "POINT",
        "ANALOG",
        "FORCE_PLATFORM",
        "EVENT",
        "MANUFACTURER",
        "SEG",
        "TRIAL",
    ] {
        c3d.parameters.insert_group(g, String::new());
    }
    let pts = &mut c3d.points;
    pts.labels = markers
        .iter()
        .map(|m| config.label(*m).to_string())
        .collect();
    pts.descriptions = markers.iter().map(|m| m.name().to_string()).collect();
    let mut units = [' '; 4];
    for (k, ch) in unit.symbol().chars().enumerate() {
        units[k] = ch;
    }
    pts.units = units;
    pts.frame_rate = (1.0 / h) as f32;
    pts.scale_factor = 1.0;
    pts.first_frame = 1;
    pts.last_frame = n as u16;
    Ok((c3d, gaps))
}

/// Writes `samples` (world frame, m) as a C3D file with `c3dio`: float format, laboratory axes
/// and marker labels from `config`, lengths in `unit`, frame rate `1 / median interval` (the
/// times must be uniformly sampled, see [`check_time`]); a non-finite sample becomes an invalid
/// point (residual −1), so files with gaps can be made for tests. Coordinates are stored as
/// `f32`.
pub fn write_c3d(
    path: &Path,
    samples: &MarkerSamples,
    config: &MarkerConfig,
    unit: LengthUnit,
) -> Result<(), DataError> {
    let file = path.display().to_string();
    let (c3d, gaps) = build_c3d(&file, samples, config, unit)?;
    let write_error = |e: std::io::Error| DataError::write(&file, e);
    c3d.write_path(path.to_path_buf())
        .map_err(|e| write_error(std::io::Error::other(format!("{e:?}"))))?;
    if gaps.is_empty() {
        return Ok(());
    }
    // c3dio writes a residual of −1 as the float +255 (its cameras byte and the residual's
    // low byte as one int16): the gaps' fourth words are set to −1.0 here, as the
    // specification has them (float points, Intel byte order: what c3dio writes)
    let mut bytes = std::fs::read(path).map_err(write_error)?;
    let words = C3dPointWords::locate(&bytes, &c3d, c3d.points.size().1)
        .map_err(|e| write_error(std::io::Error::other(e)))?;
    for (i, c) in gaps {
        let at = words.fourth_word(i, c);
        let word = bytes.get_mut(at..at + 4).ok_or_else(|| {
            write_error(std::io::Error::other(format!(
                "frame {} is past the file's end",
                i + 1
            )))
        })?;
        word.copy_from_slice(&(-1.0f32).to_le_bytes());
    }
    std::fs::write(path, bytes).map_err(write_error)
}

/// Writes `samples` as a TRC file with `c3dio`'s writer (same conventions as [`write_c3d`];
/// its rows carry `Frame# = i + 1` and `Time = (i + 1) / rate`, and values as `f32`).
pub fn write_trc(
    path: &Path,
    samples: &MarkerSamples,
    config: &MarkerConfig,
    unit: LengthUnit,
) -> Result<(), DataError> {
    let file = path.display().to_string();
    let (c3d, gaps) = build_c3d(&file, samples, config, unit)?;
    let write_error = |e: std::io::Error| DataError::write(&file, e);
    Trc::from_c3d(&c3d)
        .write(path.to_path_buf())
        .map_err(|e| write_error(std::io::Error::other(format!("{e:?}"))))?;
    if gaps.is_empty() {
        return Ok(());
    }
    // c3dio writes an invalid point's coordinates (0, 0, 0), a valid marker at the origin to
    // any reader: the gaps' three fields are emptied here (frame i's row is the data row
    // whose Frame# is i + 1; its fields are Frame#, Time, then x, y, z per marker)
    let text = std::fs::read_to_string(path).map_err(write_error)?;
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for (i, c) in gaps {
        let frame = (i + 1).to_string();
        let line = lines
            .iter_mut()
            .skip(5)
            .find(|l| l.split('\t').next() == Some(frame.as_str()))
            .ok_or_else(|| {
                write_error(std::io::Error::other(format!("no row of frame {frame}")))
            })?;
        let mut fields: Vec<&str> = line.split('\t').collect();
        for f in fields.iter_mut().skip(2 + 3 * c).take(3) {
            *f = "";
        }
        *line = fields.join("\t");
    }
    let mut out = lines.join("\n");
    if text.ends_with('\n') {
        out.push('\n');
    }
    std::fs::write(path, out).map_err(write_error)
}

/// Reads a TRC file (tab-separated text: `PathFileType` line, a line of header keys and one of
/// their values — `DataRate`, `Units` among them — a line `Frame#, Time, label, , , label, …`,
/// a line of `X1 Y1 Z1 …`, then one row per frame: frame number, time (s), then x, y, z of each
/// marker). Blank lines are skipped. Markers are found by `config`'s labels and converted as
/// [`read_c3d`] does; an empty field is a gap.
pub fn read_trc(path: &Path, config: &MarkerConfig) -> Result<MarkerSamples, DataError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::read(&file, e))?;
    // a byte-order mark (spreadsheet exports write one) is not part of the first line
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let lines: Vec<&str> = text.lines().collect();
    let bad = |line: usize, field: &str, reason: String| {
        DataError::invalid(&file, Location::Line(line), field, reason)
    };
    let split = |s: &str| -> Vec<String> {
        s.trim_end_matches(['\t', '\r', '\n', ' '])
            .split('\t')
            .map(|f| f.trim().to_string())
            .collect()
    };
    if lines.len() < 5 || !lines[0].trim_start().starts_with("PathFileType") {
        return Err(bad(
            1,
            "PathFileType",
            "not a TRC file (expected a 'PathFileType' line and four more header lines)".into(),
        ));
    }
    let keys = split(lines[1]);
    let values = split(lines[2]);
    let value = |key: &str| -> Option<String> {
        keys.iter()
            .position(|k| k.eq_ignore_ascii_case(key))
            .and_then(|i| values.get(i).cloned())
    };
    let units = value("Units").unwrap_or_default();
    let unit = LengthUnit::parse(&units).ok_or_else(|| {
        bad(
            3,
            "Units",
            format!("unknown length unit '{units}' (expected mm, cm or m)"),
        )
    })?;
    let names_row = split(lines[3]);
    if names_row.len() < 2
        || !names_row[0].eq_ignore_ascii_case("Frame#")
        || !names_row[1].eq_ignore_ascii_case("Time")
    {
        return Err(bad(
            4,
            "Frame#",
            "expected the marker-name line 'Frame#<TAB>Time<TAB>label…'".into(),
        ));
    }
    let labels: Vec<String> = names_row[2..].iter().step_by(3).cloned().collect();
    let idx = find_markers(&labels, config, &file)?;
    let scale = unit.metres();
    let mut time = Vec::new();
    let mut rows = Vec::new();
    let mut out: [Vec<[f64; 3]>; 4] = Default::default();
    for (l, raw) in lines.iter().enumerate().skip(5) {
        let line = l + 1;
        if raw.trim().is_empty() {
            continue;
        }
        let fields = split(raw);
        let num = |j: usize, field: &str| -> Result<f64, DataError> {
            let s = fields.get(j).map(String::as_str).unwrap_or("");
            if s.is_empty() {
                return Err(bad(
                    line,
                    field,
                    "empty value (missing marker sample: a gap in the recording)".into(),
                ));
            }
            let x: f64 = s
                .parse()
                .map_err(|_| bad(line, field, format!("'{s}' is not a number")))?;
            if !x.is_finite() {
                return Err(bad(
                    line,
                    field,
                    format!("{x} is not a finite number (missing marker sample)"),
                ));
            }
            Ok(x)
        };
        time.push(num(1, "Time")?);
        for k in 0..Marker::ALL.len() {
            let Some(c) = idx[k] else { continue };
            let mut p = [0.0; 3];
            for (a, pa) in p.iter_mut().enumerate() {
                let field = format!("{} {}", labels[c], ["X", "Y", "Z"][a]);
                *pa = num(2 + 3 * c + a, &field)? * scale;
            }
            out[k].push(config.to_world(p));
        }
        rows.push(Location::Line(line));
    }
    let [shoulder, elbow, wrist, finger] = out;
    let samples = MarkerSamples {
        time,
        shoulder,
        elbow,
        wrist,
        finger: idx[3].map(|_| finger),
    };
    check_time(&samples.time, &rows, &file, "Time")?;
    check_marker_values(&samples, &rows, &file, &|m, a| {
        file_column(config, config.label(m), a)
    })?;
    check_sagittal_plane(&samples, config, &file, &rows)?;
    Ok(samples)
}
