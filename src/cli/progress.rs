//! Progress of long commands on stderr: an indicatif bar when stderr is a terminal, plain lines
//! (about every 10 %, every item with `--verbose`) when it is a file or a pipe, nothing with
//! `--quiet`. Results go to files and stdout, never here.

use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// `--quiet`, `--verbose`, `--jobs`: flags every long command takes.
#[derive(Args, Debug, Clone, Copy)]
pub struct RunControl {
    /// No progress on stderr and no summary on stdout (errors and warnings are still printed).
    #[arg(long, short, conflicts_with = "verbose")]
    pub quiet: bool,
    /// One line per finished item and per IRL iteration on stderr.
    #[arg(long, short)]
    pub verbose: bool,
    /// Worker threads (default: one per core); results do not depend on it.
    #[arg(long, short)]
    pub jobs: Option<usize>,
}

impl RunControl {
    /// Sets the size of rayon's global pool (once per process).
    pub fn init_threads(&self) -> Result<(), String> {
        if let Some(n) = self.jobs {
            if n == 0 {
                return Err("--jobs: at least one worker thread is needed".into());
            }
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build_global()
                .map_err(|e| format!("--jobs: {e}"))?;
        }
        Ok(())
    }
}

/// A progress indicator over `total` items, shareable between worker threads.
pub struct Progress {
    bar: Option<ProgressBar>,
    label: String,
    total: usize,
    done: AtomicUsize,
    last_line: AtomicUsize,
    plain: bool,
    verbose: bool,
    start: Instant,
}

impl Progress {
    /// A bar (or plain lines) labelled `label` over `total` items.
    pub fn new(label: &str, total: usize, control: &RunControl) -> Self {
        let interactive = std::io::stderr().is_terminal();
        let bar = (!control.quiet && interactive).then(|| {
            let bar = ProgressBar::with_draw_target(
                Some(total as u64),
                ProgressDrawTarget::stderr_with_hz(4),
            );
            let style = ProgressStyle::with_template(
                "{prefix:>12.bold} [{bar:32.cyan/blue}] {pos}/{len} {elapsed_precise} (eta {eta}) {msg}",
            )
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style);
            bar.set_prefix(label.to_string());
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        });
        Self {
            bar,
            label: label.to_string(),
            total,
            done: AtomicUsize::new(0),
            last_line: AtomicUsize::new(0),
            plain: !control.quiet && !interactive,
            verbose: control.verbose && !control.quiet,
            start: Instant::now(),
        }
    }

    /// One more item finished; `what` describes it (shown with `--verbose`, and as the bar's
    /// message).
    pub fn inc(&self, what: &str) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(bar) = &self.bar {
            bar.inc(1);
            bar.set_message(what.to_string());
            if self.verbose && !what.is_empty() {
                bar.println(format!("{}: {what}", self.label));
            }
        } else if self.plain {
            let step = (self.total / 10).max(1);
            let last = self.last_line.load(Ordering::Relaxed);
            if self.verbose || done == self.total || done >= last + step {
                self.last_line.store(done, Ordering::Relaxed);
                // as the bar: the item just finished and the time left at the mean rate so far
                let detail = if what.is_empty() {
                    String::new()
                } else {
                    format!(" — {what}")
                };
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = if done < self.total {
                    let left = elapsed / done as f64 * (self.total - done) as f64;
                    format!(", eta {left:.0} s")
                } else {
                    String::new()
                };
                eprintln!(
                    "{}: {done}/{} ({elapsed:.0} s{eta}){detail}",
                    self.label, self.total,
                );
            }
        }
    }

    /// The bar's message (what is going on in a long item); nothing without a bar.
    pub fn message(&self, what: &str) {
        if let Some(bar) = &self.bar {
            bar.set_message(what.to_string());
        }
    }

    /// A detail line, shown only with `--verbose` (above the bar when there is one).
    pub fn detail(&self, line: &str) {
        if !self.verbose {
            return;
        }
        match &self.bar {
            Some(bar) => bar.println(format!("{}: {line}", self.label)),
            None => eprintln!("{}: {line}", self.label),
        }
    }

    /// A line that is always shown unless `--quiet`.
    pub fn note(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None if self.plain => eprintln!("{line}"),
            None => {}
        }
    }

    /// Ends the bar (leaves it on screen with the elapsed time).
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_with_message(format!(
                "done in {:.1} s",
                self.start.elapsed().as_secs_f64()
            ));
        }
    }
}
