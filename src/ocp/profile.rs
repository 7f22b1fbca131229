//! Wall-time profile of a solve by phase, for the benchmarks (`examples/bench_ocp`): where a
//! DDP or an SQP iteration spends its time. Collecting it costs two `Instant::now()` per phase
//! of an iteration; a solve without a profile collects nothing.

use std::time::{Duration, Instant};

/// Accumulated wall time per named phase of one or more solves, in the order the phases were
/// first met; `total` is the whole solve (set-up, iterations and the final KKT check).
#[derive(Clone, Debug, Default)]
pub struct SolveProfile {
    /// `(phase, accumulated time, number of times it ran)`.
    pub phases: Vec<(&'static str, Duration, usize)>,
    /// Wall time of the whole solve(s).
    pub total: Duration,
    /// Iterations of the solve(s).
    pub iterations: usize,
}

impl SolveProfile {
    /// Adds `elapsed` to `phase` (created on first use).
    pub fn add(&mut self, phase: &'static str, elapsed: Duration) {
        match self.phases.iter_mut().find(|(p, _, _)| *p == phase) {
            Some(entry) => {
                entry.1 += elapsed;
                entry.2 += 1;
            }
            None => self.phases.push((phase, elapsed, 1)),
        }
    }

    /// Adds every phase, the total and the iterations of `other`.
    pub fn merge(&mut self, other: &SolveProfile) {
        for &(phase, elapsed, count) in &other.phases {
            match self.phases.iter_mut().find(|(p, _, _)| *p == phase) {
                Some(entry) => {
                    entry.1 += elapsed;
                    entry.2 += count;
                }
                None => self.phases.push((phase, elapsed, count)),
            }
        }
        self.total += other.total;
        self.iterations += other.iterations;
    }

    /// Time of the whole solve not attributed to a phase.
    pub fn unattributed(&self) -> Duration {
        let attributed: Duration = self.phases.iter().map(|p| p.1).sum();
        self.total.saturating_sub(attributed)
    }
}

/// An optional profile being collected: `start()` gives an `Instant` only when profiling, and
/// `stop(phase, start)` adds the time since then.
#[derive(Debug, Default)]
pub(crate) struct Profiler(pub(crate) Option<SolveProfile>);

impl Profiler {
    /// A profiler that collects (`on`) or does nothing.
    pub(crate) fn new(on: bool) -> Self {
        Self(on.then(SolveProfile::default))
    }

    #[inline]
    pub(crate) fn start(&self) -> Option<Instant> {
        self.0.as_ref().map(|_| Instant::now())
    }

    #[inline]
    pub(crate) fn stop(&mut self, phase: &'static str, start: Option<Instant>) {
        if let (Some(p), Some(t)) = (self.0.as_mut(), start) {
            p.add(phase, t.elapsed());
        }
    }
}
