//! The interpreter of function bodies.
//!
//! Contract: [`Functions::call`] runs a function on its input values and returns all its
//! outputs. A frame of slots is allocated per call; slots that are neither inputs nor bound
//! start at 0. A `while` loop that runs more than [`MAX_LOOP_ITERATIONS`] times in one call,
//! calls nested deeper than [`MAX_CALL_DEPTH`], a failed `assert`, a missing function or a
//! wrong number of arguments make every output NaN ([`Functions::failed_assertion`] tells
//! which `assert` failed), which the runtime reports like any other non-finite
//! value. Relations are evaluated directly (functions generate no events). Expressions that
//! have no value inside a function (`time`, `der`, `pre`, tables, held conditions) are NaN;
//! the flattener does not let them in.

use super::{FuncRef, Functions, Stmt};
use crate::expr::{eval_binary, eval_builtin, Expr};
use hmcc_lang::Loc;

/// The first `assert` that failed in a call: its message and place.
type Failure = Option<(String, Loc)>;

/// Most iterations of one `while` loop in one call.
pub const MAX_LOOP_ITERATIONS: u64 = 10_000_000;

/// Deepest nesting of calls (recursion included).
pub const MAX_CALL_DEPTH: u32 = 200;

/// What a statement list ended with.
enum Flow {
    Normal,
    Break,
    Return,
    Failed,
}

impl Functions {
    /// The value of output `r.output` of function `r` at `args`.
    pub fn call(&self, r: FuncRef, args: &[f64]) -> f64 {
        self.call_at(r, args, 0, &mut None)
            .get(r.output as usize)
            .copied()
            .unwrap_or(f64::NAN)
    }

    /// All outputs of function `r` at `args` (NaN where the call failed).
    pub fn call_all(&self, r: FuncRef, args: &[f64]) -> Vec<f64> {
        self.call_at(r, args, 0, &mut None)
    }

    /// The message and place of the first `assert` that fails when function `r` (or a
    /// function it calls) runs on `args`; for the diagnosis of a call without a value.
    pub fn failed_assertion(&self, r: FuncRef, args: &[f64]) -> Option<(String, Loc)> {
        let mut fail = None;
        self.call_at(r, args, 0, &mut fail);
        fail
    }

    fn call_at(&self, r: FuncRef, args: &[f64], depth: u32, fail: &mut Failure) -> Vec<f64> {
        let Some(f) = self.get(r) else {
            return vec![f64::NAN];
        };
        if args.len() != f.n_inputs || depth > MAX_CALL_DEPTH {
            return vec![f64::NAN; f.outputs.len()];
        }
        let mut frame = vec![0.0; f.slots.len()];
        frame[..args.len()].copy_from_slice(args);
        match self.run(&f.body, &mut frame, depth, fail) {
            Flow::Failed => vec![f64::NAN; f.outputs.len()],
            _ => f.outputs.iter().map(|&k| frame[k]).collect(),
        }
    }

    fn run(&self, body: &[Stmt], frame: &mut [f64], depth: u32, fail: &mut Failure) -> Flow {
        for s in body {
            let flow = match s {
                Stmt::Assign(k, e) => {
                    frame[*k] = eval_at(e, frame, self, depth, fail);
                    Flow::Normal
                }
                Stmt::Call {
                    targets,
                    func,
                    args,
                } => {
                    let xs: Vec<f64> = args
                        .iter()
                        .map(|a| eval_at(a, frame, self, depth, fail))
                        .collect();
                    let ys = self.call_at(*func, &xs, depth + 1, fail);
                    for (t, y) in targets.iter().zip(ys) {
                        if let Some(k) = t {
                            frame[*k] = y;
                        }
                    }
                    Flow::Normal
                }
                Stmt::If(branches, other) => {
                    let taken = branches
                        .iter()
                        .find(|(c, _)| truth(eval_at(c, frame, self, depth, fail)));
                    match taken {
                        Some((_, b)) => self.run(b, frame, depth, fail),
                        None => self.run(other, frame, depth, fail),
                    }
                }
                Stmt::For {
                    var,
                    start,
                    step,
                    stop,
                    body,
                } => {
                    let a = eval_at(start, frame, self, depth, fail);
                    let h = eval_at(step, frame, self, depth, fail);
                    let b = eval_at(stop, frame, self, depth, fail);
                    let n = ((b - a) / h + 1e-9).floor();
                    if !n.is_finite() || h == 0.0 || n > MAX_LOOP_ITERATIONS as f64 {
                        return Flow::Failed;
                    }
                    let mut flow = Flow::Normal;
                    for i in 0..=(n as i64) {
                        frame[*var] = a + i as f64 * h;
                        if let Some(f) = loop_exit(self.run(body, frame, depth, fail)) {
                            flow = f;
                            break;
                        }
                    }
                    flow
                }
                Stmt::While(c, body) => {
                    let mut count = 0u64;
                    let mut flow = Flow::Normal;
                    while truth(eval_at(c, frame, self, depth, fail)) {
                        count += 1;
                        if count > MAX_LOOP_ITERATIONS {
                            return Flow::Failed;
                        }
                        if let Some(f) = loop_exit(self.run(body, frame, depth, fail)) {
                            flow = f;
                            break;
                        }
                    }
                    flow
                }
                Stmt::Break => Flow::Break,
                Stmt::Return => Flow::Return,
                Stmt::Assert {
                    condition,
                    message,
                    loc,
                } => {
                    if truth(eval_at(condition, frame, self, depth, fail)) {
                        Flow::Normal
                    } else {
                        fail.get_or_insert_with(|| (message.clone(), *loc));
                        Flow::Failed
                    }
                }
            };
            if !matches!(flow, Flow::Normal) {
                return flow;
            }
        }
        Flow::Normal
    }
}

/// How a loop goes on after its body ended with `f`: `None` for the next iteration, else the
/// flow of the whole loop (a `break` leaves it normally).
fn loop_exit(f: Flow) -> Option<Flow> {
    match f {
        Flow::Normal => None,
        Flow::Break => Some(Flow::Normal),
        f => Some(f),
    }
}

fn truth(x: f64) -> bool {
    x != 0.0 && !x.is_nan()
}

/// The value of `e` where `Var(k)` is `frame[k]`; calls go to `table`, `depth` calls deep.
pub fn eval_expr(e: &Expr, frame: &[f64], table: &Functions, depth: u32) -> f64 {
    eval_at(e, frame, table, depth, &mut None)
}

/// [`eval_expr`], recording the first failed `assert` of the calls in `fail`.
fn eval_at(e: &Expr, frame: &[f64], table: &Functions, depth: u32, fail: &mut Failure) -> f64 {
    let mut ev = |x: &Expr| eval_at(x, frame, table, depth, fail);
    match e {
        Expr::Const(c) => *c,
        Expr::Var(k) => frame.get(*k).copied().unwrap_or(f64::NAN),
        Expr::Neg(a) => -ev(a),
        Expr::Not(a) => {
            if truth(ev(a)) {
                0.0
            } else {
                1.0
            }
        }
        Expr::Binary(op, a, b) => eval_binary(*op, ev(a), ev(b)),
        Expr::Call(f, args) => {
            let xs: Vec<f64> = args.iter().map(ev).collect();
            eval_builtin(*f, &xs).unwrap_or(f64::NAN)
        }
        Expr::If(c, a, b) => {
            if truth(ev(c)) {
                ev(a)
            } else {
                ev(b)
            }
        }
        Expr::NoEvent(a) | Expr::Smooth(_, a) => ev(a),
        Expr::Fn(r, args) => {
            let xs: Vec<f64> = args.iter().map(ev).collect();
            table
                .call_at(*r, &xs, depth + 1, fail)
                .get(r.output as usize)
                .copied()
                .unwrap_or(f64::NAN)
        }
        Expr::Time
        | Expr::Der(_)
        | Expr::Pre(_)
        | Expr::Initial
        | Expr::Terminal
        | Expr::Sample(..)
        | Expr::Interp1 { .. }
        | Expr::Interp2 { .. }
        | Expr::Cond(_) => f64::NAN,
    }
}
