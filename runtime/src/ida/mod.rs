//! Safe wrapper around SUNDIALS IDA (6.x): the only module of the runtime with `unsafe`.
//!
//! Contract: [`Ida::new`] takes ownership of a [`Problem`] (residual, Jacobian and root
//! functions over plain slices) and owns every SUNDIALS object it creates — context, serial
//! vectors, a dense or sparse CSC matrix, the dense or KLU linear solver and the IDA memory —
//! freeing them on drop in the order IDA memory, linear solver, matrix, vectors, context.
//! Callbacks are `extern "C"` trampolines that catch panics (returning a fatal code). The
//! Jacobian is delivered as values in the order of a fixed [`CscPattern`]; the wrapper scatters
//! them into the dense or sparse matrix. IDA return codes become [`IdaError`]s.

mod ffi_klu;

use std::ffi::CStr;
use std::os::raw::{c_char, c_int, c_long, c_void};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr;

use sundials_sys as sys;

/// What a callback reports back to IDA.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CallbackResult {
    /// Success.
    Ok,
    /// A recoverable failure (IDA retries with a smaller step).
    Recoverable,
    /// An unrecoverable failure (IDA stops).
    Fatal,
}

impl CallbackResult {
    fn code(self) -> c_int {
        match self {
            CallbackResult::Ok => 0,
            CallbackResult::Recoverable => 1,
            CallbackResult::Fatal => -1,
        }
    }
}

/// IDA's largest method order (its default, which hmcc keeps): the degree of the
/// interpolating polynomial of a step is at most this.
pub const MAX_ORDER: usize = 5;

/// The functions IDA calls: `F(t, y, y') = 0`, its iteration matrix and the root functions.
pub trait Problem {
    /// Writes the residuals `F(t, y, y')` into `r`.
    fn residual(&mut self, t: f64, y: &[f64], yp: &[f64], r: &mut [f64]) -> CallbackResult;
    /// Writes `dF/dy + cj dF/dy'` at the nonzeros of the pattern given to [`Ida::new`] into
    /// `values` (same order as the pattern's row indices).
    fn jacobian(
        &mut self,
        t: f64,
        cj: f64,
        y: &[f64],
        yp: &[f64],
        values: &mut [f64],
    ) -> CallbackResult;
    /// Writes the root functions into `g`.
    fn roots(&mut self, t: f64, y: &[f64], yp: &[f64], g: &mut [f64]) -> CallbackResult;
}

/// A square sparsity pattern in compressed-column form.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CscPattern {
    /// Dimension.
    pub n: usize,
    /// `col_ptr[j]..col_ptr[j+1]` are the entries of column `j` (length `n + 1`).
    pub col_ptr: Vec<usize>,
    /// Row of each entry, ascending within a column.
    pub row_idx: Vec<usize>,
}

impl CscPattern {
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }
}

/// Which linear solver IDA uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinearSolverKind {
    /// SUNDIALS dense LU.
    Dense,
    /// KLU on a sparse CSC matrix.
    Klu,
}

/// Solver settings fixed at creation.
#[derive(Debug, Clone)]
pub struct IdaConfig {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance per unknown.
    pub atol: Vec<f64>,
    /// 1 for differential, 0 for algebraic unknowns.
    pub id: Vec<f64>,
    /// Number of root functions.
    pub n_roots: usize,
    /// Sparsity pattern of the iteration matrix.
    pub pattern: CscPattern,
    /// Linear solver.
    pub linear_solver: LinearSolverKind,
    /// Maximum internal steps per call.
    pub max_steps: i64,
    /// Largest step size (0 = unlimited).
    pub max_step: f64,
    /// Leave the algebraic unknowns out of the local error test (`IDASetSuppressAlg`).
    pub suppress_algebraic: bool,
}

/// Why a call to IDA returned successfully.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// Reached the requested output time (or, in one-step mode, took one step).
    Tout,
    /// Root functions vanished; `roots[i]` is +1 (rising), -1 (falling) or 0.
    RootFound {
        /// Per root function: direction of the crossing or 0.
        roots: Vec<i32>,
    },
    /// Reached the stop time exactly.
    TstopReached,
}

/// An IDA failure, with the time IDA had reached and its own message.
#[derive(Debug, Clone, PartialEq)]
pub enum IdaError {
    /// Creating or configuring a SUNDIALS object failed.
    Setup {
        /// The call that failed.
        call: &'static str,
        /// Its return flag.
        flag: i32,
    },
    /// `IDA_TOO_MUCH_WORK`: the step limit was hit before `tout`.
    TooMuchWork {
        /// Time reached.
        t: f64,
    },
    /// `IDA_TOO_MUCH_ACC`: the tolerances cannot be met.
    TooMuchAccuracy {
        /// Time reached.
        t: f64,
    },
    /// `IDA_ERR_FAIL`: repeated error test failures (or a minimum step).
    ErrFailure {
        /// Time reached.
        t: f64,
    },
    /// `IDA_CONV_FAIL` and related nonlinear solver failures.
    ConvFailure {
        /// Time reached.
        t: f64,
    },
    /// The linear solver setup or solve failed.
    LinearSolverFailure {
        /// IDA flag.
        flag: i32,
        /// Time reached.
        t: f64,
    },
    /// The residual function failed (unrecoverably or repeatedly).
    ResidualFailure {
        /// IDA flag.
        flag: i32,
        /// Time reached.
        t: f64,
    },
    /// The root function failed.
    RootFunctionFailure {
        /// IDA flag.
        flag: i32,
        /// Time reached.
        t: f64,
    },
    /// Any other flag.
    Other {
        /// IDA flag.
        flag: i32,
        /// Time reached.
        t: f64,
    },
}

impl IdaError {
    fn from_flag(flag: c_int, t: f64) -> IdaError {
        match flag {
            sys::IDA_TOO_MUCH_WORK => IdaError::TooMuchWork { t },
            sys::IDA_TOO_MUCH_ACC => IdaError::TooMuchAccuracy { t },
            sys::IDA_ERR_FAIL => IdaError::ErrFailure { t },
            sys::IDA_CONV_FAIL
            | sys::IDA_NLS_FAIL
            | sys::IDA_LINESEARCH_FAIL
            | sys::IDA_NO_RECOVERY => IdaError::ConvFailure { t },
            sys::IDA_LINIT_FAIL | sys::IDA_LSETUP_FAIL | sys::IDA_LSOLVE_FAIL => {
                IdaError::LinearSolverFailure { flag, t }
            }
            sys::IDA_RES_FAIL | sys::IDA_REP_RES_ERR | sys::IDA_FIRST_RES_FAIL => {
                IdaError::ResidualFailure { flag, t }
            }
            sys::IDA_RTFUNC_FAIL => IdaError::RootFunctionFailure { flag, t },
            _ => IdaError::Other { flag, t },
        }
    }

    /// The time IDA had reached, if the failure happened while integrating.
    pub fn time(&self) -> Option<f64> {
        match self {
            IdaError::Setup { .. } => None,
            IdaError::TooMuchWork { t }
            | IdaError::TooMuchAccuracy { t }
            | IdaError::ErrFailure { t }
            | IdaError::ConvFailure { t }
            | IdaError::LinearSolverFailure { t, .. }
            | IdaError::ResidualFailure { t, .. }
            | IdaError::RootFunctionFailure { t, .. }
            | IdaError::Other { t, .. } => Some(*t),
        }
    }
}

impl std::fmt::Display for IdaError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            IdaError::Setup { call, flag } => write!(f, "{call} failed (flag {flag})"),
            IdaError::TooMuchWork { t } => write!(
                f,
                "too many steps before reaching the output time (t = {t})"
            ),
            IdaError::TooMuchAccuracy { t } => write!(f, "the tolerances cannot be met (t = {t})"),
            IdaError::ErrFailure { t } => write!(f, "repeated error test failures (t = {t})"),
            IdaError::ConvFailure { t } => write!(f, "the corrector did not converge (t = {t})"),
            IdaError::LinearSolverFailure { flag, t } => {
                write!(f, "the linear solver failed (flag {flag}, t = {t})")
            }
            IdaError::ResidualFailure { flag, t } => write!(
                f,
                "the residual could not be evaluated (flag {flag}, t = {t})"
            ),
            IdaError::RootFunctionFailure { flag, t } => {
                write!(f, "the root function failed (flag {flag}, t = {t})")
            }
            IdaError::Other { flag, t } => write!(f, "IDA failed (flag {flag}, t = {t})"),
        }
    }
}

impl std::error::Error for IdaError {}

/// IDA's counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IdaStats {
    /// Internal steps.
    pub steps: u64,
    /// Residual evaluations by IDA.
    pub residual_evals: u64,
    /// Jacobian evaluations.
    pub jacobian_evals: u64,
    /// Failures of the nonlinear (corrector) iteration to converge.
    pub corrector_failures: u64,
    /// Steps rejected by the local error test.
    pub error_test_failures: u64,
}

/// What the trampolines see through `user_data`.
struct Callbacks<P> {
    problem: P,
    n: usize,
    n_roots: usize,
    pattern: CscPattern,
    values: Vec<f64>,
    sparse: bool,
    panicked: bool,
    message: String,
}

/// An IDA integrator owning its problem and every SUNDIALS object.
pub struct Ida<P: Problem> {
    mem: *mut c_void,
    ls: sys::SUNLinearSolver,
    mat: sys::SUNMatrix,
    y: sys::N_Vector,
    yp: sys::N_Vector,
    atol: sys::N_Vector,
    id: sys::N_Vector,
    dky: sys::N_Vector,
    ctx: sys::SUNContext,
    cb: Box<Callbacks<P>>,
    t: f64,
    rtol: f64,
    suppress_algebraic: bool,
    /// True from a start or restart until the first step: IDA then picks its first step size.
    fresh: bool,
}

fn check(call: &'static str, flag: c_int) -> Result<(), IdaError> {
    if flag < 0 {
        Err(IdaError::Setup { call, flag })
    } else {
        Ok(())
    }
}

/// # Safety
/// `v` must be a live serial vector of length `n`.
unsafe fn slice<'a>(v: sys::N_Vector, n: usize) -> &'a [f64] {
    if n == 0 {
        &[]
    } else {
        std::slice::from_raw_parts(sys::N_VGetArrayPointer(v), n)
    }
}

/// # Safety
/// `v` must be a live serial vector of length `n`, not aliased by another live slice.
unsafe fn slice_mut<'a>(v: sys::N_Vector, n: usize) -> &'a mut [f64] {
    if n == 0 {
        &mut []
    } else {
        std::slice::from_raw_parts_mut(sys::N_VGetArrayPointer(v), n)
    }
}

unsafe extern "C" fn residual_trampoline<P: Problem>(
    t: f64,
    y: sys::N_Vector,
    yp: sys::N_Vector,
    r: sys::N_Vector,
    user: *mut c_void,
) -> c_int {
    let cb = &mut *(user as *mut Callbacks<P>);
    let n = cb.n;
    let result = catch_unwind(AssertUnwindSafe(|| {
        cb.problem
            .residual(t, slice(y, n), slice(yp, n), slice_mut(r, n))
    }));
    match result {
        Ok(r) => r.code(),
        Err(_) => {
            cb.panicked = true;
            -1
        }
    }
}

#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn jacobian_trampoline<P: Problem>(
    t: f64,
    cj: f64,
    y: sys::N_Vector,
    yp: sys::N_Vector,
    _r: sys::N_Vector,
    jac: sys::SUNMatrix,
    user: *mut c_void,
    _t1: sys::N_Vector,
    _t2: sys::N_Vector,
    _t3: sys::N_Vector,
) -> c_int {
    let cb = &mut *(user as *mut Callbacks<P>);
    let n = cb.n;
    let result = catch_unwind(AssertUnwindSafe(|| {
        let Callbacks {
            problem, values, ..
        } = &mut *cb;
        problem.jacobian(t, cj, slice(y, n), slice(yp, n), values)
    }));
    let code = match result {
        Ok(r) => r.code(),
        Err(_) => {
            cb.panicked = true;
            return -1;
        }
    };
    if code != 0 {
        return code;
    }
    let p = &cb.pattern;
    if cb.sparse {
        let nnz = p.nnz();
        let colptr = std::slice::from_raw_parts_mut(sys::SUNSparseMatrix_IndexPointers(jac), n + 1);
        let rows =
            std::slice::from_raw_parts_mut(sys::SUNSparseMatrix_IndexValues(jac), nnz.max(1));
        let data = std::slice::from_raw_parts_mut(sys::SUNSparseMatrix_Data(jac), nnz.max(1));
        for (dst, &src) in colptr.iter_mut().zip(&p.col_ptr) {
            *dst = src as sys::sunindextype;
        }
        for (dst, &src) in rows.iter_mut().zip(&p.row_idx) {
            *dst = src as sys::sunindextype;
        }
        data[..nnz].copy_from_slice(&cb.values);
    } else if n > 0 {
        let data = std::slice::from_raw_parts_mut(sys::SUNDenseMatrix_Data(jac), n * n);
        data.fill(0.0);
        for col in 0..n {
            for k in p.col_ptr[col]..p.col_ptr[col + 1] {
                data[col * n + p.row_idx[k]] = cb.values[k];
            }
        }
    }
    0
}

unsafe extern "C" fn root_trampoline<P: Problem>(
    t: f64,
    y: sys::N_Vector,
    yp: sys::N_Vector,
    g: *mut f64,
    user: *mut c_void,
) -> c_int {
    let cb = &mut *(user as *mut Callbacks<P>);
    let (n, m) = (cb.n, cb.n_roots);
    let result = catch_unwind(AssertUnwindSafe(|| {
        let g = if m == 0 {
            &mut [][..]
        } else {
            std::slice::from_raw_parts_mut(g, m)
        };
        cb.problem.roots(t, slice(y, n), slice(yp, n), g)
    }));
    match result {
        Ok(r) => r.code(),
        Err(_) => {
            cb.panicked = true;
            -1
        }
    }
}

unsafe extern "C" fn error_trampoline<P: Problem>(
    _code: c_int,
    _module: *const c_char,
    _function: *const c_char,
    msg: *mut c_char,
    user: *mut c_void,
) {
    if user.is_null() || msg.is_null() {
        return;
    }
    let cb = &mut *(user as *mut Callbacks<P>);
    cb.message = CStr::from_ptr(msg).to_string_lossy().into_owned();
}

impl<P: Problem> Ida<P> {
    /// Creates and configures IDA at `t0` with initial values `y0`, `yp0`.
    pub fn new(
        problem: P,
        t0: f64,
        y0: &[f64],
        yp0: &[f64],
        cfg: &IdaConfig,
    ) -> Result<Ida<P>, IdaError> {
        let n = y0.len();
        let pattern = cfg.pattern.clone();
        let sparse = cfg.linear_solver == LinearSolverKind::Klu;
        let cb = Box::new(Callbacks {
            problem,
            n,
            n_roots: cfg.n_roots,
            values: vec![0.0; pattern.nnz()],
            pattern,
            sparse,
            panicked: false,
            message: String::new(),
        });
        let mut ida = Ida {
            mem: ptr::null_mut(),
            ls: ptr::null_mut(),
            mat: ptr::null_mut(),
            y: ptr::null_mut(),
            yp: ptr::null_mut(),
            atol: ptr::null_mut(),
            id: ptr::null_mut(),
            dky: ptr::null_mut(),
            ctx: ptr::null_mut(),
            cb,
            t: t0,
            rtol: cfg.rtol,
            suppress_algebraic: cfg.suppress_algebraic,
            fresh: true,
        };
        // SAFETY: every pointer is checked before use; `ida` frees whatever was created if
        // a later step fails (Drop skips null pointers).
        unsafe {
            check(
                "SUNContext_Create",
                sys::SUNContext_Create(ptr::null_mut(), &mut ida.ctx),
            )?;
            let len = n as sys::sunindextype;
            for v in [
                &mut ida.y,
                &mut ida.yp,
                &mut ida.atol,
                &mut ida.id,
                &mut ida.dky,
            ] {
                *v = sys::N_VNew_Serial(len, ida.ctx);
                if v.is_null() {
                    return Err(IdaError::Setup {
                        call: "N_VNew_Serial",
                        flag: -1,
                    });
                }
            }
            slice_mut(ida.y, n).copy_from_slice(y0);
            slice_mut(ida.yp, n).copy_from_slice(yp0);
            slice_mut(ida.atol, n).copy_from_slice(&cfg.atol);
            slice_mut(ida.id, n).copy_from_slice(&cfg.id);
            ida.mem = sys::IDACreate(ida.ctx);
            if ida.mem.is_null() {
                return Err(IdaError::Setup {
                    call: "IDACreate",
                    flag: -1,
                });
            }
            let user = &mut *ida.cb as *mut Callbacks<P> as *mut c_void;
            check(
                "IDASetErrHandlerFn",
                sys::IDASetErrHandlerFn(ida.mem, Some(error_trampoline::<P>), user),
            )?;
            check(
                "IDAInit",
                sys::IDAInit(ida.mem, Some(residual_trampoline::<P>), t0, ida.y, ida.yp),
            )?;
            check(
                "IDASVtolerances",
                sys::IDASVtolerances(ida.mem, cfg.rtol, ida.atol),
            )?;
            check("IDASetUserData", sys::IDASetUserData(ida.mem, user))?;
            check("IDASetId", sys::IDASetId(ida.mem, ida.id))?;
            if cfg.suppress_algebraic {
                check("IDASetSuppressAlg", sys::IDASetSuppressAlg(ida.mem, 1))?;
            }
            check(
                "IDASetMaxNumSteps",
                sys::IDASetMaxNumSteps(ida.mem, cfg.max_steps as c_long),
            )?;
            if cfg.max_step > 0.0 {
                check("IDASetMaxStep", sys::IDASetMaxStep(ida.mem, cfg.max_step))?;
            }
            if sparse {
                let nnz = cfg.pattern.nnz().max(1) as sys::sunindextype;
                ida.mat = sys::SUNSparseMatrix(len, len, nnz, sys::CSC_MAT as c_int, ida.ctx);
                if ida.mat.is_null() {
                    return Err(IdaError::Setup {
                        call: "SUNSparseMatrix",
                        flag: -1,
                    });
                }
                ida.ls = ffi_klu::SUNLinSol_KLU(ida.y, ida.mat, ida.ctx);
                if ida.ls.is_null() {
                    return Err(IdaError::Setup {
                        call: "SUNLinSol_KLU",
                        flag: -1,
                    });
                }
            } else {
                ida.mat = sys::SUNDenseMatrix(len, len, ida.ctx);
                if ida.mat.is_null() {
                    return Err(IdaError::Setup {
                        call: "SUNDenseMatrix",
                        flag: -1,
                    });
                }
                ida.ls = sys::SUNLinSol_Dense(ida.y, ida.mat, ida.ctx);
                if ida.ls.is_null() {
                    return Err(IdaError::Setup {
                        call: "SUNLinSol_Dense",
                        flag: -1,
                    });
                }
            }
            check(
                "IDASetLinearSolver",
                sys::IDASetLinearSolver(ida.mem, ida.ls, ida.mat),
            )?;
            check(
                "IDASetJacFn",
                sys::IDASetJacFn(ida.mem, Some(jacobian_trampoline::<P>)),
            )?;
            if cfg.n_roots > 0 {
                check(
                    "IDARootInit",
                    sys::IDARootInit(ida.mem, cfg.n_roots as c_int, Some(root_trampoline::<P>)),
                )?;
                check(
                    "IDASetNoInactiveRootWarn",
                    sys::IDASetNoInactiveRootWarn(ida.mem),
                )?;
            }
        }
        Ok(ida)
    }

    /// The problem.
    pub fn problem(&self) -> &P {
        &self.cb.problem
    }

    /// The problem, mutably (between calls to IDA).
    pub fn problem_mut(&mut self) -> &mut P {
        &mut self.cb.problem
    }

    /// Current time of the solution vectors.
    pub fn t(&self) -> f64 {
        self.t
    }

    /// Current `y`.
    pub fn y(&self) -> &[f64] {
        // SAFETY: `y` lives as long as `self`; IDA does not run while the borrow lasts.
        unsafe { slice(self.y, self.cb.n) }
    }

    /// Current `y'`.
    pub fn yp(&self) -> &[f64] {
        // SAFETY: as for `y`.
        unsafe { slice(self.yp, self.cb.n) }
    }

    /// The last message IDA reported through its error handler.
    pub fn last_message(&self) -> &str {
        &self.cb.message
    }

    /// True if a callback panicked.
    pub fn callback_panicked(&self) -> bool {
        self.cb.panicked
    }

    /// Restarts the integration at `t0` from `y0`, `yp0` (after an event).
    pub fn reinit(&mut self, t0: f64, y0: &[f64], yp0: &[f64]) -> Result<(), IdaError> {
        let n = self.cb.n;
        // SAFETY: vectors are live and of length n; IDA is not running.
        unsafe {
            slice_mut(self.y, n).copy_from_slice(y0);
            slice_mut(self.yp, n).copy_from_slice(yp0);
            check("IDAReInit", sys::IDAReInit(self.mem, t0, self.y, self.yp))?;
        }
        self.t = t0;
        self.fresh = true;
        Ok(())
    }

    /// Before the first step after a start or restart towards `tout`: IDA's first step is
    /// `min(0.001·|tout − t|, 0.5/‖y'‖)` in its weighted RMS norm, which squares each weighted
    /// component. A weighted derivative beyond about 1e154 (a state that starts near zero with
    /// a huge rate, whose error weight is 1/atol) overflows that norm to ∞; the step becomes
    /// 0 and IDA refuses to start with "tstop = … is behind current t = …" (flag −22). Then
    /// the same step is computed here with the norm scaled by its largest component and given
    /// to IDA (`IDASetInitStep`); otherwise IDA's own choice stands.
    fn guard_first_step(&mut self, tout: f64) -> Result<(), IdaError> {
        let n = self.cb.n;
        // SAFETY: the vectors are live and of length n; IDA is not running.
        let (y, yp, atol, id) = unsafe {
            (
                slice(self.y, n),
                slice(self.yp, n),
                slice(self.atol, n),
                slice(self.id, n),
            )
        };
        let weighted = |i: usize| {
            if self.suppress_algebraic && id[i] == 0.0 {
                0.0
            } else {
                yp[i].abs() / (self.rtol * y[i].abs() + atol[i])
            }
        };
        let largest = (0..n).map(weighted).fold(0.0, f64::max);
        let h = if largest.is_finite() && largest > 1e150 {
            let sum: f64 = (0..n).map(|i| (weighted(i) / largest).powi(2)).sum();
            let norm = largest * (sum / n as f64).sqrt();
            let dist = (tout - self.t).abs();
            (0.001 * dist).min(0.5 / norm).copysign(tout - self.t)
        } else {
            0.0 // IDA's own estimate
        };
        // SAFETY: `mem` is live.
        unsafe { check("IDASetInitStep", sys::IDASetInitStep(self.mem, h)) }
    }

    /// Sets the time IDA must not step past.
    pub fn set_stop_time(&mut self, tstop: f64) -> Result<(), IdaError> {
        // SAFETY: `mem` is live.
        unsafe { check("IDASetStopTime", sys::IDASetStopTime(self.mem, tstop)) }
    }

    /// Takes one internal step towards `tout` (`IDA_ONE_STEP`).
    pub fn step(&mut self, tout: f64) -> Result<StopReason, IdaError> {
        self.solve(tout, sys::IDA_ONE_STEP)
    }

    /// Integrates to `tout` (`IDA_NORMAL`), stopping early at roots or the stop time.
    pub fn advance(&mut self, tout: f64) -> Result<StopReason, IdaError> {
        self.solve(tout, sys::IDA_NORMAL)
    }

    fn solve(&mut self, tout: f64, mode: c_int) -> Result<StopReason, IdaError> {
        if self.fresh {
            self.guard_first_step(tout)?;
            self.fresh = false;
        }
        let mut tret = self.t;
        // SAFETY: `mem` and vectors are live; callbacks only borrow `cb` during the call.
        let flag = unsafe { sys::IDASolve(self.mem, tout, &mut tret, self.y, self.yp, mode) };
        self.t = tret;
        match flag {
            sys::IDA_ROOT_RETURN => {
                let mut roots: Vec<i32> = vec![0; self.cb.n_roots];
                // SAFETY: `roots` has one entry per root function.
                unsafe {
                    check(
                        "IDAGetRootInfo",
                        sys::IDAGetRootInfo(self.mem, roots.as_mut_ptr()),
                    )?
                };
                Ok(StopReason::RootFound { roots })
            }
            sys::IDA_TSTOP_RETURN => Ok(StopReason::TstopReached),
            f if f >= 0 => Ok(StopReason::Tout),
            f => Err(IdaError::from_flag(f, tret)),
        }
    }

    /// Interpolates the `k`-th derivative of `y` at `t` (within the last step) into `out`.
    pub fn dky(&mut self, t: f64, k: i32, out: &mut [f64]) -> Result<(), IdaError> {
        let n = self.cb.n;
        // SAFETY: `dky` is a live vector of length n owned by self.
        unsafe {
            check(
                "IDAGetDky",
                sys::IDAGetDky(self.mem, t, k as c_int, self.dky),
            )?;
            out.copy_from_slice(slice(self.dky, n));
        }
        Ok(())
    }

    /// The order of the last internal step: IDA's interpolating polynomial over that step has
    /// this degree, so its derivatives of orders 0 to this at the step end determine it.
    pub fn last_order(&self) -> usize {
        let mut k: c_int = 0;
        // SAFETY: `mem` is a live IDA memory block; IDAGetLastOrder only writes `k`.
        unsafe { sys::IDAGetLastOrder(self.mem, &mut k) };
        usize::try_from(k).unwrap_or(0)
    }

    /// The size of the last internal step.
    pub fn last_step(&self) -> f64 {
        let mut h = 0.0;
        // SAFETY: `mem` is live.
        unsafe { sys::IDAGetLastStep(self.mem, &mut h) };
        h
    }

    /// IDA's counters since creation.
    pub fn stats(&self) -> IdaStats {
        let (mut steps, mut res, mut jac, mut lres): (c_long, c_long, c_long, c_long) =
            (0, 0, 0, 0);
        // SAFETY: `mem` is live.
        unsafe {
            sys::IDAGetNumSteps(self.mem, &mut steps);
            sys::IDAGetNumResEvals(self.mem, &mut res);
            sys::IDAGetNumJacEvals(self.mem, &mut jac);
            sys::IDAGetNumLinResEvals(self.mem, &mut lres);
        }
        let (mut ncf, mut etf): (c_long, c_long) = (0, 0);
        // SAFETY: `mem` is live.
        unsafe {
            sys::IDAGetNumNonlinSolvConvFails(self.mem, &mut ncf);
            sys::IDAGetNumErrTestFails(self.mem, &mut etf);
        }
        IdaStats {
            steps: steps as u64,
            residual_evals: (res + lres) as u64,
            jacobian_evals: jac as u64,
            corrector_failures: ncf as u64,
            error_test_failures: etf as u64,
        }
    }
}

impl<P: Problem> Drop for Ida<P> {
    fn drop(&mut self) {
        // SAFETY: each object was created by this wrapper and is freed once, in the order
        // SUNDIALS requires.
        unsafe {
            if !self.mem.is_null() {
                sys::IDAFree(&mut self.mem);
            }
            if !self.ls.is_null() {
                sys::SUNLinSolFree(self.ls);
            }
            if !self.mat.is_null() {
                sys::SUNMatDestroy(self.mat);
            }
            for v in [self.y, self.yp, self.atol, self.id, self.dky] {
                if !v.is_null() {
                    sys::N_VDestroy(v);
                }
            }
            if !self.ctx.is_null() {
                sys::SUNContext_Free(&mut self.ctx);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y0' = -y0, 0 = y1 - 2 y0.
    struct Decay;

    impl Problem for Decay {
        fn residual(&mut self, _t: f64, y: &[f64], yp: &[f64], r: &mut [f64]) -> CallbackResult {
            r[0] = yp[0] + y[0];
            r[1] = y[1] - 2.0 * y[0];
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
            // column 0: rows 0, 1; column 1: row 1
            v[0] = 1.0 + cj;
            v[1] = -2.0;
            v[2] = 1.0;
            CallbackResult::Ok
        }
        fn roots(&mut self, _t: f64, y: &[f64], _yp: &[f64], g: &mut [f64]) -> CallbackResult {
            g[0] = y[0] - 0.5;
            CallbackResult::Ok
        }
    }

    fn config(kind: LinearSolverKind) -> IdaConfig {
        IdaConfig {
            rtol: 1e-8,
            atol: vec![1e-10; 2],
            id: vec![1.0, 0.0],
            n_roots: 1,
            pattern: CscPattern {
                n: 2,
                col_ptr: vec![0, 2, 3],
                row_idx: vec![0, 1, 1],
            },
            linear_solver: kind,
            max_steps: 10_000,
            max_step: 0.0,
            suppress_algebraic: false,
        }
    }

    #[test]
    fn decay_dense_and_klu_with_root() {
        for kind in [LinearSolverKind::Dense, LinearSolverKind::Klu] {
            let mut ida = Ida::new(Decay, 0.0, &[1.0, 2.0], &[-1.0, 0.0], &config(kind)).unwrap();
            let r = ida.advance(1.0).unwrap();
            assert_eq!(r, StopReason::RootFound { roots: vec![-1] });
            assert!((ida.t() - 2f64.ln()).abs() < 1e-7, "{kind:?}: {}", ida.t());
            let r = ida.advance(1.0).unwrap();
            assert_eq!(r, StopReason::Tout);
            let e = (-1f64).exp();
            assert!((ida.y()[0] - e).abs() < 1e-7 * e);
            assert!((ida.y()[1] - 2.0 * e).abs() < 1e-7 * e);
            assert!(ida.stats().steps > 10);
        }
    }

    #[test]
    fn stop_time_is_hit_exactly() {
        let mut ida = Ida::new(
            Decay,
            0.0,
            &[1.0, 2.0],
            &[-1.0, 0.0],
            &config(LinearSolverKind::Dense),
        )
        .unwrap();
        ida.set_stop_time(0.25).unwrap();
        let r = ida.advance(0.3).unwrap();
        assert_eq!(r, StopReason::TstopReached);
        assert_eq!(ida.t(), 0.25);
    }

    struct Panics;

    impl Problem for Panics {
        fn residual(&mut self, t: f64, _y: &[f64], _yp: &[f64], _r: &mut [f64]) -> CallbackResult {
            assert!(t < 0.0, "deliberate panic in the residual");
            CallbackResult::Ok
        }
        fn jacobian(
            &mut self,
            _t: f64,
            _cj: f64,
            _y: &[f64],
            _yp: &[f64],
            _v: &mut [f64],
        ) -> CallbackResult {
            CallbackResult::Ok
        }
        fn roots(&mut self, _t: f64, _y: &[f64], _yp: &[f64], _g: &mut [f64]) -> CallbackResult {
            CallbackResult::Ok
        }
    }

    #[test]
    fn panicking_residual_is_an_error_not_a_crash() {
        let mut cfg = config(LinearSolverKind::Dense);
        cfg.n_roots = 0;
        let mut ida = Ida::new(Panics, 0.0, &[1.0, 2.0], &[-1.0, 0.0], &cfg).unwrap();
        let err = ida.advance(1.0).unwrap_err();
        assert!(matches!(err, IdaError::ResidualFailure { .. }), "{err:?}");
        assert!(ida.callback_panicked());
    }
}
