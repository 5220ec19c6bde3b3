//! End-to-end runs of hand-built `DaeSystem`s against analytic solutions.

mod common;

use common::*;
use hmcc_compiler::dae::{ConditionKind, VarRole};
use hmcc_compiler::expr::{BinOp, Builtin, Expr};
use hmcc_compiler::flat::{WhenBranch, WhenClause, WhenStatement};
use hmcc_runtime::error::SimErrorKind;
use hmcc_runtime::ida::Problem;
use hmcc_runtime::simulate::CompiledModel;

#[test]
fn exponential_decay_with_algebraic_variable() {
    let mut b = Builder::new("Decay");
    let x = b.var("x", VarRole::State, 1.0);
    let y = b.var("y", VarRole::Algebraic, 0.0);
    b.residual("der(x) = -x", Expr::add(der(x), v(x)));
    b.residual("y = 2*x", Expr::sub(v(y), Expr::mul(c(2.0), v(x))));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m.simulate(&opts(1.0, 1e-8, 0.1)).unwrap();
    assert_eq!(r.time.len(), 11);
    for (i, &t) in r.time.iter().enumerate() {
        let c = r.column("x").unwrap();
        assert!(
            close(r.data[i][c], (-t).exp(), 1e-5),
            "x({t}) = {}",
            r.data[i][c]
        );
    }
    assert!(close(at(&r, "y", 1.0), 2.0 * (-1f64).exp(), 1e-5));
    assert!(r.stats.steps > 10 && r.stats.residual_evals > r.stats.steps);
}

/// J w' = tau(t) - c phi - d w, phi' = w, tau = T for t >= 0.5 (a time event).
#[test]
fn stiff_spring_damper_with_torque_step() {
    let (jj, cc, dd, tt) = (1.0, 1e4, 1e3, 10.0);
    let mut b = Builder::new("Step");
    let phi = b.var("phi", VarRole::State, 0.0);
    let w = b.var("w", VarRole::State, 0.0);
    let tau = b.var("tau", VarRole::Observed, 0.0);
    let on = b.condition(
        "time >= 0.5",
        rel(BinOp::Ge, Expr::Time, c(0.5)),
        Expr::sub(Expr::Time, c(0.5)),
        ConditionKind::Time(c(0.5)),
    );
    b.assign(tau, ite(on, c(tt), c(0.0)));
    b.residual("der(phi) = w", Expr::sub(der(phi), v(w)));
    b.residual(
        "J*der(w) = tau - c*phi - d*w",
        Expr::sub(
            Expr::mul(c(jj), der(w)),
            Expr::sub(
                Expr::sub(v(tau), Expr::mul(c(cc), v(phi))),
                Expr::mul(c(dd), v(w)),
            ),
        ),
    );
    b.fix(phi, 0.0);
    b.fix(w, 0.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m.simulate(&opts(1.0, 1e-8, 0.05)).unwrap();
    assert_eq!(r.event_times, vec![0.5]);
    // Roots of J s^2 + d s + c.
    let disc = (dd * dd - 4.0 * jj * cc).sqrt();
    let (s1, s2) = ((-dd + disc) / (2.0 * jj), (-dd - disc) / (2.0 * jj));
    let p_inf = tt / cc;
    let (a, bb) = (-p_inf * s2 / (s2 - s1), p_inf * s1 / (s2 - s1));
    let exact = |t: f64| {
        if t <= 0.5 {
            0.0
        } else {
            p_inf + a * (s1 * (t - 0.5)).exp() + bb * (s2 * (t - 0.5)).exp()
        }
    };
    let pc = r.column("phi").unwrap();
    for (i, &t) in r.time.iter().enumerate() {
        let want = exact(t);
        assert!(
            (r.data[i][pc] - want).abs() <= 1e-5 * p_inf,
            "phi({t}) = {} vs {want}",
            r.data[i][pc]
        );
    }
    // Two rows at the event: before (tau = 0) and after (tau = T).
    let tc = r.column("tau").unwrap();
    let rows: Vec<usize> = (0..r.time.len()).filter(|&i| r.time[i] == 0.5).collect();
    assert_eq!(rows.len(), 2);
    assert_eq!((r.data[rows[0]][tc], r.data[rows[1]][tc]), (0.0, tt));
}

/// h' = v, v' = -g; when h <= 0 then reinit(v, -e*pre(v)).
#[test]
fn bouncing_ball_impact_times() {
    let (g, e, h0) = (9.81, 0.8, 1.0);
    let mut b = Builder::new("Ball");
    let h = b.var("h", VarRole::State, h0);
    let vv = b.var("v", VarRole::State, 0.0);
    let hit = b.condition(
        "h <= 0",
        rel(BinOp::Le, v(h), c(0.0)),
        v(h),
        ConditionKind::State,
    );
    b.residual("der(h) = v", Expr::sub(der(h), v(vv)));
    b.residual("der(v) = -g", Expr::add(der(vv), c(g)));
    b.fix(h, h0);
    b.fix(vv, 0.0);
    b.dae.when_clauses.push(WhenClause {
        branches: vec![WhenBranch {
            condition: hit,
            statements: vec![WhenStatement::Reinit {
                var: vv,
                value: Expr::mul(c(-e), Expr::Pre(vv)),
                loc: Default::default(),
            }],
        }],
        loc: Default::default(),
    });
    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m.simulate(&opts(2.5, 1e-8, 0.01)).unwrap();
    // Analytic impact times.
    let t1 = (2.0 * h0 / g).sqrt();
    let mut want = vec![t1];
    let mut speed = g * t1;
    while want.len() < 4 {
        speed *= e;
        want.push(want.last().unwrap() + 2.0 * speed / g);
    }
    // Impacts are the events after which v > 0 (the restart may add a crossing back up).
    let vc = r.column("v").unwrap();
    let impacts: Vec<f64> = (1..r.time.len())
        .filter(|&i| r.time[i] == r.time[i - 1] && r.data[i][vc] > 0.0 && r.data[i - 1][vc] < 0.0)
        .map(|i| r.time[i])
        .collect();
    assert_eq!(impacts.len(), 4, "{impacts:?}");
    for (got, want) in impacts.iter().zip(&want) {
        assert!(
            (got - want).abs() < 1e-6,
            "impact at {got}, expected {want}"
        );
    }
    assert!(r.data.iter().all(|row| row[r.column("h").unwrap()] > -1e-6));
}

/// x' = -a3 with a1 = x^2, a2 = sin(a1) + a1, a3 = a2 - sin(a1): x = 1/(1+t).
#[test]
fn observed_variable_chain() {
    let mut b = Builder::new("Chain");
    let x = b.var("x", VarRole::State, 1.0);
    let a1 = b.var("a1", VarRole::Observed, 0.0);
    let a2 = b.var("a2", VarRole::Observed, 0.0);
    let a3 = b.var("a3", VarRole::Observed, 0.0);
    let sin = |e: Expr| Expr::Call(Builtin::Sin, vec![e]);
    b.assign(a1, Expr::pow(v(x), c(2.0)));
    b.assign(a2, Expr::add(sin(v(a1)), v(a1)));
    b.assign(a3, Expr::sub(v(a2), sin(v(a1))));
    b.residual("der(x) = -a3", Expr::add(der(x), v(a3)));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m.simulate(&opts(1.0, 1e-8, 0.25)).unwrap();
    for (i, &t) in r.time.iter().enumerate() {
        let xv = r.data[i][r.column("x").unwrap()];
        assert!(close(xv, 1.0 / (1.0 + t), 1e-5), "x({t}) = {xv}");
        assert!(close(r.data[i][r.column("a3").unwrap()], xv * xv, 1e-12));
    }
}

/// Recording a subset of the columns gives exactly the full run's values of those columns.
#[test]
fn recorded_subset_equals_the_full_run() {
    let mut b = Builder::new("Subset");
    let x = b.var("x", VarRole::State, 1.0);
    let a1 = b.var("a1", VarRole::Observed, 0.0);
    let a2 = b.var("a2", VarRole::Observed, 0.0);
    let w = b.var("w", VarRole::Observed, 0.0);
    b.assign(a1, Expr::pow(v(x), c(2.0)));
    b.assign(a2, Expr::add(Expr::Call(Builtin::Sin, vec![v(a1)]), v(a1)));
    b.assign(w, Expr::Call(Builtin::Cos, vec![Expr::Time]));
    b.residual("der(x) = -a1", Expr::add(der(x), v(a1)));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let full = m.simulate(&opts(1.0, 1e-8, 0.05)).unwrap();
    let mut o = opts(1.0, 1e-8, 0.05);
    o.outputs = Some(vec!["a2".into(), "x".into(), "a2".into()]);
    let part = m.simulate(&o).unwrap();
    let names: Vec<&str> = part.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["x", "a2"], "model order, duplicates dropped");
    assert_eq!(part.time, full.time);
    for name in ["x", "a2"] {
        let (p, f) = (part.series(name).unwrap(), full.series(name).unwrap());
        assert!(
            p.iter().zip(&f).all(|(a, b)| a.to_bits() == b.to_bits()),
            "{name}"
        );
    }
    // a2 is analytic: x = 1/(1+t).
    let t_end = *part.time.last().unwrap();
    let x_end = 1.0 / (1.0 + t_end);
    let a2_end = *part.series("a2").unwrap().last().unwrap();
    assert!(close(a2_end, (x_end * x_end).sin() + x_end * x_end, 1e-5));
    o.outputs = Some(vec!["nope".into()]);
    let e = m.simulate(&o).unwrap_err();
    assert_eq!(e.kind, SimErrorKind::Parameter);
    assert!(e.message.contains("`nope`"), "{}", e.message);
}

#[test]
fn finite_time_blow_up_is_an_error() {
    let mut b = Builder::new("BlowUp");
    let x = b.var("x", VarRole::State, 1.0);
    b.residual("der(x) = x^2", Expr::sub(der(x), Expr::pow(v(x), c(2.0))));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let err = m.simulate(&opts(2.0, 1e-8, 0.1)).unwrap_err();
    let t = err.time.expect("time");
    assert!(t < 1.0 && t > 0.9, "{err}");
    assert!(err.last_step.is_some());
    assert!(err.to_diagnostic().code.starts_with("E04"));
}

#[test]
fn sqrt_of_negative_names_the_equation() {
    let mut b = Builder::new("Sqrt");
    let x = b.var("x", VarRole::State, 1.0);
    let y = b.var("y", VarRole::Algebraic, 1.0);
    b.residual("der(x) = -1", Expr::add(der(x), c(1.0)));
    b.residual(
        "y = sqrt(x - 0.5)",
        Expr::sub(
            v(y),
            Expr::Call(Builtin::Sqrt, vec![Expr::sub(v(x), c(0.5))]),
        ),
    );
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let err = m.simulate(&opts(1.0, 1e-6, 0.1)).unwrap_err();
    assert_eq!(err.kind, SimErrorKind::DomainError, "{err}");
    assert!(err.message.contains("y = sqrt(x - 0.5)"), "{err}");
    assert_eq!(err.equations[0].text, "y = sqrt(x - 0.5)");
    let t = err.time.unwrap();
    assert!((t - 0.5).abs() < 1e-3, "{err}");
}

#[test]
fn singular_initial_system_names_the_equations() {
    let mut b = Builder::new("Singular");
    let x = b.var("x", VarRole::State, 1.0);
    let y = b.var("y", VarRole::Algebraic, 0.0);
    b.residual("der(x) = -x", Expr::add(der(x), v(x)));
    b.residual("0 = x + 1", Expr::add(v(x), c(1.0)));
    b.fix(x, 1.0);
    let _ = y;
    let m = CompiledModel::new(&b.dae).unwrap();
    let err = m.simulate(&opts(1.0, 1e-6, 0.1)).unwrap_err();
    assert_eq!(err.kind, SimErrorKind::Initialization);
    assert!(
        err.equations
            .iter()
            .any(|e| e.text == "0 = x + 1" && (e.value.abs() - 2.0).abs() < 1e-12),
        "{err}"
    );
}

#[test]
fn missing_initial_equation_names_the_state() {
    let mut b = Builder::new("Missing");
    let x = b.var("x", VarRole::State, 1.0);
    let z = b.var("z", VarRole::State, 1.0);
    b.residual("der(x) = -x", Expr::add(der(x), v(x)));
    b.residual("der(z) = -z", Expr::add(der(z), v(z)));
    b.fix(x, 1.0);
    let err = CompiledModel::new(&b.dae)
        .unwrap()
        .simulate(&opts(1.0, 1e-6, 0.1))
        .unwrap_err();
    assert_eq!(err.kind, SimErrorKind::Initialization);
    assert!(err.message.contains(": z"), "{err}");
}

#[test]
fn redundant_consistent_start_values_are_accepted() {
    // y = 2x is algebraic, yet both x and y have fixed starts that agree.
    let mut b = Builder::new("Redundant");
    let x = b.var("x", VarRole::State, 1.0);
    let y = b.var("y", VarRole::Algebraic, 0.0);
    b.residual("der(x) = -x", Expr::add(der(x), v(x)));
    b.residual("y = 2*x", Expr::sub(v(y), Expr::mul(c(2.0), v(x))));
    b.fix(x, 3.0);
    b.fix(y, 6.0);
    let r = CompiledModel::new(&b.dae)
        .unwrap()
        .simulate(&opts(1.0, 1e-8, 0.5))
        .unwrap();
    assert!(close(at(&r, "x", 1.0), 3.0 * (-1f64).exp(), 1e-5));
}

#[test]
fn analytic_jacobian_matches_finite_differences() {
    let mut b = Builder::new("Jac");
    let x = b.var("x", VarRole::State, 0.0);
    let w = b.var("w", VarRole::State, 0.0);
    let z = b.var("z", VarRole::Algebraic, 0.0);
    let a = b.var("a", VarRole::Observed, 0.0);
    let p = b.var("p", VarRole::Parameter, 1.7);
    let f = |bb: Builtin, e: Expr| Expr::Call(bb, vec![e]);
    // a = exp(x) * w + p*z^3 ; residuals mix y, y' and a.
    b.assign(
        a,
        Expr::add(
            Expr::mul(f(Builtin::Exp, v(x)), v(w)),
            Expr::mul(v(p), Expr::pow(v(z), c(3.0))),
        ),
    );
    b.residual(
        "r0",
        Expr::sub(Expr::mul(der(x), v(z)), f(Builtin::Sin, v(a))),
    );
    b.residual(
        "r1",
        Expr::sub(
            der(w),
            Expr::div(v(a), Expr::add(c(2.0), Expr::pow(v(x), c(2.0)))),
        ),
    );
    b.residual(
        "r2",
        Expr::sub(
            Expr::mul(v(z), v(z)),
            Expr::add(Expr::mul(v(w), der(w)), f(Builtin::Atan, v(a))),
        ),
    );
    let m = CompiledModel::new(&b.dae).unwrap();
    let mut ev = m.evaluator();
    let y = [0.3, -0.7, 1.1];
    let yp = [0.4, 0.9, -0.2];
    let cj = 3.7;
    let pat = m.jacobian_pattern().clone();
    let mut vals = vec![0.0; pat.nnz()];
    ev.jacobian(0.0, cj, &y, &yp, &mut vals);
    let mut r0 = [0.0; 3];
    ev.residual(0.0, &y, &yp, &mut r0);
    for col in 0..3 {
        let h = 1e-7;
        let (mut y2, mut yp2) = (y, yp);
        y2[col] += h;
        yp2[col] += cj * h;
        let mut r1 = [0.0; 3];
        ev.residual(0.0, &y2, &yp2, &mut r1);
        for row in 0..3 {
            let fd = (r1[row] - r0[row]) / h;
            let an = (pat.col_ptr[col]..pat.col_ptr[col + 1])
                .find(|&k| pat.row_idx[k] == row)
                .map_or(0.0, |k| vals[k]);
            assert!(
                (fd - an).abs() <= 1e-5 * (1.0 + fd.abs()),
                "d r{row}/d y{col}: fd {fd}, analytic {an}"
            );
        }
    }
}

#[test]
fn parameter_overrides_and_bindings() {
    let mut b = Builder::new("Params");
    let x = b.var("x", VarRole::State, 1.0);
    let k = b.var("k", VarRole::Parameter, 1.0);
    let k2 = b.var("k2", VarRole::Parameter, 0.0);
    b.dae
        .parameter_bindings
        .push(hmcc_compiler::dae::Assignment {
            var: k2,
            expr: Expr::mul(c(2.0), v(k)),
        });
    b.residual("der(x) = -k2*x", Expr::add(der(x), Expr::mul(v(k2), v(x))));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let mut o = opts(1.0, 1e-8, 0.5);
    o.parameters = vec![("k".into(), 0.25)];
    let r = m.simulate(&o).unwrap();
    assert!(close(at(&r, "x", 1.0), (-0.5f64).exp(), 1e-5));
    assert_eq!(at(&r, "k2", 1.0), 0.5);
    o.parameters = vec![("nope".into(), 1.0)];
    assert_eq!(m.simulate(&o).unwrap_err().kind, SimErrorKind::Parameter);
}

/// der(x) = if x > 0 then -1 else 1 slides on x = 0: the events pile up without time advancing.
#[test]
fn chattering_is_reported_with_the_condition() {
    let mut b = Builder::new("Chatter");
    let x = b.var("x", VarRole::State, 0.5);
    let pos = b.condition(
        "x > 0",
        rel(BinOp::Gt, v(x), c(0.0)),
        v(x),
        ConditionKind::State,
    );
    b.residual(
        "der(x) = if x > 0 then -1 else 1",
        Expr::sub(der(x), ite(pos, c(-1.0), c(1.0))),
    );
    b.fix(x, 0.5);
    let err = CompiledModel::new(&b.dae)
        .unwrap()
        .simulate(&opts(2.0, 1e-6, 0.1))
        .unwrap_err();
    assert_eq!(err.kind, SimErrorKind::Chattering, "{err}");
    let t = err.time.unwrap();
    assert!((t - 0.5).abs() < 1e-6, "{err}");
    assert!(err.message.contains("x > 0"), "{err}");
    assert_eq!(err.to_diagnostic().code, "E0407");
}

#[test]
fn one_compiled_model_runs_on_several_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<CompiledModel>();
    let mut b = Builder::new("Threads");
    let x = b.var("x", VarRole::State, 1.0);
    let k = b.var("k", VarRole::Parameter, 1.0);
    b.residual("der(x) = -k*x", Expr::add(der(x), Expr::mul(v(k), v(x))));
    b.fix(x, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let results: Vec<f64> = std::thread::scope(|s| {
        let handles: Vec<_> = [0.5, 1.0, 2.0, 3.0]
            .into_iter()
            .map(|kv| {
                let m = &m;
                s.spawn(move || {
                    let mut o = opts(1.0, 1e-8, 0.5);
                    o.parameters = vec![("k".into(), kv)];
                    at(&m.simulate(&o).unwrap(), "x", 1.0)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (got, kv) in results.iter().zip([0.5f64, 1.0, 2.0, 3.0]) {
        assert!(close(*got, (-kv).exp(), 1e-5), "k = {kv}: {got}");
    }
}

/// A state that starts at 0 and grows at 1e160 per second (its error weight at the start is
/// 1/atol = 1e6, so IDA's weighted norm of y' overflows): IDA's own first step would be 0 and
/// it refused to start with flag −22, "tstop = 1 is behind current t = 0". x(t) = 1e160·t and
/// a second, ordinary state y' = −y alongside, y = e^{−t}.
#[test]
fn a_huge_rate_from_zero_starts_and_integrates() {
    let mut b = Builder::new("HugeRate");
    let x = b.var("x", VarRole::State, 0.0);
    let y = b.var("y", VarRole::State, 1.0);
    b.residual("der(x) = 1e160", Expr::sub(der(x), c(1e160)));
    b.residual("der(y) = -y", Expr::add(der(y), v(y)));
    b.fix(x, 0.0);
    b.fix(y, 1.0);
    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m
        .simulate(&opts(1.0, 1e-6, 0.25))
        .unwrap_or_else(|e| panic!("{e}"));
    for t in [0.25, 0.5, 1.0] {
        assert!(
            close(at(&r, "x", t), 1e160 * t, 1e-6),
            "x({t}) = {}",
            at(&r, "x", t)
        );
        assert!(
            close(at(&r, "y", t), (-t).exp(), 1e-4),
            "y({t}) = {}",
            at(&r, "y", t)
        );
    }
}
