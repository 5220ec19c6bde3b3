//! Connection sets: equal potentials, zero flow sums, unconnected flows set to zero.

use super::array::Shaped;
use super::eval::{EvalError, Resolved};
use super::expr::ref_text;
use super::tree::{ElemKind, Flattener, Scope};
use crate::expr::Expr;
use crate::flat::{EquationOrigin, FlatEquation};
use crate::resolve::codes;
use hmcc_lang::ast;
use hmcc_lang::{Diagnostic, Loc};
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use std::collections::BTreeMap;

/// One `connect(a, b)` waiting to be expanded.
#[derive(Debug, Clone)]
pub(super) struct Connection {
    pub a: ast::ComponentRef,
    pub b: ast::ComponentRef,
    pub scope: Scope,
    pub iters: Vec<(String, f64)>,
    pub loc: Loc,
}

/// A scalar member of a connector: relative name, flat variable, flow or not.
struct Leaf {
    rel: String,
    var: usize,
    flow: bool,
}

struct UnionFind {
    parent: Vec<usize>,
}

impl UnionFind {
    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        self.parent[ra.max(rb)] = ra.min(rb);
        true
    }
}

impl Flattener<'_, '_> {
    /// Appends the scalar leaves of the connector instance `n`, named relative to it below `prefix`.
    fn leaves(&self, n: usize, out: &mut Vec<Leaf>, prefix: &str) {
        for (k, e) in self.nodes[n].elements.iter().enumerate() {
            if matches!(
                e.variability,
                Some(ast::Variability::Parameter | ast::Variability::Constant)
            ) {
                continue;
            }
            let rel = super::tree::dotted(prefix, &e.name);
            match &e.kind {
                ElemKind::Scalar { .. } => self.scalar_leaf(n, k, out, rel),
                ElemKind::Composite { node: Some(c), .. } => self.leaves(*c, out, &rel),
                ElemKind::CompositeArray { dims, nodes, .. } => {
                    for (idx, c) in super::tree::expand_indices(dims).iter().zip(nodes) {
                        let name = format!("{rel}[{}]", super::tree::index_text(idx));
                        self.leaves(*c, out, &name);
                    }
                }
                _ => {}
            }
        }
    }

    /// Appends the leaf of the scalar element `elem` of node `node` (one leaf per element,
    /// `rel[i]`, if it is an array), if it is a declared variable.
    fn scalar_leaf(&self, node: usize, elem: usize, out: &mut Vec<Leaf>, rel: String) {
        if let Some(id) = self.scalar_var(node, elem) {
            out.push(Leaf {
                rel,
                var: id,
                flow: self.model.var(id).flow,
            });
        } else if let Some((first, dims)) = self.array_vars.get(&self.flat_name(node, elem)) {
            let all = Shaped {
                elems: (0..dims.iter().product())
                    .map(|k| Expr::Var(first + k))
                    .collect(),
                dims: dims.clone(),
            };
            self.element_leaves(&all, &rel, out);
        }
    }

    /// Appends one leaf per element of `chosen` (variables of one array), named `rel[i, j]`,
    /// or `rel` itself for a single element.
    fn element_leaves(&self, chosen: &Shaped, rel: &str, out: &mut Vec<Leaf>) {
        let names = super::tree::expand_indices(&chosen.dims);
        for (k, e) in chosen.elems.iter().enumerate() {
            let Expr::Var(var) = e else { continue };
            let rel = if chosen.dims.is_empty() {
                rel.to_string()
            } else {
                format!("{rel}[{}]", super::tree::index_text(&names[k]))
            };
            out.push(Leaf {
                rel,
                var: *var,
                flow: self.model.var(*var).flow,
            });
        }
    }

    /// The scalar leaves of a connector reference, or `None` if removed; `Err` on errors.
    fn connector_leaves(
        &mut self,
        r: &ast::ComponentRef,
        c: &Connection,
    ) -> Result<Option<(Vec<Leaf>, bool)>, Diagnostic> {
        let outside = r.parts.len() == 1;
        match self.resolve_ref(r, c.scope, &c.iters) {
            Ok(Resolved::Removed) => Ok(None),
            Ok(Resolved::Composite { node }) => {
                if !self.nodes[node].is_connector {
                    return Err(Diagnostic::error(
                        codes::CONNECT,
                        format!("`{}` is not a connector", ref_text(r)),
                    )
                    .with_primary(
                        self.loc_in(c.scope, r.span),
                        "only connectors can be connected",
                    ));
                }
                let mut out = vec![];
                self.leaves(node, &mut out, "");
                Ok(Some((out, outside)))
            }
            Ok(Resolved::Scalar { node, elem }) => {
                let mut out = vec![];
                match self.array_vars.get(&self.flat_name(node, elem)).cloned() {
                    // an array of signal connectors (`u[nin]` of a MISO block), indexed or whole
                    Some((first, dims)) => {
                        let subs = r.parts.last().map_or(&[][..], |p| p.subscripts.as_slice());
                        let chosen = self.subscripted((first, &dims), subs, c.scope, &c.iters)?;
                        self.element_leaves(&chosen, "", &mut out);
                    }
                    None => self.scalar_leaf(node, elem, &mut out, String::new()),
                }
                Ok(Some((out, outside)))
            }
            Ok(_) => Err(Diagnostic::error(
                codes::CONNECT,
                format!("`{}` is not a connector", ref_text(r)),
            )
            .with_primary(self.loc_in(c.scope, r.span), "here")),
            Err(EvalError::Error(d)) => Err(d),
            Err(EvalError::NotConstant(v)) => Err(Diagnostic::error(
                codes::CONNECT,
                format!("cannot resolve `{v}`"),
            )
            .with_primary(self.loc_in(c.scope, r.span), "here")),
        }
    }

    /// The name of the connector `r` of connection `c` with its subscripts evaluated
    /// (`J[2].flange_a` for `J[i + 1].flange_a` in a `for` loop).
    fn instance_name(&mut self, r: &ast::ComponentRef, c: &Connection) -> String {
        let mut out = String::new();
        for (k, p) in r.parts.iter().enumerate() {
            if k > 0 {
                out.push('.');
            }
            out.push_str(&p.ident.name);
            if p.subscripts.is_empty() {
                continue;
            }
            let mut idx = vec![];
            for s in &p.subscripts {
                idx.push(match s {
                    ast::Subscript::Expr(x) => match self.eval(x, c.scope, &c.iters) {
                        Ok(super::eval::Val::Num(v)) => crate::expr::fmt_number(v),
                        _ => "?".to_string(),
                    },
                    ast::Subscript::Colon(_) => ":".to_string(),
                });
            }
            out.push_str(&format!("[{}]", idx.join(",")));
        }
        out
    }

    /// Turns the collected connections into equations.
    pub fn expand_connections(&mut self) {
        let n = self.model.variables.len();
        let mut pot = UnionFind {
            parent: (0..n).collect(),
        };
        // flow occurrences: (var, outside) -> index
        let mut occ: HashMap<(usize, bool), usize> = HashMap::default();
        let mut occ_list: Vec<(usize, bool, Loc)> = vec![];
        let mut flow_uf = UnionFind { parent: vec![] };
        let mut inside_flows: HashSet<usize> = HashSet::default();
        let conns = std::mem::take(&mut self.connections);
        for c in &conns {
            let (a, b) = match (
                self.connector_leaves(&c.a, c),
                self.connector_leaves(&c.b, c),
            ) {
                (Ok(Some(a)), Ok(Some(b))) => (a, b),
                (Ok(None), _) | (_, Ok(None)) => continue,
                (Err(d), _) | (_, Err(d)) => {
                    self.error(d);
                    continue;
                }
            };
            let ((la, oa), (lb, ob)) = (a, b);
            let names_a: BTreeMap<&str, &Leaf> = la.iter().map(|l| (l.rel.as_str(), l)).collect();
            let names_b: BTreeMap<&str, &Leaf> = lb.iter().map(|l| (l.rel.as_str(), l)).collect();
            let ka: Vec<&str> = names_a.keys().copied().collect();
            let kb: Vec<&str> = names_b.keys().copied().collect();
            let flows_match = ka == kb && ka.iter().all(|k| names_a[k].flow == names_b[k].flow);
            if !flows_match {
                let only_a: Vec<&str> = ka
                    .iter()
                    .filter(|k| !names_b.contains_key(*k))
                    .copied()
                    .collect();
                let only_b: Vec<&str> = kb
                    .iter()
                    .filter(|k| !names_a.contains_key(*k))
                    .copied()
                    .collect();
                let detail = if only_a.is_empty() && only_b.is_empty() {
                    "a flow variable is connected to a potential variable".to_string()
                } else {
                    let show = |v: &[&str]| {
                        if v.is_empty() {
                            "nothing".to_string()
                        } else {
                            v.iter()
                                .map(|s| {
                                    if s.is_empty() {
                                        "(the value)".to_string()
                                    } else {
                                        format!("`{s}`")
                                    }
                                })
                                .collect::<Vec<_>>()
                                .join(", ")
                        }
                    };
                    format!(
                        "`{}` has {} that `{}` lacks, and `{}` has {}",
                        ref_text(&c.a),
                        show(&only_a),
                        ref_text(&c.b),
                        ref_text(&c.b),
                        show(&only_b)
                    )
                };
                self.error(
                    Diagnostic::error(
                        codes::CONNECT,
                        format!(
                            "cannot connect `{}` and `{}`: incompatible connectors",
                            ref_text(&c.a),
                            ref_text(&c.b)
                        ),
                    )
                    .with_primary(c.loc, detail)
                    .with_hint("connect connectors of the same type (e.g. two rotational flanges)"),
                );
                continue;
            }
            let an = self.instance_name(&c.a, c);
            let bn = self.instance_name(&c.b, c);
            let prefix = self.nodes[c.scope.node].path.clone();
            let full = |s: &str| {
                if prefix.is_empty() {
                    s.to_string()
                } else {
                    format!("{prefix}.{s}")
                }
            };
            for k in &ka {
                let (x, y) = (names_a[k], names_b[k]);
                if x.flow {
                    for (v, o) in [(x.var, oa), (y.var, ob)] {
                        if !o {
                            inside_flows.insert(v);
                        }
                        if let std::collections::hash_map::Entry::Vacant(e) = occ.entry((v, o)) {
                            e.insert(occ_list.len());
                            occ_list.push((v, o, c.loc));
                            flow_uf.parent.push(flow_uf.parent.len());
                        }
                    }
                    let (i, j) = (occ[&(x.var, oa)], occ[&(y.var, ob)]);
                    flow_uf.union(i, j);
                } else if pot.union(x.var, y.var) {
                    self.model.equations.push(FlatEquation {
                        lhs: Expr::Var(x.var),
                        rhs: Expr::Var(y.var),
                        origin: EquationOrigin::Connection(full(&an), full(&bn)),
                        loc: c.loc,
                    });
                }
            }
        }
        // flow sums, one per set, in order of first occurrence
        let mut sets: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for i in 0..occ_list.len() {
            let r = flow_uf.find(i);
            sets.entry(r).or_default().push(i);
        }
        let mut sets: Vec<Vec<usize>> = sets.into_values().collect();
        sets.sort_by_key(|s| s[0]);
        for set in sets {
            let mut sum: Option<Expr> = None;
            let mut names = vec![];
            for &i in &set {
                let (v, outside, _) = occ_list[i];
                names.push(self.model.var(v).name.clone());
                let term = if outside {
                    Expr::neg(Expr::Var(v))
                } else {
                    Expr::Var(v)
                };
                sum = Some(match sum {
                    None => term,
                    Some(s) => Expr::add(s, term),
                });
            }
            let loc = occ_list[set[0]].2;
            self.model.equations.push(FlatEquation {
                lhs: Expr::Const(0.0),
                rhs: sum.unwrap_or(Expr::Const(0.0)),
                origin: EquationOrigin::FlowSum(names),
                loc,
            });
        }
        // unconnected flows
        for id in 0..n {
            let v = self.model.var(id);
            if v.flow
                && !inside_flows.contains(&id)
                && matches!(v.kind, crate::flat::VarKind::Continuous)
            {
                let name = v.name.clone();
                let loc = v.loc;
                self.model.equations.push(FlatEquation {
                    lhs: Expr::Var(id),
                    rhs: Expr::Const(0.0),
                    origin: EquationOrigin::UnconnectedFlow(name),
                    loc,
                });
            }
        }
    }
}
