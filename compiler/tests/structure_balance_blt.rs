//! Balance checks (Dulmage–Mendelsohn classification), BLT ordering and scale, on hand-built
//! incidence graphs.

use hmcc_compiler::structure::{
    blt, check_balance, dulmage_mendelsohn, maximum_matching, pantelides, BipartiteGraph, BltBlock,
    IncidenceHooks, Matching, StructuralError, SystemStructure, DEFAULT_MAX_ITERS,
};

fn graph(n_vars: usize, eqs: &[&[usize]]) -> BipartiteGraph {
    BipartiteGraph::from_incidence(n_vars, eqs.iter().map(|e| e.to_vec()).collect())
}

fn balance(g: &BipartiteGraph) -> Result<(), StructuralError> {
    check_balance(g, &maximum_matching(g, |_, _| true))
}

#[test]
fn well_determined_system_passes() {
    let g = graph(3, &[&[0, 1], &[1, 2], &[2]]);
    assert_eq!(balance(&g), Ok(()));
}

#[test]
fn over_determined_part_is_isolated_from_the_square_part() {
    // e0: x0 = 1, e1: x0 = 2 (over); e2: x1 + x2 = 0, e3: x2 = 3 (square).
    let g = graph(3, &[&[0], &[0], &[1, 2], &[2]]);
    assert_eq!(
        balance(&g),
        Err(StructuralError::OverDetermined {
            eqs: vec![0, 1],
            vars: vec![0]
        })
    );
}

#[test]
fn over_determination_propagates_along_alternating_paths() {
    // Three equations in two variables, all coupled: all of them are over-determined.
    let g = graph(2, &[&[0], &[0, 1], &[1]]);
    assert_eq!(
        balance(&g),
        Err(StructuralError::OverDetermined {
            eqs: vec![0, 1, 2],
            vars: vec![0, 1]
        })
    );
}

#[test]
fn empty_equation_is_over_determined() {
    let g = graph(1, &[&[0], &[]]);
    assert_eq!(
        balance(&g),
        Err(StructuralError::OverDetermined {
            eqs: vec![1],
            vars: vec![]
        })
    );
}

#[test]
fn under_determined_part_lists_its_equations_and_variables() {
    // e0: x0 + x1 = 0 (under); e1: x2 = 1 (square); x3 appears nowhere (under).
    let g = graph(4, &[&[0, 1], &[2]]);
    assert_eq!(
        balance(&g),
        Err(StructuralError::UnderDetermined {
            eqs: vec![0],
            vars: vec![0, 1, 3]
        })
    );
}

#[test]
fn square_but_singular_system_reports_both_parts() {
    // e0, e1 both only in x0; e2 in x1, x2; e3 in x3. Square 4x4, no perfect matching.
    let g = graph(4, &[&[0], &[0], &[1, 2], &[3]]);
    assert_eq!(
        balance(&g),
        Err(StructuralError::Singular {
            eqs: vec![0, 1, 2],
            vars: vec![0, 1, 2]
        })
    );
    let dm = dulmage_mendelsohn(&g, &maximum_matching(&g, |_, _| true));
    assert_eq!((dm.over_eqs, dm.over_vars), (vec![0, 1], vec![0]));
    assert_eq!((dm.under_eqs, dm.under_vars), (vec![2], vec![1, 2]));
    assert_eq!((dm.square_eqs, dm.square_vars), (vec![3], vec![3]));
}

#[test]
fn decomposition_does_not_depend_on_the_maximum_matching() {
    // e0: {x0, x1}, e1: {x0, x1}, e2: {x1, x2, x3}: two maximum matchings differ in e2's var.
    let g = graph(4, &[&[0, 1], &[0, 1], &[1, 2, 3]]);
    let mut a = Matching::new(3, 4);
    let mut b = Matching::new(3, 4);
    for (m, pairs) in [
        (&mut a, [(0, 0), (1, 1), (2, 2)]),
        (&mut b, [(0, 1), (1, 0), (2, 3)]),
    ] {
        for (e, v) in pairs {
            m.eq_to_var[e] = Some(v);
            m.var_to_eq[v] = Some(e);
        }
    }
    let hk = maximum_matching(&g, |_, _| true);
    assert_eq!(hk.len(), 3);
    let reference = dulmage_mendelsohn(&g, &a);
    assert_eq!(reference, dulmage_mendelsohn(&g, &b));
    assert_eq!(reference, dulmage_mendelsohn(&g, &hk));
    assert_eq!(reference.under_vars, vec![2, 3]);
    assert_eq!(reference.under_eqs, vec![2]);
    assert_eq!(reference.square_eqs, vec![0, 1]);
}

#[test]
fn invalid_input_is_an_error_not_a_panic() {
    let g = graph(2, &[&[0, 7]]);
    let m = Matching::new(1, 2);
    assert_eq!(
        check_balance(&g, &m),
        Err(StructuralError::InvalidIncidence { eq: 0, var: 7 })
    );
    let g = graph(2, &[&[0]]);
    let wrong_size = Matching::new(2, 2);
    assert!(matches!(
        check_balance(&g, &wrong_size),
        Err(StructuralError::InvalidStructure { .. })
    ));
}

#[test]
fn blt_orders_an_algebraic_loop_between_its_inputs_and_outputs() {
    // Variables a=0, b=1, c=2, d=3, listed out of evaluation order:
    // e0: d = b*c, e1: b + c = a, e2: a = 1, e3: b - c = 0.
    let g = graph(4, &[&[3, 1, 2], &[1, 2, 0], &[0], &[1, 2]]);
    let m = maximum_matching(&g, |_, _| true);
    assert!(m.is_perfect());
    let blocks = blt(&g, &m);
    assert_eq!(blocks.len(), 3);
    assert_eq!(blocks[0], BltBlock::Scalar { eq: 2, var: 0 });
    match &blocks[1] {
        BltBlock::AlgebraicLoop { eqs, vars } => {
            assert_eq!(eqs, &vec![1, 3]);
            let mut sorted = vars.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, vec![1, 2]);
            for (e, v) in eqs.iter().zip(vars) {
                assert_eq!(m.eq_to_var[*e], Some(*v));
            }
        }
        other => panic!("expected a loop, got {other:?}"),
    }
    assert_eq!(blocks[2], BltBlock::Scalar { eq: 0, var: 3 });
}

#[test]
fn blt_skips_unmatched_equations_and_treats_unmatched_variables_as_known() {
    // x0 is known (unmatched, say a state); e0: x1 = f(x0); e1: x2 = g(x1, x0).
    let g = graph(3, &[&[0, 1], &[0, 1, 2], &[0]]);
    let mut m = Matching::new(3, 3);
    for (e, v) in [(0, 1), (1, 2)] {
        m.eq_to_var[e] = Some(v);
        m.var_to_eq[v] = Some(e);
    }
    assert_eq!(
        blt(&g, &m),
        vec![
            BltBlock::Scalar { eq: 0, var: 1 },
            BltBlock::Scalar { eq: 1, var: 2 }
        ]
    );
}

/// A chain `x0 = 1, x1 = x0, …, x(n-1) = x(n-2)` with equations listed in reverse, large
/// enough that any recursion per chain link would overflow the stack.
fn chain(n: usize) -> BipartiteGraph {
    let eqs = (0..n)
        .rev()
        .map(|i| if i == 0 { vec![0] } else { vec![i - 1, i] })
        .collect();
    BipartiteGraph::from_incidence(n, eqs)
}

fn check_chain(n: usize) {
    let g = chain(n);
    let m = maximum_matching(&g, |_, _| true);
    assert!(m.is_perfect());
    assert_eq!(check_balance(&g, &m), Ok(()));
    let blocks = blt(&g, &m);
    assert_eq!(blocks.len(), n);
    for (i, block) in blocks.iter().enumerate() {
        // Variable i is defined by the equation listed at position n-1-i.
        assert_eq!(
            *block,
            BltBlock::Scalar {
                eq: n - 1 - i,
                var: i
            }
        );
    }
    // Pantelides has nothing to do on an algebraic chain and keeps its size.
    let mut s = SystemStructure::new(g);
    let pm = pantelides(&mut s, &mut IncidenceHooks, DEFAULT_MAX_ITERS).unwrap();
    assert!(pm.is_perfect());
    assert_eq!(s.n_eqs(), n);
}

#[test]
fn chain_of_20k_equations_is_matched_sorted_and_checked() {
    check_chain(20_000);
}

#[test]
fn chain_of_100k_equations_does_not_recurse() {
    check_chain(100_000);
}

#[test]
fn balance_check_accepts_a_non_maximum_matching() {
    // The empty matching of a well-determined system is grown before classifying.
    let g = graph(2, &[&[0, 1], &[1]]);
    assert_eq!(check_balance(&g, &Matching::new(2, 2)), Ok(()));
    let g = graph(2, &[&[0], &[0]]);
    assert_eq!(
        check_balance(&g, &Matching::new(2, 2)),
        Err(StructuralError::Singular {
            eqs: vec![0, 1],
            vars: vec![0, 1]
        })
    );
}
