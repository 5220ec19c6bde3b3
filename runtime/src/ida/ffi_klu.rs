//! Hand-written declaration of SUNDIALS' KLU sparse direct solver (`sunlinsol_klu.h`, 6.x),
//! which `sundials-sys` does not bind. Linked by `runtime/build.rs`.

use sundials_sys::{N_Vector, SUNContext, SUNLinearSolver, SUNMatrix};

extern "C" {
    /// `SUNLinSol_KLU(y, A, sunctx)`: a KLU solver for the CSC matrix `A`.
    pub fn SUNLinSol_KLU(y: N_Vector, a: SUNMatrix, sunctx: SUNContext) -> SUNLinearSolver;
}
