//! Writing results whole or not at all: a temporary file in the target folder, then a rename.
//! Every file moirl writes (results, tables, figures) goes through here.

use std::io::Write;
use std::path::Path;

/// Writes `contents` to `path` atomically (temporary file + rename); errors name the path.
pub fn write_atomically(path: &Path, contents: &[u8]) -> Result<(), String> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "out".into());
    // Unique per process and per call, so parallel writers never share a temporary file.
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.tmp-{}-{n}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        std::fs::remove_file(&tmp).ok();
        return Err(format!("{}: {e}", path.display()));
    }
    Ok(())
}

/// Checks that `dir` may receive the output of `moirl <command>`, whose folders are marked by
/// the file `own` (e.g. `evaluation.json`): it is fine when `dir` does not exist, is empty, or
/// holds `own` (an earlier output of the same command, whose files are replaced), and, with
/// `force`, always; hidden entries (names starting with `.`) are not counted. Otherwise the
/// error names the folder, up to four of its entries and — when
/// it holds a run of `moirl learn` (`run.json`) — says so, and points to another `--out` or
/// `--force`.
pub fn check_output_dir(dir: &Path, own: &str, command: &str, force: bool) -> Result<(), String> {
    if force || dir.join(own).is_file() {
        return Ok(());
    }
    let entries: Vec<String> = match std::fs::read_dir(dir) {
        Ok(list) => {
            let mut names: Vec<String> = list
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().to_string())
                // hidden files (our temporary files among them) do not count: a shard that
                // starts while another writes run.json must not see a foreign folder
                .filter(|n| !n.starts_with('.'))
                .collect();
            names.sort();
            names
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(format!("{}: {e}", dir.display())),
    };
    if entries.is_empty() {
        return Ok(());
    }
    let what = if dir.join("run.json").is_file() {
        "holds a run of `moirl learn` (run.json)".to_string()
    } else {
        let mut shown: Vec<&str> = entries.iter().take(4).map(String::as_str).collect();
        if entries.len() > 4 {
            shown.push("…");
        }
        format!("is not empty ({})", shown.join(", "))
    };
    Err(format!(
        "--out {}: the folder {what} and is not an output of `moirl {command}` (no {own}); \
         choose another --out, or --force to write into it",
        dir.display()
    ))
}

/// Serde for an `f64` that may be NaN or infinite (a failed prediction's RMSE, a failed
/// merit): JSON has no such numbers, so a non-finite value is written as `null` and `null` is
/// read back as NaN. Use as `#[serde(with = "crate::output::non_finite_as_null")]`.
pub mod non_finite_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes a finite value as a number, anything else as `null`.
    pub fn serialize<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            serializer.serialize_f64(*value)
        } else {
            serializer.serialize_none()
        }
    }

    /// Reads a number, or `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
    }
}
