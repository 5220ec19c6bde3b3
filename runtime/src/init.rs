//! Consistent initialization: `y`, `y'` and the discrete values at the start time.
//!
//! Contract: [`initialize`] finds every `y`, every `y'` of a differential unknown and the
//! discrete values at the start time: the scaled Newton of [`crate::newton`] on the residuals
//! and the initial equations with `initial()` true, alternated with the discrete equations
//! until the discrete values are stable. [`named`] turns Newton's worst rows into equations
//! with their source locations.

use hmcc_compiler::dae::VarRole;

use crate::error::{EquationResidual, SimError, SimErrorKind};
use crate::events::{update_discrete, DiscreteState, MAX_ITERATIONS};
use crate::model::Evaluator;
use crate::newton::{newton, Col};

/// Turns Newton's worst rows into equation residuals.
pub fn named(ev: &Evaluator, worst: &[(usize, f64)]) -> Vec<EquationResidual> {
    let m = ev.m;
    worst
        .iter()
        .map(|&(i, value)| {
            let info = if i < m.n {
                &m.residual_info[i]
            } else {
                &m.initial_info[i - m.n]
            };
            EquationResidual {
                text: info.text.clone(),
                loc: info.loc,
                value,
            }
        })
        .collect()
}

/// Finds consistent `y`, `y'` and discrete values at `t0`.
pub fn initialize(ev: &mut Evaluator, ds: &mut DiscreteState, t0: f64) -> Result<(), SimError> {
    let m = ev.m;
    let mut cols: Vec<Col> = (0..m.n).map(Col::Y).collect();
    cols.extend((0..m.n).filter(|&i| m.differential[i]).map(Col::Yp));
    let n_eq = m.n + m.init_out.len();
    if n_eq < cols.len() {
        let mentioned: Vec<usize> = m
            .dae
            .initial_equations
            .iter()
            .flat_map(|r| r.expr.vars())
            .collect();
        let missing: Vec<String> = m
            .dae
            .unknowns
            .iter()
            .filter(|u| u.differential && !mentioned.contains(&u.var))
            .map(|u| m.dae.variables[u.var].name.clone())
            .collect();
        return Err(SimError::new(
            SimErrorKind::Initialization,
            format!(
                "the initial system has {n_eq} equations for {} unknowns; no initial equation or fixed start value for: {}",
                cols.len(),
                if missing.is_empty() { "(undetermined)".to_string() } else { missing.join(", ") }
            ),
        )
        .at(t0));
    }
    let y: Vec<f64> = ev.y().to_vec();
    let yp = vec![0.0; m.n];
    ev.load(t0, &y, &yp);
    ds.start(ev);
    ev.set_initial(true);
    ev.set_event(true);
    let tol = ev.tolerances.clone();
    let mut result = Err(SimError::new(
        SimErrorKind::Initialization,
        format!("the discrete values did not settle in {MAX_ITERATIONS} iterations of the initialization"),
    )
    .at(t0));
    for _ in 0..MAX_ITERATIONS {
        if let Err(fail) = newton(ev, &cols, true, &tol) {
            let mut e = SimError::new(
                SimErrorKind::Initialization,
                format!("initialization failed: {}", fail.reason),
            )
            .at(t0);
            if let Some(&(row, x)) = fail.worst.first().filter(|w| !w.1.is_finite()) {
                if let Some((why, at)) = ev.explain_row(row) {
                    e.assertion = at;
                    e.message.push_str(&format!(
                        " ({} is {x}: {why})",
                        named(ev, &[(row, x)])[0].text
                    ));
                }
            }
            e.equations = named(ev, &fail.worst);
            result = Err(e);
            break;
        }
        match update_discrete(ev, ds, &[]) {
            Ok(changed) if changed.is_empty() => {
                result = Ok(());
                break;
            }
            Ok(changed) => {
                if let Err(e) = &mut result {
                    e.message = format!(
                        "the discrete values did not settle in {MAX_ITERATIONS} iterations of the initialization; still changing: {}",
                        changed.join(", ")
                    );
                }
                ds.commit_pre(ev)
            }
            Err(e) => {
                result = Err(e.at(t0));
                break;
            }
        }
    }
    ev.set_initial(false);
    ev.set_event(false);
    result?;
    // a `sample` due at the start is true during the initialization only: the first
    // sample instant after it must find its `when` condition false
    crate::events::end_samples(ev);
    ds.commit_when(ev);
    ds.commit_all(ev);
    // Algebraic unknowns carry no derivative.
    for i in 0..m.n {
        if !m.differential[i] || m.dae.variables[m.dae.unknowns[i].var].role == VarRole::Algebraic {
            ev.regs[m.yp0 + i] = 0.0;
        }
    }
    Ok(())
}
