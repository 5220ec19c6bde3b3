//! Compiled evaluation: [`Expr`] trees are translated once into flat register programs.
//!
//! Contract: every value lives in one `f64` register file described by [`Layout`] — time, the
//! `initial()`/event flags, `cj`, IDA's `y` and `y'` (contiguous, in unknown order, so they are
//! copied in with one `copy_from_slice`), the other variables, `pre` values, held conditions,
//! constants and temporaries. A [`Program`] is a list of [`Op`]s over register indices; running
//! it allocates nothing and walks no tree. The [`TapeBuilder`] folds constants and shares common
//! subexpressions inside a scope (a chain of programs always run in sequence at the same point).
//! Booleans are 0/1. Domain errors yield NaN/inf, which callers detect on the outputs.
//! Tables: `Interp1` interpolates linearly and extrapolates linearly from the last two points
//! at either end (like MSL's `LastTwoPoints`); `Interp2` is bilinear with the abscissae clamped
//! to the table range. A `sample(start, interval)` outside a `Cond` is true only while the
//! event flag is set and `time` is within 1e-9·(1+|t|) of `start + k·interval`, k ≥ 0.

use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};

use hmcc_compiler::dae::DaeSystem;
use std::sync::Arc;

use hmcc_compiler::expr::{BinOp, Builtin, Expr, Table, VarId};
use hmcc_compiler::function::{FuncRef, Functions};

/// Register index.
pub type Reg = u32;

/// Register of `time`.
pub const TIME: Reg = 0;
/// Register of `initial()` (1 during initialization).
pub const INITIAL: Reg = 1;
/// Register of the event flag (1 while an event is being handled).
pub const EVENT: Reg = 2;
/// Register of IDA's `cj` (Jacobian programs only).
pub const CJ: Reg = 3;
const FIXED: usize = 4;

/// Where each kind of value lives in the register file.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Number of IDA unknowns.
    pub n_unknowns: usize,
    /// First register of `y`.
    pub y0: usize,
    /// First register of `y'`.
    pub yp0: usize,
    /// Register of each variable's value.
    pub var_reg: Vec<Reg>,
    /// Register of each variable's `pre` value.
    pub pre_reg: Vec<Reg>,
    /// Register of each held condition.
    pub cond_reg: Vec<Reg>,
    /// Unknown index of each variable, if it is one.
    pub unknown_of: Vec<Option<usize>>,
}

impl Layout {
    /// Lays out the registers of `dae` (before constants and temporaries).
    pub fn new(dae: &DaeSystem) -> (Layout, usize) {
        let n = dae.unknowns.len();
        let nv = dae.variables.len();
        let mut unknown_of = vec![None; nv];
        for (i, u) in dae.unknowns.iter().enumerate() {
            if u.var < nv {
                unknown_of[u.var] = Some(i);
            }
        }
        let y0 = FIXED;
        let yp0 = y0 + n;
        let mut next = yp0 + n;
        let mut var_reg = vec![0; nv];
        for v in 0..nv {
            var_reg[v] = match unknown_of[v] {
                Some(i) => (y0 + i) as Reg,
                None => {
                    next += 1;
                    (next - 1) as Reg
                }
            };
        }
        let pre_reg: Vec<Reg> = (0..nv).map(|v| (next + v) as Reg).collect();
        next += nv;
        let cond_reg: Vec<Reg> = (0..dae.conditions.len())
            .map(|k| (next + k) as Reg)
            .collect();
        next += dae.conditions.len();
        (
            Layout {
                n_unknowns: n,
                y0,
                yp0,
                var_reg,
                pre_reg,
                cond_reg,
                unknown_of,
            },
            next,
        )
    }

    /// Register of `der(v)` for an unknown `v`.
    pub fn der_reg(&self, v: VarId) -> Option<Reg> {
        self.unknown_of
            .get(v)
            .copied()
            .flatten()
            .map(|i| (self.yp0 + i) as Reg)
    }
}

/// One instruction: `d` is the destination register.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op {
    Copy {
        d: Reg,
        a: Reg,
    },
    Neg {
        d: Reg,
        a: Reg,
    },
    Not {
        d: Reg,
        a: Reg,
    },
    Add {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Sub {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Mul {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Div {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Pow {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Powi {
        d: Reg,
        a: Reg,
        n: i32,
    },
    Cmp {
        d: Reg,
        op: BinOp,
        a: Reg,
        b: Reg,
    },
    And {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Or {
        d: Reg,
        a: Reg,
        b: Reg,
    },
    Select {
        d: Reg,
        c: Reg,
        a: Reg,
        b: Reg,
    },
    Call1 {
        d: Reg,
        f: Builtin,
        a: Reg,
    },
    Call2 {
        d: Reg,
        f: Builtin,
        a: Reg,
        b: Reg,
    },
    Interp1 {
        d: Reg,
        table: u32,
        column: u32,
        x: Reg,
        deriv: u8,
    },
    Interp2 {
        d: Reg,
        table: u32,
        u1: Reg,
        u2: Reg,
        deriv: u8,
    },
    Sample {
        d: Reg,
        start: Reg,
        interval: Reg,
    },
    /// `d = Σ k·x` over `terms[start..start + len]` of the program.
    Lin {
        d: Reg,
        start: u32,
        len: u32,
    },
    /// `d = f(x...)` of a user-defined function: `terms[start]` holds the function (see
    /// [`pack_func`]) and the registers of `terms[start + 1..start + len]` are the arguments
    /// (their coefficients are unused). Kept out of the instruction so that `Op` stays small.
    Fn {
        d: Reg,
        start: u32,
        len: u32,
    },
}

/// A function reference stored in the coefficient of a term (as the bits of an `f64`).
fn pack_func(f: FuncRef) -> f64 {
    f64::from_bits(u64::from(f.id) | (u64::from(f.order) << 32) | (u64::from(f.output) << 40))
}

/// The function reference stored by [`pack_func`].
fn unpack_func(x: f64) -> FuncRef {
    let b = x.to_bits();
    FuncRef {
        id: b as u32,
        order: (b >> 32) as u8,
        output: (b >> 40) as u16,
    }
}

impl Op {
    fn dest_mut(&mut self) -> &mut Reg {
        match self {
            Op::Copy { d, .. }
            | Op::Neg { d, .. }
            | Op::Not { d, .. }
            | Op::Add { d, .. }
            | Op::Sub { d, .. }
            | Op::Mul { d, .. }
            | Op::Div { d, .. }
            | Op::Pow { d, .. }
            | Op::Powi { d, .. }
            | Op::Cmp { d, .. }
            | Op::And { d, .. }
            | Op::Or { d, .. }
            | Op::Select { d, .. }
            | Op::Call1 { d, .. }
            | Op::Call2 { d, .. }
            | Op::Interp1 { d, .. }
            | Op::Interp2 { d, .. }
            | Op::Sample { d, .. }
            | Op::Lin { d, .. }
            | Op::Fn { d, .. } => d,
        }
    }
}

impl Op {
    /// Calls `f` with every register the instruction reads (`terms` are the program's).
    fn for_each_source(&self, terms: &[(f64, Reg)], mut f: impl FnMut(Reg)) {
        match *self {
            Op::Copy { a, .. }
            | Op::Neg { a, .. }
            | Op::Not { a, .. }
            | Op::Powi { a, .. }
            | Op::Call1 { a, .. } => f(a),
            Op::Add { a, b, .. }
            | Op::Sub { a, b, .. }
            | Op::Mul { a, b, .. }
            | Op::Div { a, b, .. }
            | Op::Pow { a, b, .. }
            | Op::Cmp { a, b, .. }
            | Op::And { a, b, .. }
            | Op::Or { a, b, .. }
            | Op::Call2 { a, b, .. } => {
                f(a);
                f(b);
            }
            Op::Select { c, a, b, .. } => {
                f(c);
                f(a);
                f(b);
            }
            Op::Interp1 { x, .. } => f(x),
            Op::Interp2 { u1, u2, .. } => {
                f(u1);
                f(u2);
            }
            Op::Sample {
                start, interval, ..
            } => {
                f(TIME);
                f(EVENT);
                f(start);
                f(interval);
            }
            Op::Lin { start, len, .. } => {
                for &(_, x) in &terms[start as usize..(start + len) as usize] {
                    f(x);
                }
            }
            Op::Fn { start, len, .. } => {
                for &(_, x) in &terms[start as usize + 1..(start + len) as usize] {
                    f(x);
                }
            }
        }
    }
}

/// A straight-line register program.
#[derive(Debug, Clone, Default)]
pub struct Program {
    /// Instructions in execution order.
    pub ops: Vec<Op>,
    /// Coefficients and registers of the linear combinations (`Op::Lin`) and the arguments
    /// of function calls (`Op::Fn`).
    pub terms: Vec<(f64, Reg)>,
    /// The model's functions, when the program calls one.
    pub functions: Option<Arc<Functions>>,
}

fn truth(x: f64) -> bool {
    x != 0.0 && !x.is_nan()
}

fn b(x: bool) -> f64 {
    if x {
        1.0
    } else {
        0.0
    }
}

pub(crate) fn call1(f: Builtin, x: f64) -> f64 {
    use Builtin::*;
    match f {
        Sin => x.sin(),
        Cos => x.cos(),
        Tan => x.tan(),
        Asin => x.asin(),
        Acos => x.acos(),
        Atan => x.atan(),
        Sinh => x.sinh(),
        Cosh => x.cosh(),
        Tanh => x.tanh(),
        Exp => x.exp(),
        Log => x.ln(),
        Log10 => x.log10(),
        Sqrt => x.sqrt(),
        Abs => x.abs(),
        Sign => {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        Floor | Integer => x.floor(),
        Ceil => x.ceil(),
        // Two-argument functions never reach here (the builder checks arity).
        Atan2 | Min | Max | Mod | Rem | Div => f64::NAN,
    }
}

pub(crate) fn call2(f: Builtin, x: f64, y: f64) -> f64 {
    use Builtin::*;
    match f {
        Atan2 => x.atan2(y),
        Min => x.min(y),
        Max => x.max(y),
        Mod => x - (x / y).floor() * y,
        Rem => x - (x / y).trunc() * y,
        Div => (x / y).trunc(),
        _ => f64::NAN,
    }
}

pub(crate) fn cmp(op: BinOp, a: f64, b_: f64) -> f64 {
    b(match op {
        BinOp::Lt => a < b_,
        BinOp::Le => a <= b_,
        BinOp::Gt => a > b_,
        BinOp::Ge => a >= b_,
        BinOp::Eq => a == b_,
        _ => a != b_,
    })
}

/// Linear interpolation in `column` against column 0, linear extrapolation at both ends;
/// `deriv = 1` gives the slope of the segment used instead.
pub(crate) fn interp1(t: &Table, column: usize, x: f64, deriv: u8) -> f64 {
    let rows = &t.rows;
    let n = rows.len();
    let at = |i: usize, c: usize| rows[i].get(c).copied().unwrap_or(f64::NAN);
    if n == 0 {
        return f64::NAN;
    }
    if n == 1 {
        return if deriv > 0 { 0.0 } else { at(0, column) };
    }
    // Segment [i, i+1]: the one containing x, or the first/last one outside the range.
    let i =
        match rows.binary_search_by(|r| r[0].partial_cmp(&x).unwrap_or(std::cmp::Ordering::Less)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        };
    let (x0, x1) = (at(i, 0), at(i + 1, 0));
    let (y0, y1) = (at(i, column), at(i + 1, column));
    if x1 == x0 {
        return if deriv > 0 { 0.0 } else { y1 };
    }
    let slope = (y1 - y0) / (x1 - x0);
    if deriv > 0 {
        slope
    } else {
        y0 + slope * (x - x0)
    }
}

/// Position of `u` among the breakpoints `key(0..n)`: segment index, weight, and whether `u`
/// was clamped (outside the range, where the derivative is zero).
fn locate(n: usize, key: &dyn Fn(usize) -> f64, u: f64) -> (usize, f64, f64, bool) {
    if n == 1 {
        return (0, 0.0, 1.0, true);
    }
    let (lo, hi) = (key(0), key(n - 1));
    let clamped = u < lo || u > hi;
    let u = u.clamp(lo, hi.max(lo));
    let mut i = 0;
    while i + 2 < n && key(i + 1) <= u {
        i += 1;
    }
    let (a, b_) = (key(i), key(i + 1));
    let w = if b_ == a { 0.0 } else { (u - a) / (b_ - a) };
    (i, w, b_ - a, clamped)
}

/// Bilinear interpolation, abscissae clamped to the table range; `deriv` 1 or 2 gives the
/// partial derivative with respect to `u1` or `u2` (zero where clamped).
pub(crate) fn interp2(t: &Table, u1: f64, u2: f64, deriv: u8) -> f64 {
    let rows = &t.rows;
    if rows.len() < 2 || rows[0].len() < 2 {
        return f64::NAN;
    }
    let nr = rows.len() - 1;
    let nc = rows[0].len() - 1;
    let (i, wi, di, ci) = locate(nr, &|k| rows[k + 1][0], u1);
    let (j, wj, dj, cj) = locate(nc, &|k| rows[0][k + 1], u2);
    let v = |r: usize, c: usize| {
        rows.get(r + 1)
            .and_then(|row| row.get(c + 1))
            .copied()
            .unwrap_or(f64::NAN)
    };
    let (i1, j1) = ((i + 1).min(nr - 1), (j + 1).min(nc - 1));
    let top = v(i, j) * (1.0 - wj) + v(i, j1) * wj;
    let bot = v(i1, j) * (1.0 - wj) + v(i1, j1) * wj;
    match deriv {
        0 => top * (1.0 - wi) + bot * wi,
        1 if ci || di == 0.0 => 0.0,
        1 => (bot - top) / di,
        _ if cj || dj == 0.0 => 0.0,
        _ => {
            let left = v(i, j) * (1.0 - wi) + v(i1, j) * wi;
            let right = v(i, j1) * (1.0 - wi) + v(i1, j1) * wi;
            (right - left) / dj
        }
    }
}

fn sample(t: f64, start: f64, interval: f64, event: f64) -> f64 {
    if event == 0.0 || interval <= 0.0 || t < start - 1e-9 * (1.0 + t.abs()) {
        return 0.0;
    }
    let k = ((t - start) / interval).round();
    b((t - (start + k * interval)).abs() <= 1e-9 * (1.0 + t.abs()))
}

impl Program {
    /// The instructions of `self` that the values of `outputs` depend on, in their order: run
    /// on the same register file, the slice leaves `outputs` as the whole program would.
    /// Registers a kept instruction reads but no earlier instruction writes are inputs.
    pub fn slice(&self, outputs: &[Reg]) -> Program {
        // registers live below the current instruction, as a dense bitmap
        let mut top = outputs.iter().copied().max().unwrap_or(0);
        for op in &self.ops {
            let mut op = *op;
            top = top.max(*op.dest_mut());
            op.for_each_source(&self.terms, |r| top = top.max(r));
        }
        let mut live = vec![false; top as usize + 1];
        for &r in outputs {
            live[r as usize] = true;
        }
        let mut keep = vec![false; self.ops.len()];
        for (i, op) in self.ops.iter().enumerate().rev() {
            let mut op = *op;
            let d = *op.dest_mut() as usize;
            if live[d] {
                live[d] = false;
                keep[i] = true;
                op.for_each_source(&self.terms, |r| live[r as usize] = true);
            }
        }
        let mut out = Program {
            functions: self.functions.clone(),
            ..Program::default()
        };
        for (op, _) in self.ops.iter().zip(&keep).filter(|(_, &k)| k) {
            let mut op = *op;
            if let Op::Lin { start, len, .. } | Op::Fn { start, len, .. } = &mut op {
                let from = *start as usize;
                *start = out.terms.len() as u32;
                out.terms
                    .extend_from_slice(&self.terms[from..from + *len as usize]);
            }
            out.ops.push(op);
        }
        out
    }

    /// Every register an instruction reads, each once, in first-use order.
    pub fn sources(&self) -> Vec<Reg> {
        let mut seen = HashSet::default();
        let mut out = Vec::new();
        for op in &self.ops {
            op.for_each_source(&self.terms, |r| {
                if seen.insert(r) {
                    out.push(r);
                }
            });
        }
        out
    }

    /// Whether an instruction reads a register in `regs`.
    pub fn reads_any(&self, regs: std::ops::Range<Reg>) -> bool {
        let mut hit = false;
        for op in &self.ops {
            op.for_each_source(&self.terms, |r| hit |= regs.contains(&r));
        }
        hit
    }

    /// Runs the program on `regs`.
    #[inline]
    pub fn run(&self, regs: &mut [f64], tables: &[Table]) {
        // the last calls of this run: the other outputs of a call (the elements of an array
        // or record result) are read from here instead of running the function again
        let mut calls = RecentCalls::default();
        for op in &self.ops {
            match *op {
                Op::Copy { d, a } => regs[d as usize] = regs[a as usize],
                Op::Neg { d, a } => regs[d as usize] = -regs[a as usize],
                Op::Not { d, a } => regs[d as usize] = b(!truth(regs[a as usize])),
                Op::Add { d, a, b: c } => regs[d as usize] = regs[a as usize] + regs[c as usize],
                Op::Sub { d, a, b: c } => regs[d as usize] = regs[a as usize] - regs[c as usize],
                Op::Mul { d, a, b: c } => regs[d as usize] = regs[a as usize] * regs[c as usize],
                Op::Div { d, a, b: c } => regs[d as usize] = regs[a as usize] / regs[c as usize],
                Op::Pow { d, a, b: c } => {
                    regs[d as usize] = regs[a as usize].powf(regs[c as usize])
                }
                Op::Powi { d, a, n } => regs[d as usize] = regs[a as usize].powi(n),
                Op::Cmp { d, op, a, b: c } => {
                    regs[d as usize] = cmp(op, regs[a as usize], regs[c as usize])
                }
                Op::And { d, a, b: c } => {
                    regs[d as usize] = b(truth(regs[a as usize]) && truth(regs[c as usize]))
                }
                Op::Or { d, a, b: c } => {
                    regs[d as usize] = b(truth(regs[a as usize]) || truth(regs[c as usize]))
                }
                Op::Select { d, c, a, b: e } => {
                    regs[d as usize] = if truth(regs[c as usize]) {
                        regs[a as usize]
                    } else {
                        regs[e as usize]
                    }
                }
                Op::Call1 { d, f, a } => regs[d as usize] = call1(f, regs[a as usize]),
                Op::Call2 { d, f, a, b: c } => {
                    regs[d as usize] = call2(f, regs[a as usize], regs[c as usize])
                }
                Op::Interp1 {
                    d,
                    table,
                    column,
                    x,
                    deriv,
                } => {
                    regs[d as usize] = tables.get(table as usize).map_or(f64::NAN, |t| {
                        interp1(t, column as usize, regs[x as usize], deriv)
                    })
                }
                Op::Interp2 {
                    d,
                    table,
                    u1,
                    u2,
                    deriv,
                } => {
                    regs[d as usize] = tables.get(table as usize).map_or(f64::NAN, |t| {
                        interp2(t, regs[u1 as usize], regs[u2 as usize], deriv)
                    })
                }
                Op::Lin { d, start, len } => {
                    let (start, len) = (start as usize, len as usize);
                    // Two accumulators halve the chain of dependent additions.
                    let (mut a0, mut a1) = (0.0, 0.0);
                    let mut pairs = self.terms[start..start + len].chunks_exact(2);
                    for p in &mut pairs {
                        a0 += p[0].0 * regs[p[0].1 as usize];
                        a1 += p[1].0 * regs[p[1].1 as usize];
                    }
                    if let [(k, x)] = pairs.remainder() {
                        a0 += k * regs[*x as usize];
                    }
                    regs[d as usize] = a0 + a1;
                }
                Op::Fn { d, start, len } => {
                    let f = unpack_func(self.terms[start as usize].0);
                    let (start, len) = (start as usize + 1, len as usize - 1);
                    let mut buf = [0.0; 16];
                    let mut long = Vec::new();
                    let args: &mut [f64] = if len <= buf.len() {
                        &mut buf[..len]
                    } else {
                        long.resize(len, 0.0);
                        &mut long
                    };
                    for (a, &(_, x)) in args.iter_mut().zip(&self.terms[start..start + len]) {
                        *a = regs[x as usize];
                    }
                    regs[d as usize] = match &self.functions {
                        Some(fs) => calls.output(fs, f, args),
                        None => f64::NAN,
                    };
                }
                Op::Sample { d, start, interval } => {
                    regs[d as usize] = sample(
                        regs[TIME as usize],
                        regs[start as usize],
                        regs[interval as usize],
                        regs[EVENT as usize],
                    )
                }
            }
        }
    }
}

/// The inputs and all outputs of the last few function calls of one program run.
#[derive(Default)]
struct RecentCalls {
    /// The function (its output field 0), the inputs and the outputs of each call.
    entries: Vec<(FuncRef, Vec<f64>, Vec<f64>)>,
    /// The entry the next new call replaces, once all are in use.
    next: usize,
}

impl RecentCalls {
    /// Most calls remembered.
    const SIZE: usize = 4;

    /// Output `f.output` of the call of `f` on `args`, from a remembered call with the same
    /// inputs (bit for bit; functions are pure) or else by running it.
    fn output(&mut self, fs: &Functions, f: FuncRef, args: &[f64]) -> f64 {
        let base = FuncRef { output: 0, ..f };
        let same = |xs: &[f64]| {
            xs.len() == args.len() && xs.iter().zip(args).all(|(a, b)| a.to_bits() == b.to_bits())
        };
        let k = match self
            .entries
            .iter()
            .position(|(g, xs, _)| *g == base && same(xs))
        {
            Some(k) => k,
            None => {
                let entry = (base, args.to_vec(), fs.call_all(f, args));
                if self.entries.len() < Self::SIZE {
                    self.entries.push(entry);
                    self.entries.len() - 1
                } else {
                    let k = self.next;
                    self.entries[k] = entry;
                    self.next = (k + 1) % Self::SIZE;
                    k
                }
            }
        };
        self.entries[k]
            .2
            .get(f.output as usize)
            .copied()
            .unwrap_or(f64::NAN)
    }
}

/// Key of a pure operation for common-subexpression sharing.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Key {
    Lin(Vec<(u64, Reg)>),
    Un(u8, Reg),
    Bin(u8, Reg, Reg),
    Cmp(BinOp, Reg, Reg),
    Powi(Reg, i32),
    Sel(Reg, Reg, Reg),
    Call1(Builtin, Reg),
    Call2(Builtin, Reg, Reg),
    Interp1(usize, usize, Reg, u8),
    Interp2(usize, Reg, Reg, u8),
    Sample(Reg, Reg),
    Fn(FuncRef, Vec<Reg>),
}

/// Builds programs over one register file: constant pool, temporaries, CSE scopes.
#[derive(Debug, Clone)]
pub struct TapeBuilder {
    /// Register layout of the model.
    pub layout: Layout,
    next: usize,
    consts: HashMap<u64, Reg>,
    const_val: HashMap<Reg, f64>,
    memo: HashMap<Key, Reg>,
    last: Option<(Key, Reg)>,
    functions: Arc<Functions>,
}

/// Something an expression cannot be compiled from.
#[derive(Debug, Clone, PartialEq)]
pub struct CompileError(pub String);

impl TapeBuilder {
    /// A builder for `dae`'s variables.
    pub fn new(dae: &DaeSystem) -> TapeBuilder {
        let (layout, next) = Layout::new(dae);
        TapeBuilder {
            layout,
            next,
            consts: HashMap::default(),
            const_val: HashMap::default(),
            memo: HashMap::default(),
            last: None,
            functions: Arc::new(dae.functions.clone()),
        }
    }

    /// Number of registers used so far.
    pub fn n_regs(&self) -> usize {
        self.next
    }

    /// The constants to store in a fresh register file.
    pub fn constants(&self) -> Vec<(Reg, f64)> {
        self.const_val.iter().map(|(&r, &v)| (r, v)).collect()
    }

    /// Starts a new CSE scope (values of the previous scope are no longer reused).
    pub fn new_scope(&mut self) {
        self.memo.clear();
        self.last = None;
    }

    /// A register holding the constant `v`.
    pub fn constant(&mut self, v: f64) -> Reg {
        let key = v.to_bits();
        if let Some(&r) = self.consts.get(&key) {
            return r;
        }
        let r = self.fresh();
        self.consts.insert(key, r);
        self.const_val.insert(r, v);
        r
    }

    fn fresh(&mut self) -> Reg {
        self.next += 1;
        (self.next - 1) as Reg
    }

    fn cval(&self, r: Reg) -> Option<f64> {
        self.const_val.get(&r).copied()
    }

    fn emit(&mut self, prog: &mut Program, key: Key, make: impl FnOnce(Reg) -> Op) -> Reg {
        if let Some(&r) = self.memo.get(&key) {
            self.last = None;
            return r;
        }
        let d = self.fresh();
        prog.ops.push(make(d));
        self.memo.insert(key.clone(), d);
        self.last = Some((key, d));
        d
    }

    /// Compiles `e` and stores its value in `target` (an assignment's variable register).
    pub fn compile_into(
        &mut self,
        e: &Expr,
        target: Reg,
        prog: &mut Program,
    ) -> Result<(), CompileError> {
        let r = self.compile(e, prog)?;
        if let (Some((key, lr)), Some(last)) = (self.last.take(), prog.ops.last_mut()) {
            if lr == r && *last.dest_mut() == r {
                *last.dest_mut() = target;
                self.memo.insert(key, target);
                self.last = None;
                return Ok(());
            }
        }
        if r != target {
            prog.ops.push(Op::Copy { d: target, a: r });
        }
        self.last = None;
        Ok(())
    }

    /// `a + b` with folding.
    pub fn add(&mut self, prog: &mut Program, a: Reg, c: Reg) -> Reg {
        match (self.cval(a), self.cval(c)) {
            (Some(x), Some(y)) => self.constant(x + y),
            (Some(0.0), _) => c,
            (_, Some(0.0)) => a,
            _ => {
                let (a, c) = if a <= c { (a, c) } else { (c, a) };
                self.emit(prog, Key::Bin(0, a, c), |d| Op::Add { d, a, b: c })
            }
        }
    }

    /// `a * b` with folding.
    pub fn mul(&mut self, prog: &mut Program, a: Reg, c: Reg) -> Reg {
        match (self.cval(a), self.cval(c)) {
            (Some(x), Some(y)) => self.constant(x * y),
            (Some(1.0), _) => c,
            (_, Some(1.0)) => a,
            (Some(0.0), _) => a,
            (_, Some(0.0)) => c,
            _ => {
                let (a, c) = if a <= c { (a, c) } else { (c, a) };
                self.emit(prog, Key::Bin(2, a, c), |d| Op::Mul { d, a, b: c })
            }
        }
    }

    fn sub(&mut self, prog: &mut Program, a: Reg, c: Reg) -> Reg {
        match (self.cval(a), self.cval(c)) {
            (Some(x), Some(y)) => self.constant(x - y),
            (_, Some(0.0)) => a,
            (Some(0.0), _) => self.neg(prog, c),
            _ => self.emit(prog, Key::Bin(1, a, c), |d| Op::Sub { d, a, b: c }),
        }
    }

    fn neg(&mut self, prog: &mut Program, a: Reg) -> Reg {
        match self.cval(a) {
            Some(x) => self.constant(-x),
            None => self.emit(prog, Key::Un(0, a), |d| Op::Neg { d, a }),
        }
    }

    /// Adds `scale·e` to a linear form (terms and constant), compiling non-linear parts.
    fn collect_linear(
        &mut self,
        e: &Expr,
        scale: f64,
        terms: &mut Vec<(f64, Reg)>,
        c0: &mut f64,
        prog: &mut Program,
    ) -> Result<(), CompileError> {
        match e {
            Expr::Binary(BinOp::Add, a, b_) => {
                self.collect_linear(a, scale, terms, c0, prog)?;
                self.collect_linear(b_, scale, terms, c0, prog)
            }
            Expr::Binary(BinOp::Sub, a, b_) => {
                self.collect_linear(a, scale, terms, c0, prog)?;
                self.collect_linear(b_, -scale, terms, c0, prog)
            }
            Expr::Neg(a) => self.collect_linear(a, -scale, terms, c0, prog),
            Expr::Binary(BinOp::Mul, a, b_) if a.as_const().is_some() => {
                self.collect_linear(b_, scale * a.as_const().unwrap_or(1.0), terms, c0, prog)
            }
            Expr::Binary(BinOp::Mul, a, b_) if b_.as_const().is_some() => {
                self.collect_linear(a, scale * b_.as_const().unwrap_or(1.0), terms, c0, prog)
            }
            Expr::Binary(BinOp::Div, a, b_) if b_.as_const().is_some_and(|k| k != 0.0) => {
                self.collect_linear(a, scale / b_.as_const().unwrap_or(1.0), terms, c0, prog)
            }
            _ => {
                let r = self.compile_node(e, prog)?;
                match self.cval(r) {
                    Some(k) => *c0 += scale * k,
                    None => match terms.iter_mut().find(|t| t.1 == r) {
                        Some(t) => t.0 += scale,
                        None => terms.push((scale, r)),
                    },
                }
                Ok(())
            }
        }
    }

    /// Emits a linear form as the cheapest op: a register, a negation, a sum, a difference or `Lin`.
    fn emit_linear(&mut self, mut terms: Vec<(f64, Reg)>, c0: f64, prog: &mut Program) -> Reg {
        terms.retain(|t| t.0 != 0.0);
        if c0 != 0.0 {
            let one = self.constant(1.0);
            terms.push((c0, one));
        }
        match terms[..] {
            [] => self.constant(0.0),
            [(1.0, r)] => r,
            [(-1.0, r)] => self.neg(prog, r),
            [(k, r)] => {
                let kr = self.constant(k);
                self.mul(prog, kr, r)
            }
            [(k1, a), (k2, b_)] if k1 == 1.0 && k2 == 1.0 => self.add(prog, a, b_),
            [(k1, a), (k2, b_)] if k1 == 1.0 && k2 == -1.0 => self.sub(prog, a, b_),
            [(k1, a), (k2, b_)] if k1 == -1.0 && k2 == 1.0 => self.sub(prog, b_, a),
            _ => {
                let key = Key::Lin(terms.iter().map(|&(k, r)| (k.to_bits(), r)).collect());
                let start = prog.terms.len() as u32;
                let len = terms.len() as u32;
                if self.memo.contains_key(&key) {
                    return self.emit(prog, key, |_| Op::Lin { d: 0, start, len });
                }
                prog.terms.extend_from_slice(&terms);
                self.emit(prog, key, |d| Op::Lin { d, start, len })
            }
        }
    }

    /// Compiles `e`, returning the register that holds its value.
    pub fn compile(&mut self, e: &Expr, prog: &mut Program) -> Result<Reg, CompileError> {
        let linear_root = match e {
            Expr::Binary(BinOp::Add | BinOp::Sub, ..) | Expr::Neg(_) => true,
            Expr::Binary(BinOp::Mul, a, b_) => a.as_const().is_some() || b_.as_const().is_some(),
            _ => false,
        };
        if linear_root {
            let mut terms = Vec::new();
            let mut c0 = 0.0;
            self.collect_linear(e, 1.0, &mut terms, &mut c0, prog)?;
            return Ok(self.emit_linear(terms, c0, prog));
        }
        self.compile_node(e, prog)
    }

    /// Compiles one node (children through [`TapeBuilder::compile`]).
    fn compile_node(&mut self, e: &Expr, prog: &mut Program) -> Result<Reg, CompileError> {
        let lay = &self.layout;
        let r = match e {
            Expr::Const(c) => self.constant(*c),
            Expr::Time => TIME,
            Expr::Initial => INITIAL,
            Expr::Terminal => self.constant(0.0),
            Expr::Var(v) => *lay
                .var_reg
                .get(*v)
                .ok_or_else(|| CompileError(format!("variable index {v} out of range")))?,
            Expr::Pre(v) => *lay
                .pre_reg
                .get(*v)
                .ok_or_else(|| CompileError(format!("variable index {v} out of range")))?,
            Expr::Cond(k) => *lay
                .cond_reg
                .get(*k)
                .ok_or_else(|| CompileError(format!("condition index {k} out of range")))?,
            Expr::Der(inner) => match **inner {
                Expr::Var(v) => lay.der_reg(v).ok_or_else(|| {
                    CompileError(format!("der() of variable {v}, which is not an unknown"))
                })?,
                _ => return Err(CompileError("der() of an expression".into())),
            },
            Expr::NoEvent(a) | Expr::Smooth(_, a) => self.compile(a, prog)?,
            Expr::Neg(a) => {
                let a = self.compile(a, prog)?;
                self.neg(prog, a)
            }
            Expr::Not(a) => {
                let a = self.compile(a, prog)?;
                match self.cval(a) {
                    Some(x) => self.constant(b(!truth(x))),
                    None => self.emit(prog, Key::Un(1, a), |d| Op::Not { d, a }),
                }
            }
            Expr::Binary(op, x, y) => {
                if *op == BinOp::Pow {
                    if let Some(n) = y.as_const() {
                        if n.fract() == 0.0 && n.abs() <= 64.0 {
                            let a = self.compile(x, prog)?;
                            let n = n as i32;
                            return Ok(match (n, self.cval(a)) {
                                (_, Some(c)) => self.constant(c.powi(n)),
                                (0, _) => self.constant(1.0),
                                (1, _) => a,
                                (2, _) => self.mul(prog, a, a),
                                _ => self.emit(prog, Key::Powi(a, n), |d| Op::Powi { d, a, n }),
                            });
                        }
                    }
                }
                let a = self.compile(x, prog)?;
                let c = self.compile(y, prog)?;
                match op {
                    BinOp::Add => self.add(prog, a, c),
                    BinOp::Sub => self.sub(prog, a, c),
                    BinOp::Mul => self.mul(prog, a, c),
                    BinOp::Div => match (self.cval(a), self.cval(c)) {
                        (Some(p), Some(q)) if q != 0.0 => self.constant(p / q),
                        (_, Some(1.0)) => a,
                        _ => self.emit(prog, Key::Bin(3, a, c), |d| Op::Div { d, a, b: c }),
                    },
                    BinOp::Pow => self.emit(prog, Key::Bin(4, a, c), |d| Op::Pow { d, a, b: c }),
                    BinOp::And => self.emit(prog, Key::Bin(5, a, c), |d| Op::And { d, a, b: c }),
                    BinOp::Or => self.emit(prog, Key::Bin(6, a, c), |d| Op::Or { d, a, b: c }),
                    rel => {
                        let rel = *rel;
                        self.emit(prog, Key::Cmp(rel, a, c), |d| Op::Cmp {
                            d,
                            op: rel,
                            a,
                            b: c,
                        })
                    }
                }
            }
            Expr::Call(f, args) => {
                if args.len() != f.arity() {
                    return Err(CompileError(format!(
                        "{}() takes {} arguments",
                        f.name(),
                        f.arity()
                    )));
                }
                let f = *f;
                let a = self.compile(&args[0], prog)?;
                if args.len() == 2 {
                    let c = self.compile(&args[1], prog)?;
                    match (self.cval(a), self.cval(c)) {
                        (Some(x), Some(y)) => self.constant(call2(f, x, y)),
                        _ => self.emit(prog, Key::Call2(f, a, c), |d| Op::Call2 { d, f, a, b: c }),
                    }
                } else {
                    match self.cval(a) {
                        Some(x) => self.constant(call1(f, x)),
                        None => self.emit(prog, Key::Call1(f, a), |d| Op::Call1 { d, f, a }),
                    }
                }
            }
            Expr::Fn(f, args) => {
                let func = self
                    .functions
                    .get(*f)
                    .ok_or_else(|| CompileError(format!("no compiled function for call {f:?}")))?;
                if func.n_inputs != args.len() {
                    return Err(CompileError(format!(
                        "{} takes {} arguments",
                        func.name, func.n_inputs
                    )));
                }
                let mut regs = Vec::with_capacity(args.len());
                for a in args {
                    regs.push(self.compile(a, prog)?);
                }
                let vals: Option<Vec<f64>> = regs.iter().map(|&r| self.cval(r)).collect();
                match vals {
                    Some(xs) => {
                        let y = self.functions.call(*f, &xs);
                        self.constant(y)
                    }
                    None => {
                        if prog.functions.is_none() {
                            prog.functions = Some(Arc::clone(&self.functions));
                        }
                        let f = *f;
                        let key = Key::Fn(f, regs.clone());
                        if let Some(&r) = self.memo.get(&key) {
                            self.last = None;
                            return Ok(r);
                        }
                        let start = prog.terms.len() as u32;
                        let len = regs.len() as u32 + 1;
                        prog.terms.push((pack_func(f), 0));
                        prog.terms.extend(regs.iter().map(|&r| (0.0, r)));
                        self.emit(prog, key, |d| Op::Fn { d, start, len })
                    }
                }
            }
            Expr::If(c, x, y) => {
                let c = self.compile(c, prog)?;
                if let Some(cv) = self.cval(c) {
                    return self.compile(if truth(cv) { x } else { y }, prog);
                }
                let a = self.compile(x, prog)?;
                let e2 = self.compile(y, prog)?;
                if a == e2 {
                    a
                } else {
                    self.emit(prog, Key::Sel(c, a, e2), |d| Op::Select { d, c, a, b: e2 })
                }
            }
            Expr::Sample(s, i) => {
                let start = self.compile(s, prog)?;
                let interval = self.compile(i, prog)?;
                self.emit(prog, Key::Sample(start, interval), |d| Op::Sample {
                    d,
                    start,
                    interval,
                })
            }
            Expr::Interp1 {
                table,
                column,
                x,
                deriv,
            } => {
                let x = self.compile(x, prog)?;
                let (table, column, deriv) = (*table, *column, *deriv);
                self.emit(prog, Key::Interp1(table, column, x, deriv), |d| {
                    Op::Interp1 {
                        d,
                        table: table as u32,
                        column: column as u32,
                        x,
                        deriv,
                    }
                })
            }
            Expr::Interp2 {
                table,
                u1,
                u2,
                deriv,
            } => {
                let (u1, u2) = (self.compile(u1, prog)?, self.compile(u2, prog)?);
                let (table, deriv) = (*table, *deriv);
                self.emit(prog, Key::Interp2(table, u1, u2, deriv), |d| Op::Interp2 {
                    d,
                    table: table as u32,
                    u1,
                    u2,
                    deriv,
                })
            }
        };
        Ok(r)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn instructions_stay_small_and_function_references_round_trip() {
        assert!(std::mem::size_of::<Op>() <= 20);
        let f = FuncRef {
            id: 70_000,
            order: 3,
            output: 513,
        };
        assert_eq!(unpack_func(pack_func(f)), f);
    }

    use super::*;
    use hmcc_compiler::dae::VarRole;

    fn table(rows: Vec<Vec<f64>>) -> Table {
        Table {
            name: "t".into(),
            rows,
        }
    }

    /// A hand-written program with a reused temporary, a linear combination and dead ops.
    #[test]
    fn slice_keeps_exactly_the_dependencies_of_its_outputs() {
        let p = Program {
            ops: vec![
                Op::Mul { d: 10, a: 4, b: 5 },  // t = y0·y1
                Op::Add { d: 11, a: 10, b: 6 }, // out1 = t + y2
                Op::Neg { d: 10, a: 7 },        // t = -y3 (the temporary reused)
                Op::Lin {
                    d: 12,
                    start: 0,
                    len: 2,
                }, // out2 = 2·t - y0
                Op::Call1 {
                    d: 13,
                    f: Builtin::Sin,
                    a: 8,
                }, // dead for out2
            ],
            terms: vec![(2.0, 10), (-1.0, 4)],
            functions: None,
        };
        let s = p.slice(&[12]);
        assert_eq!(
            s.ops,
            vec![
                Op::Neg { d: 10, a: 7 },
                Op::Lin {
                    d: 12,
                    start: 0,
                    len: 2
                }
            ]
        );
        assert_eq!(s.terms, p.terms);
        let both = p.slice(&[11, 12]);
        assert_eq!(both.ops.len(), 4);
        let mut full = vec![
            0.0, 0.0, 0.0, 0.0, 1.5, -2.0, 0.25, 3.0, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        let mut part = full.clone();
        p.run(&mut full, &[]);
        both.run(&mut part, &[]);
        assert_eq!((part[11], part[12]), (full[11], full[12]));
        assert_eq!(full[12], 2.0 * -3.0 - 1.5);
        assert_eq!(part[13], 0.0, "the dead sin was not run");
        assert!(p.slice(&[]).ops.is_empty());
        assert!(s.reads_any(7..8) && s.reads_any(4..5) && !s.reads_any(5..7));
        assert_eq!(s.sources(), vec![7, 10, 4]);
    }

    #[test]
    fn interp1_interpolates_and_extrapolates_linearly() {
        let t = table(vec![vec![0.0, 0.0], vec![1.0, 2.0], vec![3.0, 3.0]]);
        assert_eq!(interp1(&t, 1, 0.5, 0), 1.0);
        assert_eq!(interp1(&t, 1, 2.0, 0), 2.5);
        assert_eq!(interp1(&t, 1, -1.0, 0), -2.0);
        assert_eq!(interp1(&t, 1, 5.0, 0), 4.0);
        assert_eq!(interp1(&t, 1, 1.0, 0), 2.0);
        assert_eq!(interp1(&t, 1, 5.0, 1), 0.5);
        assert_eq!(interp1(&t, 1, -1.0, 1), 2.0);
    }

    #[test]
    fn interp2_is_bilinear_and_clamped() {
        // f(u1, u2) = u1 + 10 u2 on the grid u1 in {0, 1}, u2 in {0, 2}.
        let t = table(vec![
            vec![0.0, 0.0, 2.0],
            vec![0.0, 0.0, 20.0],
            vec![1.0, 1.0, 21.0],
        ]);
        assert!((interp2(&t, 0.5, 1.0, 0) - 10.5).abs() < 1e-12);
        assert!((interp2(&t, 2.0, 3.0, 0) - 21.0).abs() < 1e-12);
        assert!((interp2(&t, 0.5, 1.0, 1) - 1.0).abs() < 1e-12);
        assert!((interp2(&t, 0.5, 1.0, 2) - 10.0).abs() < 1e-12);
        assert_eq!(interp2(&t, 2.0, 1.0, 1), 0.0);
    }

    #[test]
    fn programs_fold_constants_and_share_subexpressions() {
        let dae = DaeSystem {
            variables: vec![hmcc_compiler::dae::DaeVariable {
                name: "x".into(),
                role: VarRole::Parameter,
                ty: hmcc_compiler::flat::ScalarType::Real,
                start: 2.0,
                nominal: 1.0,
                unit: None,
                description: None,
                declared: 0,
            }],
            ..Default::default()
        };
        let mut tb = TapeBuilder::new(&dae);
        let mut p = Program::default();
        let s = Expr::Call(Builtin::Sin, vec![Expr::Var(0)]);
        // sin(x)*sin(x) + (1 + 2) * x^2
        let e = Expr::add(
            Expr::mul(s.clone(), s),
            Expr::mul(
                Expr::add(Expr::Const(1.0), Expr::Const(2.0)),
                Expr::pow(Expr::Var(0), Expr::Const(2.0)),
            ),
        );
        let r = tb.compile(&e, &mut p).unwrap();
        // sin, mul, x*x, 3*(x*x), add
        assert_eq!(p.ops.len(), 5, "{:?}", p.ops);
        let mut regs = vec![0.0; tb.n_regs()];
        for (r, v) in tb.constants() {
            regs[r as usize] = v;
        }
        regs[tb.layout.var_reg[0] as usize] = 2.0;
        p.run(&mut regs, &[]);
        let want = 2f64.sin().powi(2) + 12.0;
        assert!((regs[r as usize] - want).abs() < 1e-14);
    }
}
