//! The robust MO-IRL variant (issue 13) against the study's literal one, on demonstrations the
//! DOC did not make exactly: reaches of a two-window schedule with a smooth drift added to the
//! angles (as a real joint-angle recording has), so that the full MO-IRL step seldom lowers
//! the merit.

mod common;
use common::*;
use moirl::irl::{
    Demonstration, IrlAlgorithm, IrlResult, IterationKind, MoIrl, MoIrlSettings, WindowChoice,
};
use moirl::ocp::{solver_by_name, OcpProblem, OcpSolver, SolveStatus};

const FEATURES: [&str; 7] = [
    "hand_velocity",
    "energy",
    "geodesic",
    "joint_acceleration",
    "torque_change",
    "joint_velocity",
    "torque",
];
const TRUE_WEIGHTS: [[f64; 7]; 2] = [
    [0.1, 0.0332, 0.422, 0.3, 0.00307, 0.221, 0.00449],
    [0.7, 0.0332, 0.1, 0.02, 0.006, 0.1, 0.00449],
];
const POSTURES: [[f64; 2]; 3] = [[0.0, 0.5], [0.4, 1.6], [-0.5, 1.2]];
const HORIZON: usize = 60;

fn problem(q0: [f64; 2], weights: &[Vec<f64>]) -> OcpProblem {
    arm_problem(&q0, &FEATURES, weights, HORIZON, true)
}

/// Demonstrations of [`TRUE_WEIGHTS`] from [`POSTURES`], with a drift of 0.5° … 1° per joint
/// (different per posture) on the angles and its derivative on the velocities.
fn demonstrations(solver: &dyn OcpSolver) -> Vec<Demonstration> {
    let truth: Vec<Vec<f64>> = TRUE_WEIGHTS.iter().map(|w| w.to_vec()).collect();
    POSTURES
        .iter()
        .enumerate()
        .map(|(d, q0)| {
            let sol = solver.solve(&problem(*q0, &truth), None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            let amp = (0.5 + 0.25 * d as f64).to_radians();
            let omega = std::f64::consts::PI / (HORIZON as f64 * 0.01);
            Demonstration {
                id: format!("P{}", d + 1),
                states: sol
                    .trajectory
                    .xs
                    .iter()
                    .enumerate()
                    .map(|(k, x)| {
                        let t = k as f64 * 0.01;
                        let mut s = x.rows(0, 4).into_owned();
                        s[0] += amp * (omega * t).sin();
                        s[1] -= amp * (omega * t).sin();
                        s[2] += amp * omega * (omega * t).cos();
                        s[3] -= amp * omega * (omega * t).cos();
                        s
                    })
                    .collect(),
            }
        })
        .collect()
}

fn fit(settings: MoIrlSettings, n_windows: usize, demos: &[Demonstration]) -> IrlResult {
    let solver = solver_by_name("ddp").unwrap();
    let mut problems: Vec<OcpProblem> = POSTURES
        .iter()
        .map(|q0| problem(*q0, &vec![vec![1.0; 7]; n_windows]))
        .collect();
    MoIrl { settings }
        .fit(demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap()
}

/// The merit of the last recorded iteration of the fit on every demonstration.
fn final_merit(r: &IrlResult) -> f64 {
    r.history
        .iter()
        .rev()
        .find(|h| !h.selection && h.accepted)
        .unwrap()
        .merit
}

#[test]
fn robust_fit_goes_on_where_the_literal_fit_stalls() {
    let solver = solver_by_name("ddp").unwrap();
    let demos = demonstrations(solver.as_ref());
    let literal = fit(MoIrlSettings::literal(), 4, &demos);
    let robust_settings = MoIrlSettings {
        window_choice: WindowChoice::Target,
        ..MoIrlSettings::robust()
    };
    let robust = fit(robust_settings, 4, &demos);
    let (m_lit, m_rob) = (final_merit(&literal), final_merit(&robust));
    eprintln!(
        "literal: merit {m_lit:.4e}, {} solves; robust: merit {m_rob:.4e}, {} solves",
        literal.ocp_solves, robust.ocp_solves
    );
    // coarse to fine: N_w = 1, 2, 4, never decreasing, ending at the target
    let windows: Vec<usize> = robust.history.iter().map(|h| h.n_windows).collect();
    assert_eq!(windows.first(), Some(&1));
    assert!(windows.windows(2).all(|p| p[0] <= p[1]), "{windows:?}");
    assert_eq!(robust.schedule.n_windows(), 4);
    // every accepted step lowers the merit, across stages too (refining is exact)
    for p in robust.history.windows(2) {
        if p[1].accepted && p[1].kind != IterationKind::Initial {
            assert!(p[1].merit < p[0].merit, "{p:?}");
        }
    }
    // refining to a multiple of the windows keeps every knot's weight: a later stage starts
    // from the previous stage's last predictions re-measured in its windows, without an OCP
    // solve (the counts are cumulative)
    let mut refined = 0;
    for p in robust.history.windows(2) {
        if p[1].kind == IterationKind::Initial && p[1].n_windows > p[0].n_windows {
            refined += 1;
            assert_eq!(p[1].ocp_solves, p[0].ocp_solves, "{p:?}");
        }
    }
    assert_eq!(refined, 2, "two refinements, 1 → 2 → 4");
    // the fallback took over at least once where the MO-IRL step was rejected
    assert!(robust
        .history
        .iter()
        .any(|h| h.kind == IterationKind::Fallback && h.accepted));
    // and the robust fit ends clearly below the literal one
    assert!(m_rob < 0.8 * m_lit, "robust {m_rob} vs literal {m_lit}");
    assert!(robust.schedule.windows.iter().flatten().all(|&w| w >= 0.0));
}

#[test]
fn window_choice_by_validation_is_deterministic_and_within_the_target() {
    let solver = solver_by_name("ddp").unwrap();
    let demos = demonstrations(solver.as_ref());
    let settings = MoIrlSettings {
        max_iterations: 4,
        ..MoIrlSettings::robust()
    };
    let a = fit(settings.clone(), 4, &demos);
    let b = fit(settings, 4, &demos);
    assert_eq!(a.schedule, b.schedule, "the same seed gives the same fit");
    let checks: Vec<_> = a
        .history
        .iter()
        .filter(|h| h.kind == IterationKind::Validation)
        .collect();
    // one held-out check per stage (N_w = 1, 2, 4)
    assert_eq!(
        checks.iter().map(|h| h.n_windows).collect::<Vec<_>>(),
        vec![1, 2, 4]
    );
    assert!(checks.iter().all(|h| h.selection));
    // the chosen N_w is the coarsest stage within 2 % of the lowest held-out merit
    let lowest = checks.iter().map(|h| h.merit).fold(f64::INFINITY, f64::min);
    let chosen = checks
        .iter()
        .find(|h| h.merit <= lowest * (1.0 + moirl::irl::moirl::VALIDATION_TIE))
        .unwrap();
    assert_eq!(a.schedule.n_windows(), chosen.n_windows);
    // and the fit on every demonstration runs coarse to fine up to it
    let final_windows: Vec<usize> = a
        .history
        .iter()
        .filter(|h| !h.selection)
        .map(|h| h.n_windows)
        .collect();
    assert_eq!(final_windows.first(), Some(&1));
    assert_eq!(final_windows.last(), Some(&chosen.n_windows));
    // the final fit runs on every demonstration after the selection
    let last = a.history.last().unwrap();
    assert!(!last.selection);
    assert!(last.ocp_solves == a.ocp_solves);
}
