//! Benchmark: a chain of N inertias joined by spring-dampers, driven by a constant torque on
//! the first one. Prints build time, simulation time for 1 s, IDA statistics, the cost of one
//! residual evaluation (median of timed loops), and the same figures for a hand-written Rust
//! residual and Jacobian solved by the same IDA setup.
//!
//! Run with `cargo bench -p hmcc-runtime --bench chain` (release profile).

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::*;
use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::expr::{Expr, VarId};
use hmcc_runtime::ida::{CallbackResult, CscPattern, Ida, IdaConfig, LinearSolverKind, Problem};
use hmcc_runtime::simulate::{CompiledModel, SPARSE_FROM};

const J: f64 = 0.1;
const C: f64 = 1e3;
const D: f64 = 1.0;
const T: f64 = 1.0;

/// The chain as a `DaeSystem`: states phi_i, w_i; observed spring torques tau_i.
fn chain_dae(n: usize) -> DaeSystem {
    let mut b = Builder::new("Chain");
    let mut phi: Vec<VarId> = Vec::new();
    let mut w: Vec<VarId> = Vec::new();
    for i in 0..n {
        phi.push(b.var(&format!("J{i}.phi"), VarRole::State, 0.0));
        w.push(b.var(&format!("J{i}.w"), VarRole::State, 0.0));
    }
    let taus: Vec<VarId> = (0..n.saturating_sub(1))
        .map(|i| b.var(&format!("S{i}.tau"), VarRole::Observed, 0.0))
        .collect();
    for i in 0..n.saturating_sub(1) {
        let e = Expr::add(
            Expr::mul(c(C), Expr::sub(v(phi[i]), v(phi[i + 1]))),
            Expr::mul(c(D), Expr::sub(v(w[i]), v(w[i + 1]))),
        );
        b.assign(taus[i], e);
    }
    for i in 0..n {
        b.residual(
            &format!("der(J{i}.phi) = J{i}.w"),
            Expr::sub(der(phi[i]), v(w[i])),
        );
        let mut rhs = if i == 0 { c(T) } else { v(taus[i - 1]) };
        if i + 1 < n {
            rhs = Expr::sub(rhs, v(taus[i]));
        }
        b.residual(
            &format!("J*der(J{i}.w) = ..."),
            Expr::sub(Expr::mul(c(J), der(w[i])), rhs),
        );
        b.fix(phi[i], 0.0);
        b.fix(w[i], 0.0);
    }
    b.dae
}

#[derive(Clone, Copy)]
enum Entry {
    Cj,
    Const(f64),
    JcjPlus(f64),
}

/// The same chain written by hand: unknowns [phi_0, w_0, phi_1, w_1, ...].
struct Hand {
    n: usize,
    entries: Vec<Entry>,
}

impl Hand {
    fn new(n: usize) -> (Hand, CscPattern) {
        let mut trip: Vec<(usize, usize, Entry)> = Vec::new();
        for j in 0..n {
            let nb = (j > 0) as usize as f64 + (j + 1 < n) as usize as f64;
            let (p, q) = (2 * j, 2 * j + 1);
            trip.push((2 * j, p, Entry::Cj));
            trip.push((2 * j, q, Entry::Const(-1.0)));
            trip.push((2 * j + 1, p, Entry::Const(C * nb)));
            trip.push((2 * j + 1, q, Entry::JcjPlus(D * nb)));
            if j > 0 {
                trip.push((2 * j - 1, p, Entry::Const(-C)));
                trip.push((2 * j - 1, q, Entry::Const(-D)));
            }
            if j + 1 < n {
                trip.push((2 * j + 3, p, Entry::Const(-C)));
                trip.push((2 * j + 3, q, Entry::Const(-D)));
            }
        }
        trip.sort_by_key(|&(r, c, _)| (c, r));
        let mut col_ptr = vec![0; 2 * n + 1];
        for &(_, c, _) in &trip {
            col_ptr[c + 1] += 1;
        }
        for k in 0..2 * n {
            col_ptr[k + 1] += col_ptr[k];
        }
        let pattern = CscPattern {
            n: 2 * n,
            col_ptr,
            row_idx: trip.iter().map(|t| t.0).collect(),
        };
        (
            Hand {
                n,
                entries: trip.iter().map(|t| t.2).collect(),
            },
            pattern,
        )
    }
}

impl Problem for Hand {
    fn residual(&mut self, _t: f64, y: &[f64], yp: &[f64], r: &mut [f64]) -> CallbackResult {
        let n = self.n;
        let tau = |i: usize| C * (y[2 * i] - y[2 * i + 2]) + D * (y[2 * i + 1] - y[2 * i + 3]);
        let mut left = T;
        for i in 0..n {
            let right = if i + 1 < n { tau(i) } else { 0.0 };
            r[2 * i] = yp[2 * i] - y[2 * i + 1];
            r[2 * i + 1] = J * yp[2 * i + 1] - (left - right);
            left = right;
        }
        CallbackResult::Ok
    }
    fn jacobian(
        &mut self,
        _t: f64,
        cj: f64,
        _y: &[f64],
        _yp: &[f64],
        v: &mut [f64],
    ) -> CallbackResult {
        for (dst, e) in v.iter_mut().zip(&self.entries) {
            *dst = match *e {
                Entry::Cj => cj,
                Entry::Const(x) => x,
                Entry::JcjPlus(x) => J * cj + x,
            };
        }
        CallbackResult::Ok
    }
    fn roots(&mut self, _t: f64, _y: &[f64], _yp: &[f64], _g: &mut [f64]) -> CallbackResult {
        CallbackResult::Ok
    }
}

/// Median ns per call of `f`, over 15 timed loops of `reps` calls.
fn median_ns(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut samples: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_nanos() as f64 / reps as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[7]
}

fn main() {
    println!(
        "{:>6} {:>10} {:>10} {:>7} {:>9} {:>11} {:>11} {:>10} {:>9}",
        "N", "build_s", "sim_s", "steps", "res_evals", "res_ns", "hand_ns", "hand_sim_s", "ratio"
    );
    for n in [10, 100, 1000] {
        let dae = chain_dae(n);
        let t = Instant::now();
        let model = CompiledModel::new(&dae).expect("compiles");
        let build = t.elapsed().as_secs_f64();
        let o = opts(1.0, 1e-6, 0.01);
        let t = Instant::now();
        let res = model.simulate(&o).expect("simulates");
        let sim = t.elapsed().as_secs_f64();

        let m = 2 * n;
        let y: Vec<f64> = (0..m).map(|i| (i as f64 * 0.37).sin()).collect();
        let yp: Vec<f64> = (0..m).map(|i| (i as f64 * 0.11).cos()).collect();
        let mut r = vec![0.0; m];
        let reps = (200_000 / n).max(10);
        let mut ev = model.evaluator();
        let res_ns = median_ns(reps, || {
            ev.residual(0.0, &y, &yp, &mut r);
        });
        let (mut hand, pattern) = Hand::new(n);
        let hand_ns = median_ns(reps, || {
            hand.residual(0.0, &y, &yp, &mut r);
        });

        // Same IDA setup for the hand-written problem, from the same consistent start.
        let (hand, pattern2) = Hand::new(n);
        debug_assert_eq!(pattern, pattern2);
        let mut yp0 = vec![0.0; m];
        yp0[1] = T / J;
        let cfg = IdaConfig {
            rtol: o.tolerance,
            atol: vec![o.tolerance; m],
            id: vec![1.0; m],
            n_roots: 0,
            pattern,
            linear_solver: if m < SPARSE_FROM {
                LinearSolverKind::Dense
            } else {
                LinearSolverKind::Klu
            },
            max_steps: 100_000,
            max_step: 0.0,
            suppress_algebraic: true,
        };
        let t = Instant::now();
        let mut ida = Ida::new(hand, 0.0, &vec![0.0; m], &yp0, &cfg).expect("ida");
        let mut tk = 0.0;
        while tk < 1.0 - 1e-12 {
            tk += o.interval;
            ida.advance(tk.min(1.0)).expect("hand-written run");
        }
        let hand_sim = t.elapsed().as_secs_f64();
        // Both runs must agree on the last inertia's speed.
        let last = format!("J{}.w", n - 1);
        let a = at(&res, &last, 1.0);
        let bb = ida.y()[m - 1];
        assert!(
            (a - bb).abs() <= 1e-3 * (1.0 + bb.abs()),
            "compiled {a} vs hand-written {bb}"
        );
        println!(
            "{:>6} {:>10.4} {:>10.4} {:>7} {:>9} {:>11.1} {:>11.1} {:>10.4} {:>9.2}",
            n,
            build,
            sim,
            res.stats.steps,
            res.stats.residual_evals,
            res_ns,
            hand_ns,
            hand_sim,
            res_ns / hand_ns
        );
        println!(
            "       hand-written IDA steps {}, compiled/hand simulate ratio {:.2}",
            ida.stats().steps,
            sim / hand_sim
        );
    }
}
