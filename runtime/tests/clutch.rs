//! A single stick/slip clutch between a driven inertia and a free one, in the MSL
//! `PartialFriction` formulation (path parameter `sa`, Integer `mode`, Booleans
//! `startForward`, `startBackward`, `locked`), solved by the event iteration.
//!
//! J1 w1' = T - tau, J2 w2' = tau, T = k t. Start: w1 = 0, w2 = w0 > 0 (sliding backward,
//! tau = -tk). Lock when w_rel = w1 - w2 reaches 0: -w0 + k t²/(2 J1) + tk (1/J1 + 1/J2) t = 0.
//! Locked: tau = sa = J2 T/(J1 + J2). Breakaway when sa = ts: t = ts (J1 + J2)/(J2 k).
//! Then sliding forward with tau = tk.

mod common;

use common::*;
use hmcc_compiler::dae::{Assignment, ConditionKind, VarRole};
use hmcc_compiler::expr::{BinOp, Expr};
use hmcc_runtime::simulate::CompiledModel;

const FORWARD: f64 = 1.0;
const STUCK: f64 = 0.0;
const BACKWARD: f64 = -1.0;
const UNKNOWN: f64 = 3.0;

fn and(a: Expr, b: Expr) -> Expr {
    rel(BinOp::And, a, b)
}
fn or(a: Expr, b: Expr) -> Expr {
    rel(BinOp::Or, a, b)
}
fn eq(a: Expr, b: Expr) -> Expr {
    rel(BinOp::Eq, a, b)
}

#[test]
fn clutch_locks_and_breaks_away_at_the_analytic_times() {
    let (j1, j2, tk, ts, k, w0) = (1.0, 2.0, 5.0, 7.5, 4.0, 10.0);
    let mut b = Builder::new("Clutch");
    let w1 = b.var("w1", VarRole::State, 0.0);
    let w2 = b.var("w2", VarRole::State, w0);
    let tau = b.var("tau", VarRole::Algebraic, 0.0);
    let sa = b.var("sa", VarRole::Algebraic, 0.0);
    let w_rel = b.var("w_rel", VarRole::Observed, 0.0);
    let mode = b.var("mode", VarRole::Discrete, UNKNOWN);
    let sf = b.var("startForward", VarRole::Discrete, 0.0);
    let sb = b.var("startBackward", VarRole::Discrete, 0.0);
    let locked = b.var("locked", VarRole::Discrete, 0.0);
    b.assign(w_rel, Expr::sub(v(w1), v(w2)));

    let sa_gt_ts = b.condition(
        "sa > tau0_max",
        rel(BinOp::Gt, v(sa), c(ts)),
        Expr::sub(v(sa), c(ts)),
        ConditionKind::State,
    );
    let sa_gt_tk = b.condition(
        "sa > tau0",
        rel(BinOp::Gt, v(sa), c(tk)),
        Expr::sub(v(sa), c(tk)),
        ConditionKind::State,
    );
    let sa_lt_ts = b.condition(
        "sa < -tau0_max",
        rel(BinOp::Lt, v(sa), c(-ts)),
        Expr::add(v(sa), c(ts)),
        ConditionKind::State,
    );
    let sa_lt_tk = b.condition(
        "sa < -tau0",
        rel(BinOp::Lt, v(sa), c(-tk)),
        Expr::add(v(sa), c(tk)),
        ConditionKind::State,
    );
    let wpos = b.condition(
        "w_rel > 0",
        rel(BinOp::Gt, v(w_rel), c(0.0)),
        v(w_rel),
        ConditionKind::State,
    );
    let wneg = b.condition(
        "w_rel < 0",
        rel(BinOp::Lt, v(w_rel), c(0.0)),
        v(w_rel),
        ConditionKind::State,
    );

    let pre_is = |m: f64| eq(Expr::Pre(mode), c(m));
    let disc = vec![
        (
            sf,
            or(
                and(
                    pre_is(STUCK),
                    or(sa_gt_ts.clone(), and(Expr::Pre(sf), sa_gt_tk.clone())),
                ),
                and(Expr::Initial, wpos.clone()),
            ),
        ),
        (
            sb,
            or(
                and(
                    pre_is(STUCK),
                    or(sa_lt_ts.clone(), and(Expr::Pre(sb), sa_lt_tk.clone())),
                ),
                and(Expr::Initial, wneg.clone()),
            ),
        ),
        (
            locked,
            Expr::Not(Box::new(or(
                or(pre_is(FORWARD), v(sf)),
                or(pre_is(BACKWARD), v(sb)),
            ))),
        ),
        (
            mode,
            ite(
                and(or(pre_is(FORWARD), v(sf)), wpos.clone()),
                c(FORWARD),
                ite(
                    and(or(pre_is(BACKWARD), v(sb)), wneg.clone()),
                    c(BACKWARD),
                    c(STUCK),
                ),
            ),
        ),
    ];
    for (var, expr) in disc {
        b.dae.discrete_equations.push(Assignment { var, expr });
    }
    let fwd = or(v(sf), pre_is(FORWARD));
    let bwd = or(v(sb), pre_is(BACKWARD));
    // a_rel = der(w1) - der(w2)
    let a_rel = Expr::sub(der(w1), der(w2));
    b.residual(
        "J1*der(w1) = T - tau",
        Expr::sub(
            Expr::mul(c(j1), der(w1)),
            Expr::sub(Expr::mul(c(k), Expr::Time), v(tau)),
        ),
    );
    b.residual(
        "J2*der(w2) = tau",
        Expr::sub(Expr::mul(c(j2), der(w2)), v(tau)),
    );
    b.residual(
        "tau = if locked then sa else ...",
        Expr::sub(
            v(tau),
            ite(
                v(locked),
                v(sa),
                ite(
                    v(sf),
                    c(tk),
                    ite(v(sb), c(-tk), ite(pre_is(FORWARD), c(tk), c(-tk))),
                ),
            ),
        ),
    );
    b.residual(
        "a_rel = if locked then 0 else ...",
        Expr::sub(
            a_rel,
            ite(
                v(locked),
                c(0.0),
                ite(
                    fwd,
                    Expr::sub(v(sa), c(ts)),
                    ite(bwd, Expr::add(v(sa), c(ts)), Expr::add(v(sa), c(ts))),
                ),
            ),
        ),
    );
    b.fix(w1, 0.0);
    b.fix(w2, w0);

    let m = CompiledModel::new(&b.dae).unwrap();
    let r = m.simulate(&opts(4.0, 1e-8, 0.01)).unwrap();

    let t_lock = {
        // k/(2 J1) t² + tk (1/J1 + 1/J2) t - w0 = 0
        let (a, bb, cc) = (k / (2.0 * j1), tk * (1.0 / j1 + 1.0 / j2), -w0);
        (-bb + (bb * bb - 4.0 * a * cc).sqrt()) / (2.0 * a)
    };
    let t_break = ts * (j1 + j2) / (j2 * k);
    let near = |t: f64| r.event_times.iter().any(|&e| (e - t).abs() < 1e-6);
    assert!(near(t_lock), "lock at {t_lock}, events {:?}", r.event_times);
    assert!(
        near(t_break),
        "breakaway at {t_break}, events {:?}",
        r.event_times
    );
    assert!(r.event_times.len() < 10, "{:?}", r.event_times);

    // Sliding backward: w2 = w0 - tk t/J2; locked: w1 = w2; sliding forward: tau = tk.
    assert!(close(at(&r, "w2", 0.5), w0 - tk * 0.5 / j2, 1e-6));
    assert!(close(at(&r, "tau", 0.5), -tk, 1e-9));
    let t_mid = 2.0; // a grid point between lock and breakaway
    assert!(t_lock < t_mid && t_mid < t_break);
    assert!((at(&r, "w1", t_mid) - at(&r, "w2", t_mid)).abs() < 1e-6);
    assert!(close(
        at(&r, "tau", t_mid),
        j2 * k * t_mid / (j1 + j2),
        1e-6
    ));
    assert_eq!(at(&r, "locked", t_mid), 1.0);
    assert_eq!(at(&r, "mode", 0.5), BACKWARD);
    assert!(close(at(&r, "tau", 3.5), tk, 1e-9));
    assert!(at(&r, "w_rel", 3.5) > 0.0);
    // After breakaway, w2 grows at tk/J2 from its locked value.
    let w_lock = w0 - tk * t_lock / j2;
    let w2_break = w_lock + k * (t_break * t_break - t_lock * t_lock) / (2.0 * (j1 + j2));
    assert!(close(
        at(&r, "w2", 3.5),
        w2_break + tk * (3.5 - t_break) / j2,
        1e-5
    ));
}
