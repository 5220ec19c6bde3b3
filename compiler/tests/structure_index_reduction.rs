//! Index reduction on hand-built incidence graphs: Pantelides, dummy derivatives, the final
//! index-1 system. Every model is written as named variables and equations; derivative
//! variables are separate indices linked through `var_to_diff`.

use hmcc_compiler::structure::{
    blt, dummy_derivatives, index_one_matching, pantelides, BltBlock, EqIdx, IncidenceHooks,
    Matching, StateSelect, StateSelection, StructuralError, StructuralHooks, SystemStructure,
    VarIdx, DEFAULT_MAX_ITERS,
};

/// A model under construction: named variables, equations as variable lists.
#[derive(Default)]
struct Model {
    s: SystemStructure,
}

impl Model {
    fn var(&mut self) -> VarIdx {
        self.s.var_to_diff.push(None);
        self.s.graph.add_variable()
    }
    fn der(&mut self, v: VarIdx) -> VarIdx {
        self.s.add_derivative(v)
    }
    fn eq(&mut self, vars: &[VarIdx]) -> EqIdx {
        self.s.add_equation(vars.to_vec())
    }
}

/// Everything index reduction produced, checked for the invariants that hold for any model.
struct Reduced {
    s: SystemStructure,
    sel: StateSelection,
}

/// Runs Pantelides and dummy derivatives and checks the general invariants:
/// the highest-order system is square and perfectly matched, there is one dummy per
/// differentiated equation, and the final index-1 system is square, nonsingular and BLT-sorted.
fn reduce(
    mut s: SystemStructure,
    priority: impl Fn(VarIdx) -> i32,
) -> Result<Reduced, StructuralError> {
    let m = pantelides(&mut s, &mut IncidenceHooks, DEFAULT_MAX_ITERS)?;
    assert_highest_order_system_is_perfectly_matched(&s, &m);
    let sel = dummy_derivatives(&s, &m, priority)?;
    let differentiated = s.eq_to_diff.iter().filter(|d| d.is_some()).count();
    assert_eq!(
        sel.dummies.len(),
        differentiated,
        "one dummy per differentiation"
    );
    for &d in &sel.dummies {
        assert!(
            s.diff_to_var()[d].is_some(),
            "dummy {d} is not a derivative"
        );
    }
    let final_matching = index_one_matching(&s, &sel).expect("index-1 system is nonsingular");
    assert_evaluation_order(&s, &final_matching);
    Ok(Reduced { s, sel })
}

fn assert_highest_order_system_is_perfectly_matched(s: &SystemStructure, m: &Matching) {
    let highest_vars = s.highest_derivative_vars();
    let eqs: Vec<EqIdx> = (0..s.n_eqs())
        .filter(|&e| s.eq_to_diff[e].is_none())
        .collect();
    let n_vars = highest_vars.iter().filter(|&&h| h).count();
    assert_eq!(eqs.len(), n_vars, "highest-order system is square");
    for &e in &eqs {
        let v = m.eq_to_var[e].expect("every undifferentiated equation is matched");
        assert!(highest_vars[v]);
        assert!(s.graph.eq_vars[e].contains(&v));
        assert_eq!(m.var_to_eq[v], Some(e));
    }
    assert_eq!(m.len(), eqs.len(), "nothing else is matched");
}

/// Every variable an equation uses is computed in an earlier block, in its own block, or is
/// not solved for at all (a state); every equation appears exactly once.
fn assert_evaluation_order(s: &SystemStructure, m: &Matching) {
    let blocks = blt(&s.graph, m);
    let mut block_of = vec![usize::MAX; s.n_vars()];
    let mut seen_eqs = vec![false; s.n_eqs()];
    for (b, block) in blocks.iter().enumerate() {
        for (e, v) in block.eqs().into_iter().zip(block.vars()) {
            assert_eq!(m.eq_to_var[e], Some(v));
            assert!(!std::mem::replace(&mut seen_eqs[e], true));
            block_of[v] = b;
        }
    }
    assert!(seen_eqs.iter().all(|&x| x), "every equation is in a block");
    for (b, block) in blocks.iter().enumerate() {
        for e in block.eqs() {
            for &v in &s.graph.eq_vars[e] {
                if m.var_to_eq[v].is_some() {
                    assert!(
                        block_of[v] <= b,
                        "eq {e} uses var {v} before it is computed"
                    );
                }
            }
        }
    }
}

/// The Cartesian pendulum, index 3.
struct Pendulum {
    model: Model,
    x: VarIdx,
    y: VarIdx,
    vx: VarIdx,
    vy: VarIdx,
    lambda: VarIdx,
    constraint: EqIdx,
}

fn pendulum() -> Pendulum {
    let mut model = Model::default();
    let [x, y, vx, vy, lambda] = [(); 5].map(|_| model.var());
    let [dx, dy, dvx, dvy] = [x, y, vx, vy].map(|v| model.der(v));
    model.eq(&[dx, vx]); // der(x) = vx
    model.eq(&[dy, vy]); // der(y) = vy
    model.eq(&[dvx, lambda, x]); // der(vx) = -lambda*x
    model.eq(&[dvy, lambda, y]); // der(vy) = -lambda*y - g
    let constraint = model.eq(&[x, y]); // x^2 + y^2 = L^2
    Pendulum {
        model,
        x,
        y,
        vx,
        vy,
        lambda,
        constraint,
    }
}

#[test]
fn pendulum_constraint_is_differentiated_twice() {
    let p = pendulum();
    let mut s = p.model.s;
    let m = pantelides(&mut s, &mut IncidenceHooks, DEFAULT_MAX_ITERS).unwrap();
    let c1 = s.eq_to_diff[p.constraint].expect("constraint differentiated once");
    let c2 = s.eq_to_diff[c1].expect("constraint differentiated twice");
    assert_eq!(s.eq_to_diff[c2], None, "but not three times");
    // The velocity equations der(x) = vx, der(y) = vy are differentiated once, Newton's not.
    for e in 0..2 {
        let d = s.eq_to_diff[e].expect("velocity equation differentiated");
        assert_eq!(s.eq_to_diff[d], None);
    }
    assert_eq!(s.eq_to_diff[2], None);
    assert_eq!(s.eq_to_diff[3], None);
    // Highest-order unknowns: der(der(x)), der(der(y)), der(vx), der(vy), lambda.
    let dd = |v: VarIdx| s.var_to_diff[s.var_to_diff[v].unwrap()].unwrap();
    let d = |v: VarIdx| s.var_to_diff[v].unwrap();
    let mut expected = vec![dd(p.x), dd(p.y), d(p.vx), d(p.vy), p.lambda];
    expected.sort_unstable();
    let highest = s.highest_derivative_vars();
    let actual: Vec<VarIdx> = (0..s.n_vars()).filter(|&v| highest[v]).collect();
    assert_eq!(actual, expected);
    assert_highest_order_system_is_perfectly_matched(&s, &m);
    // The twice-differentiated constraint is solved for a second derivative of a position.
    let v = m.eq_to_var[c2].unwrap();
    assert!(v == dd(p.x) || v == dd(p.y));
}

#[test]
fn pendulum_keeps_one_position_and_its_velocity() {
    let p = pendulum();
    let r = reduce(p.model.s, |_| 0).unwrap();
    let states = r.sel.states.clone();
    assert!(
        states == vec![p.x, p.vx] || states == vec![p.y, p.vy],
        "states {states:?}"
    );
    // With equal priorities the lower indices stay states.
    assert_eq!(states, vec![p.x, p.vx]);
    assert!(r.sel.never_states.is_empty());
    // der(y) and der(vy) are dummies; der(x), der(vx) stay derivatives.
    assert!(r.sel.is_dummy(r.s.var_to_diff[p.y].unwrap()));
    assert!(r.sel.is_dummy(r.s.var_to_diff[p.vy].unwrap()));
    assert!(!r.sel.is_dummy(r.s.var_to_diff[p.x].unwrap()));
    assert!(!r.sel.is_dummy(r.s.var_to_diff[p.vx].unwrap()));
}

#[test]
fn pendulum_state_select_prefer_moves_the_states() {
    let p = pendulum();
    let (y, vy) = (p.y, p.vy);
    let r = reduce(p.model.s, |v| {
        if v == y || v == vy {
            StateSelect::Prefer.priority()
        } else {
            0
        }
    })
    .unwrap();
    assert_eq!(r.sel.states, vec![p.y, p.vy]);
}

#[test]
fn pendulum_avoid_on_x_keeps_y_and_its_velocity() {
    let p = pendulum();
    let x = p.x;
    let r = reduce(p.model.s, |v| {
        if v == x {
            StateSelect::Avoid.priority()
        } else {
            0
        }
    })
    .unwrap();
    assert_eq!(r.sel.states, vec![p.y, p.vy]);
}

#[test]
fn pendulum_with_too_few_iterations_reports_index_too_high() {
    let p = pendulum();
    let mut s = p.model.s;
    let err = pantelides(&mut s, &mut IncidenceHooks, 1).unwrap_err();
    assert_eq!(
        err,
        StructuralError::IndexTooHigh {
            eq: p.constraint,
            max_iters: 1
        }
    );
}

/// Two inertias coupled by an ideal gear `phi1 = r*phi2`, `tau2 = -r*tau1`.
struct Gear {
    model: Model,
    phi1: VarIdx,
    w1: VarIdx,
    phi2: VarIdx,
    w2: VarIdx,
    gear: EqIdx,
}

fn gear() -> Gear {
    let mut model = Model::default();
    let [phi1, w1, phi2, w2, tau1, tau2] = [(); 6].map(|_| model.var());
    let [dphi1, dw1, dphi2, dw2] = [phi1, w1, phi2, w2].map(|v| model.der(v));
    model.eq(&[dphi1, w1]); // der(phi1) = w1
    model.eq(&[dw1, tau1]); // J1*der(w1) = tau_drive + tau1
    model.eq(&[dphi2, w2]); // der(phi2) = w2
    model.eq(&[dw2, tau2]); // J2*der(w2) = tau2
    let gear = model.eq(&[phi1, phi2]); // phi1 = r*phi2
    model.eq(&[tau1, tau2]); // tau2 = -r*tau1
    Gear {
        model,
        phi1,
        w1,
        phi2,
        w2,
        gear,
    }
}

#[test]
fn gear_keeps_exactly_one_inertia_as_states() {
    let g = gear();
    let r = reduce(g.model.s, |_| 0).unwrap();
    let states = r.sel.states.clone();
    assert!(
        states == vec![g.phi1, g.w1] || states == vec![g.phi2, g.w2],
        "states {states:?}"
    );
    assert_eq!(states, vec![g.phi1, g.w1], "lower indices stay states");
}

#[test]
fn gear_prefer_on_second_inertia_makes_it_the_state() {
    let g = gear();
    let (phi2, w2) = (g.phi2, g.w2);
    let prefer = StateSelect::Prefer.priority();
    let r = reduce(g.model.s, |v| if v == phi2 || v == w2 { prefer } else { 0 }).unwrap();
    assert_eq!(r.sel.states, vec![g.phi2, g.w2]);
}

#[test]
fn gear_always_on_both_positions_needs_dynamic_state_selection() {
    let g = gear();
    let (phi1, phi2) = (g.phi1, g.phi2);
    let always = StateSelect::Always.priority();
    let mut s = g.model.s;
    let m = pantelides(&mut s, &mut IncidenceHooks, DEFAULT_MAX_ITERS).unwrap();
    let err =
        dummy_derivatives(&s, &m, |v| if v == phi1 || v == phi2 { always } else { 0 }).unwrap_err();
    assert_eq!(
        err,
        StructuralError::NeedsDynamicStateSelection {
            eqs: vec![g.gear],
            vars: vec![phi1, phi2],
        }
    );
}

#[test]
fn gear_always_on_one_position_keeps_its_inertia() {
    let g = gear();
    let phi2 = g.phi2;
    let always = StateSelect::Always.priority();
    let r = reduce(g.model.s, |v| if v == phi2 { always } else { 0 }).unwrap();
    // The speed w2 is linked to phi2 through der(phi2) = w2 and stays a state with it.
    assert_eq!(r.sel.states, vec![g.phi2, g.w2]);
}

#[test]
fn gear_prefer_on_one_speed_keeps_its_inertia() {
    let g = gear();
    let w2 = g.w2;
    let prefer = StateSelect::Prefer.priority();
    let r = reduce(g.model.s, |v| if v == w2 { prefer } else { 0 }).unwrap();
    assert_eq!(r.sel.states, vec![g.phi2, g.w2]);
}

#[test]
fn gear_never_is_reported_when_it_cannot_be_honoured() {
    let g = gear();
    let (phi1, phi2) = (g.phi1, g.phi2);
    let never = StateSelect::Never.priority();
    let r = reduce(
        g.model.s,
        |v| if v == phi1 || v == phi2 { never } else { 0 },
    )
    .unwrap();
    assert_eq!(r.sel.states.len(), 2);
    assert_eq!(
        r.sel.never_states.len(),
        1,
        "one position must stay a state"
    );
    assert!(r.sel.never_states[0] == phi1 || r.sel.never_states[0] == phi2);
}

/// Sun, carrier and ring inertias of an ideal planetary gear with ratio k:
/// `(1+k)*phi_c = phi_s + k*phi_r`, `tau_r = k*tau_s`, `tau_c = -(1+k)*tau_s`.
#[test]
fn planetary_keeps_exactly_two_inertias_as_states() {
    let mut model = Model::default();
    let phi: [VarIdx; 3] = [(); 3].map(|_| model.var());
    let w: [VarIdx; 3] = [(); 3].map(|_| model.var());
    let tau: [VarIdx; 3] = [(); 3].map(|_| model.var());
    for i in 0..3 {
        let (dphi, dw) = (model.der(phi[i]), model.der(w[i]));
        model.eq(&[dphi, w[i]]);
        model.eq(&[dw, tau[i]]);
    }
    model.eq(&phi);
    model.eq(&[tau[0], tau[2]]);
    model.eq(&[tau[0], tau[1]]);
    let r = reduce(model.s, |_| 0).unwrap();
    assert_eq!(r.sel.states.len(), 4);
    for i in 0..3 {
        assert_eq!(
            r.sel.is_state(phi[i]),
            r.sel.is_state(w[i]),
            "inertia {i}: position and speed are states together"
        );
    }
    // Lower indices stay states: sun and carrier.
    let mut expected = vec![phi[0], phi[1], w[0], w[1]];
    expected.sort_unstable();
    assert_eq!(r.sel.states, expected);
}

/// A chain of n inertias, each rigidly coupled to the next: one degree of freedom.
#[test]
fn rigid_chain_of_inertias_keeps_one_pair() {
    let n = 200;
    let mut model = Model::default();
    let phi: Vec<VarIdx> = (0..n).map(|_| model.var()).collect();
    let w: Vec<VarIdx> = (0..n).map(|_| model.var()).collect();
    // Flange torques: left[i] acts on inertia i from its left neighbour, right[i] from its right.
    let left: Vec<VarIdx> = (0..n).map(|_| model.var()).collect();
    let right: Vec<VarIdx> = (0..n).map(|_| model.var()).collect();
    for i in 0..n {
        let (dphi, dw) = (model.der(phi[i]), model.der(w[i]));
        model.eq(&[dphi, w[i]]);
        model.eq(&[dw, left[i], right[i]]);
    }
    model.eq(&[left[0]]); // free left end
    model.eq(&[right[n - 1]]); // free right end
    for i in 0..n - 1 {
        model.eq(&[phi[i], phi[i + 1]]); // rigid coupling
        model.eq(&[right[i], left[i + 1]]); // action = reaction
    }
    let r = reduce(model.s, |_| 0).unwrap();
    assert_eq!(r.sel.states, vec![phi[0], w[0]]);
}

/// An ODE has nothing to reduce: every differentiated variable is a state.
#[test]
fn ode_is_left_alone() {
    let mut model = Model::default();
    let [x, y, z] = [(); 3].map(|_| model.var());
    let [dx, dy] = [x, y].map(|v| model.der(v));
    model.eq(&[dx, y]);
    model.eq(&[dy, x, z]);
    model.eq(&[z, x]);
    let n_eqs = model.s.n_eqs();
    let r = reduce(model.s, |_| 0).unwrap();
    assert_eq!(r.s.n_eqs(), n_eqs);
    assert_eq!(r.sel.states, vec![x, y]);
    assert!(r.sel.dummies.is_empty());
}

#[test]
fn over_determined_chains_are_rejected_before_differentiating() {
    // der(x) = f(x), x = 1, x = 2: two equations too many for the single chain x.
    let mut model = Model::default();
    let x = model.var();
    let dx = model.der(x);
    model.eq(&[dx, x]);
    model.eq(&[x]);
    model.eq(&[x]);
    let mut s = model.s;
    let err = pantelides(&mut s, &mut IncidenceHooks, DEFAULT_MAX_ITERS).unwrap_err();
    assert_eq!(
        err,
        StructuralError::OverDetermined {
            eqs: vec![0, 1, 2],
            vars: vec![x]
        }
    );
    assert_eq!(s.n_eqs(), 3, "nothing was differentiated");
}

/// Hooks that fail, to check error propagation.
struct FailingHooks;

impl StructuralHooks for FailingHooks {
    fn differentiate_equation(
        &mut self,
        _: &mut SystemStructure,
        eq: EqIdx,
    ) -> Result<Vec<VarIdx>, String> {
        Err(format!("no derivative for equation {eq}"))
    }
    fn var_derivative(&mut self, s: &mut SystemStructure, v: VarIdx) -> VarIdx {
        s.add_derivative(v)
    }
}

/// Hooks that create a variable while differentiating, breaking the contract.
struct SneakyHooks;

impl StructuralHooks for SneakyHooks {
    fn differentiate_equation(
        &mut self,
        s: &mut SystemStructure,
        eq: EqIdx,
    ) -> Result<Vec<VarIdx>, String> {
        let v = s.graph.add_variable();
        s.var_to_diff.push(None);
        let mut vars = s.graph.eq_vars[eq].clone();
        vars.push(v);
        Ok(vars)
    }
    fn var_derivative(&mut self, s: &mut SystemStructure, v: VarIdx) -> VarIdx {
        s.add_derivative(v)
    }
}

#[test]
fn hook_failures_are_reported_with_the_equation() {
    let p = pendulum();
    let mut s = p.model.s.clone();
    let err = pantelides(&mut s, &mut FailingHooks, DEFAULT_MAX_ITERS).unwrap_err();
    assert_eq!(
        err,
        StructuralError::DifferentiationFailed {
            eq: p.constraint,
            message: format!("no derivative for equation {}", p.constraint),
        }
    );
    let mut s = p.model.s;
    let err = pantelides(&mut s, &mut SneakyHooks, DEFAULT_MAX_ITERS).unwrap_err();
    assert!(matches!(err, StructuralError::DifferentiationFailed { eq, .. } if eq == p.constraint));
}

#[test]
fn final_pendulum_system_has_an_algebraic_loop_for_the_accelerations() {
    let p = pendulum();
    let r = reduce(p.model.s, |_| 0).unwrap();
    let m = index_one_matching(&r.s, &r.sel).unwrap();
    let blocks = blt(&r.s.graph, &m);
    // lambda is solved together with the accelerations in one loop.
    let lambda_block = blocks
        .iter()
        .find(|b| b.vars().contains(&p.lambda))
        .unwrap();
    assert!(matches!(lambda_block, BltBlock::AlgebraicLoop { .. }));
    // States are inputs, never solved for.
    for &st in &r.sel.states {
        assert_eq!(m.var_to_eq[st], None);
    }
    assert_eq!(m.len(), r.s.n_eqs());
}

/// Random square DAEs: whenever Pantelides succeeds, dummy derivatives (under random
/// preferences) must give a final system that is square and structurally nonsingular.
#[test]
fn random_systems_reduce_to_index_one() {
    let mut seed = 2024u64;
    let mut rand = move |n: usize| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((seed >> 33) as usize) % n
    };
    let (mut reduced, mut with_dummies) = (0, 0);
    for _ in 0..3000 {
        let n = 2 + rand(8);
        let mut model = Model::default();
        let base: Vec<VarIdx> = (0..n).map(|_| model.var()).collect();
        let derivs: Vec<Option<VarIdx>> = base
            .iter()
            .map(|&v| (rand(2) == 0).then(|| model.der(v)))
            .collect();
        for _ in 0..n {
            let mut vars = Vec::new();
            for (&v, der) in base.iter().zip(&derivs) {
                if rand(3) == 0 {
                    vars.push(v);
                }
                if let Some(d) = *der {
                    if rand(4) == 0 {
                        vars.push(d);
                    }
                }
            }
            model.eq(&vars);
        }
        let preferences: Vec<i32> = (0..n).map(|_| rand(3) as i32 - 1).collect();
        let priority = |v: VarIdx| preferences.get(v).copied().unwrap_or(0);
        match reduce(model.s, priority) {
            Ok(r) => {
                reduced += 1;
                if !r.sel.dummies.is_empty() {
                    with_dummies += 1;
                }
            }
            // Structurally singular random systems are rejected before any differentiation.
            Err(StructuralError::OverDetermined { .. } | StructuralError::Singular { .. }) => {}
            Err(other) => panic!("unexpected {other:?}"),
        }
    }
    assert!(reduced > 500, "only {reduced} systems reduced");
    assert!(
        with_dummies > 100,
        "only {with_dummies} systems needed dummies"
    );
}
