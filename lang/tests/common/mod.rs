//! Shared test helpers: a compact, deterministic dump of the AST used by the snapshot
//! harness and a Modelica printer for expressions used by the property tests.
//!
//! The dump prints one line per class, element, section and equation with its byte span
//! (`@start..end`); expressions are printed inline in prefix form (`(+ a (* b c))`) so the
//! tree structure is visible without spans.

#![allow(dead_code)] // each test binary uses a different part of this module

use hmcc_lang::ast::*;
use std::fmt::Write;

/// Dumps a whole file.
pub fn dump_file(f: &File) -> String {
    let mut out = String::new();
    if let Some(w) = &f.within {
        let _ = writeln!(out, "within {}", name(w));
    }
    for c in &f.classes {
        class(&mut out, c, 0);
    }
    out
}

fn pad(n: usize) -> String {
    "  ".repeat(n)
}

fn sp(s: hmcc_lang::Span) -> String {
    format!("@{}..{}", s.start, s.end)
}

fn name(n: &Name) -> String {
    let dotted = n
        .parts
        .iter()
        .map(|p| p.name.as_str())
        .collect::<Vec<_>>()
        .join(".");
    if n.global {
        format!(".{dotted}")
    } else {
        dotted
    }
}

fn desc(d: &Option<StringLit>) -> String {
    d.as_ref()
        .map(|s| format!(" {:?}", s.value))
        .unwrap_or_default()
}

fn class(out: &mut String, c: &ClassDef, ind: usize) {
    let mut head = String::new();
    if c.encapsulated {
        head.push_str("encapsulated ");
    }
    if c.partial {
        head.push_str("partial ");
    }
    let _ = write!(head, "{:?} {}{}", c.kind, c.name.name, desc(&c.description));
    match &c.body {
        ClassBody::Enumeration {
            literals,
            annotation,
        } => {
            let lits: Vec<String> = literals
                .iter()
                .map(|(l, d)| format!("{}{}", l.name, desc(d)))
                .collect();
            let _ = writeln!(
                out,
                "{}{head} = enumeration({}){} {}",
                pad(ind),
                lits.join(", "),
                annotation.as_ref().map(annot).unwrap_or_default(),
                sp(c.span)
            );
        }
        ClassBody::Short {
            prefixes,
            base,
            subscripts,
            modification,
            annotation,
        } => {
            let _ = writeln!(
                out,
                "{}{head} = {}{}{}{}{} {}",
                pad(ind),
                prefix_str(prefixes),
                name(base),
                subs(subscripts),
                modification.as_ref().map(modif).unwrap_or_default(),
                annotation.as_ref().map(annot).unwrap_or_default(),
                sp(c.span)
            );
        }
        ClassBody::Parts {
            elements,
            equations,
            algorithms,
            annotation,
            end_name,
        } => {
            let _ = writeln!(out, "{}{head} {}", pad(ind), sp(c.span));
            for e in elements {
                element(out, e, ind + 1);
            }
            for s in equations {
                let _ = writeln!(
                    out,
                    "{}{}equation {}",
                    pad(ind + 1),
                    if s.initial { "initial " } else { "" },
                    sp(s.span)
                );
                for q in &s.equations {
                    equation(out, q, ind + 2);
                }
            }
            for s in algorithms {
                let _ = writeln!(
                    out,
                    "{}{}algorithm {}",
                    pad(ind + 1),
                    if s.initial { "initial " } else { "" },
                    sp(s.span)
                );
                for q in &s.statements {
                    statement(out, q, ind + 2);
                }
            }
            if let Some(a) = annotation {
                let _ = writeln!(out, "{}class{}", pad(ind + 1), annot(a));
            }
            let _ = writeln!(
                out,
                "{}end {} {}",
                pad(ind),
                end_name.name,
                sp(end_name.span)
            );
        }
    }
}

fn prefix_str(p: &Prefixes) -> String {
    let mut s = String::new();
    if p.redeclare {
        s.push_str("redeclare ");
    }
    if p.replaceable {
        s.push_str("replaceable ");
    }
    if p.final_ {
        s.push_str("final ");
    }
    if p.flow {
        s.push_str("flow ");
    }
    match p.variability {
        Some(Variability::Constant) => s.push_str("constant "),
        Some(Variability::Parameter) => s.push_str("parameter "),
        Some(Variability::Discrete) => s.push_str("discrete "),
        None => {}
    }
    match p.causality {
        Some(Causality::Input) => s.push_str("input "),
        Some(Causality::Output) => s.push_str("output "),
        None => {}
    }
    s
}

fn element(out: &mut String, e: &Element, ind: usize) {
    let vis = match e.visibility {
        Visibility::Public => "",
        Visibility::Protected => "protected ",
    };
    match &e.kind {
        ElementKind::Class(c) => {
            let _ = writeln!(out, "{}{vis}class {}", pad(ind), sp(e.span));
            class(out, c, ind + 1);
        }
        ElementKind::Extends(x) => {
            let _ = writeln!(
                out,
                "{}{vis}extends {}{}{} {}",
                pad(ind),
                name(&x.base),
                x.modification.as_ref().map(modif).unwrap_or_default(),
                x.annotation.as_ref().map(annot).unwrap_or_default(),
                sp(e.span)
            );
        }
        ElementKind::Import(i) => {
            let what = match i {
                Import::Qualified(n) => name(n),
                Import::Unqualified(n) => format!("{}.*", name(n)),
                Import::Renamed(a, n) => format!("{} = {}", a.name, name(n)),
            };
            let _ = writeln!(out, "{}{vis}import {what} {}", pad(ind), sp(e.span));
        }
        ElementKind::Component(c) => {
            let _ = writeln!(
                out,
                "{}{vis}{}{}{} {}{}{}{}{}{} {}",
                pad(ind),
                prefix_str(&c.prefixes),
                name(&c.type_name),
                subs(&c.type_subscripts),
                c.name.name,
                subs(&c.subscripts),
                c.modification.as_ref().map(modif).unwrap_or_default(),
                c.condition
                    .as_ref()
                    .map(|x| format!(" if {}", expr(x)))
                    .unwrap_or_default(),
                desc(&c.description),
                c.annotation.as_ref().map(annot).unwrap_or_default(),
                sp(e.span)
            );
        }
    }
}

fn annot(a: &Annotation) -> String {
    format!(" annotation{}", modif(&a.modification))
}

fn modif(m: &Modification) -> String {
    let mut s = String::new();
    if !m.args.is_empty() || m.binding.is_none() {
        let args: Vec<String> = m
            .args
            .iter()
            .map(|a| {
                let redeclared = match a.redeclare.as_deref() {
                    Some(Redeclaration::Component(c)) => format!(
                        "redeclare {}{} ",
                        name(&c.type_name),
                        c.modification.as_ref().map(modif).unwrap_or_default()
                    ),
                    Some(Redeclaration::Class(c)) => match &c.body {
                        ClassBody::Short { base, .. } => {
                            format!("redeclare class = {} ", name(base))
                        }
                        _ => "redeclare class ".to_string(),
                    },
                    None => String::new(),
                };
                format!(
                    "{redeclared}{}{}{}{}{}",
                    if a.each { "each " } else { "" },
                    if a.final_ { "final " } else { "" },
                    name(&a.name),
                    a.modification.as_ref().map(modif).unwrap_or_default(),
                    desc(&a.description)
                )
            })
            .collect();
        let _ = write!(s, "({})", args.join(", "));
    }
    if let Some(b) = &m.binding {
        let _ = write!(s, " = {}", expr(b));
    }
    s
}

fn subs(s: &[Subscript]) -> String {
    if s.is_empty() {
        return String::new();
    }
    let items: Vec<String> = s
        .iter()
        .map(|x| match x {
            Subscript::Colon(_) => ":".to_string(),
            Subscript::Expr(e) => expr(e),
        })
        .collect();
    format!("[{}]", items.join(", "))
}

fn cref(c: &ComponentRef) -> String {
    c.parts
        .iter()
        .map(|p| format!("{}{}", p.ident.name, subs(&p.subscripts)))
        .collect::<Vec<_>>()
        .join(".")
}

fn args(a: &[FunctionArg]) -> String {
    a.iter()
        .map(|x| match &x.name {
            Some(n) => format!("{}={}", n.name, expr(&x.value)),
            None => expr(&x.value),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn equation(out: &mut String, q: &Equation, ind: usize) {
    let d = desc(&q.description);
    let s = sp(q.span);
    match &q.kind {
        EquationKind::Simple { lhs, rhs } => {
            let _ = writeln!(out, "{}{} = {}{d} {s}", pad(ind), expr(lhs), expr(rhs));
        }
        EquationKind::Connect { a, b } => {
            let _ = writeln!(out, "{}connect {} {}{d} {s}", pad(ind), cref(a), cref(b));
        }
        EquationKind::Call { name, args: a } => {
            let _ = writeln!(out, "{}call {}({}){d} {s}", pad(ind), cref(name), args(a));
        }
        EquationKind::Tuple { targets, rhs } => {
            let t: Vec<String> = targets
                .iter()
                .map(|t| t.as_ref().map(cref).unwrap_or_default())
                .collect();
            let _ = writeln!(
                out,
                "{}tuple ({}) = {}{d} {s}",
                pad(ind),
                t.join(", "),
                expr(rhs)
            );
        }
        EquationKind::If {
            branches,
            else_branch,
        } => {
            for (i, (c, body)) in branches.iter().enumerate() {
                let kw = if i == 0 { "if" } else { "elseif" };
                let _ = writeln!(
                    out,
                    "{}{kw} {}{}",
                    pad(ind),
                    expr(c),
                    if i == 0 {
                        format!("{d} {s}")
                    } else {
                        String::new()
                    }
                );
                for b in body {
                    equation(out, b, ind + 1);
                }
            }
            if !else_branch.is_empty() {
                let _ = writeln!(out, "{}else", pad(ind));
                for b in else_branch {
                    equation(out, b, ind + 1);
                }
            }
        }
        EquationKind::When { branches } => {
            for (i, (c, body)) in branches.iter().enumerate() {
                let kw = if i == 0 { "when" } else { "elsewhen" };
                let _ = writeln!(
                    out,
                    "{}{kw} {}{}",
                    pad(ind),
                    expr(c),
                    if i == 0 {
                        format!("{d} {s}")
                    } else {
                        String::new()
                    }
                );
                for b in body {
                    equation(out, b, ind + 1);
                }
            }
        }
        EquationKind::For { iterators, body } => {
            let its: Vec<String> = iterators
                .iter()
                .map(|i| format!("{} in {}", i.name.name, expr(&i.range)))
                .collect();
            let _ = writeln!(out, "{}for {}{d} {s}", pad(ind), its.join(", "));
            for b in body {
                equation(out, b, ind + 1);
            }
        }
    }
}

fn statement(out: &mut String, q: &Statement, ind: usize) {
    let d = desc(&q.description);
    let s = sp(q.span);
    let list = |out: &mut String, body: &[Statement]| {
        for b in body {
            statement(out, b, ind + 1);
        }
    };
    match &q.kind {
        StatementKind::Assign { target, value } => {
            let _ = writeln!(
                out,
                "{}{} := {}{d} {s}",
                pad(ind),
                cref(target),
                expr(value)
            );
        }
        StatementKind::TupleAssign { targets, value } => {
            let t: Vec<String> = targets
                .iter()
                .map(|t| t.as_ref().map(cref).unwrap_or_default())
                .collect();
            let _ = writeln!(
                out,
                "{}({}) := {}{d} {s}",
                pad(ind),
                t.join(", "),
                expr(value)
            );
        }
        StatementKind::Call { name, args: a } => {
            let _ = writeln!(out, "{}call {}({}){d} {s}", pad(ind), cref(name), args(a));
        }
        StatementKind::If {
            branches,
            else_branch,
        } => {
            for (i, (c, body)) in branches.iter().enumerate() {
                let kw = if i == 0 { "if" } else { "elseif" };
                let _ = writeln!(out, "{}{kw} {}", pad(ind), expr(c));
                list(out, body);
            }
            if !else_branch.is_empty() {
                let _ = writeln!(out, "{}else", pad(ind));
                list(out, else_branch);
            }
        }
        StatementKind::When { branches } => {
            for (i, (c, body)) in branches.iter().enumerate() {
                let kw = if i == 0 { "when" } else { "elsewhen" };
                let _ = writeln!(out, "{}{kw} {}", pad(ind), expr(c));
                list(out, body);
            }
        }
        StatementKind::For { iterators, body } => {
            let its: Vec<String> = iterators
                .iter()
                .map(|i| format!("{} in {}", i.name.name, expr(&i.range)))
                .collect();
            let _ = writeln!(out, "{}for {}{d} {s}", pad(ind), its.join(", "));
            list(out, body);
        }
        StatementKind::While { condition, body } => {
            let _ = writeln!(out, "{}while {}{d} {s}", pad(ind), expr(condition));
            list(out, body);
        }
        StatementKind::Return => {
            let _ = writeln!(out, "{}return{d} {s}", pad(ind));
        }
        StatementKind::Break => {
            let _ = writeln!(out, "{}break{d} {s}", pad(ind));
        }
    }
}

/// Prefix-form dump of an expression: `(+ a (* b c))`, `(call f a b=c)`, `{a b}`, `[a b; c d]`.
pub fn expr(e: &Expr) -> String {
    match &e.kind {
        ExprKind::Integer(i) => i.to_string(),
        ExprKind::Real(r) => format!("{r:?}"),
        ExprKind::String(s) => format!("{s:?}"),
        ExprKind::Bool(b) => b.to_string(),
        ExprKind::Ref(c) => cref(c),
        ExprKind::Call { func, args: a } => {
            if a.is_empty() {
                format!("(call {})", cref(func))
            } else {
                format!("(call {} {})", cref(func), args(a))
            }
        }
        ExprKind::Unary { op, operand } => {
            let o = match op {
                UnaryOp::Neg => "neg",
                UnaryOp::Plus => "pos",
                UnaryOp::Not => "not",
            };
            format!("({o} {})", expr(operand))
        }
        ExprKind::Binary { op, lhs, rhs } => {
            format!("({} {} {})", binop(*op), expr(lhs), expr(rhs))
        }
        ExprKind::If {
            branches,
            else_value,
        } => {
            let mut s = String::from("(if");
            for (c, v) in branches {
                let _ = write!(s, " {} {}", expr(c), expr(v));
            }
            let _ = write!(s, " else {})", expr(else_value));
            s
        }
        ExprKind::Array(items) => format!(
            "{{{}}}",
            items.iter().map(expr).collect::<Vec<_>>().join(" ")
        ),
        ExprKind::Matrix(rows) => format!(
            "[{}]",
            rows.iter()
                .map(|r| r.iter().map(expr).collect::<Vec<_>>().join(" "))
                .collect::<Vec<_>>()
                .join("; ")
        ),
        ExprKind::Range { start, step, stop } => match step {
            Some(s) => format!("(range {} {} {})", expr(start), expr(s), expr(stop)),
            None => format!("(range {} {})", expr(start), expr(stop)),
        },
        ExprKind::End => "end".to_string(),
        ExprKind::Reduction {
            func,
            body,
            iterators,
        } => {
            let its: Vec<String> = iterators
                .iter()
                .map(|i| format!("{} in {}", i.name.name, expr(&i.range)))
                .collect();
            let f = func.as_ref().map(cref).unwrap_or_else(|| "{}".into());
            format!("(reduce {f} {} for {})", expr(body), its.join(", "))
        }
    }
}

/// Operator text as written in `.hmc`.
pub fn binop(op: BinaryOp) -> &'static str {
    op.text()
}

/// Checks spans against the text: every identifier's span holds its name, every name's span
/// holds the dotted name, every description starts with a quote, and every expression span
/// lies inside the span of the equation or declaration holding it.
pub fn check_spans(f: &File, text: &str) -> Result<(), String> {
    let mut c = SpanCheck {
        text,
        errors: vec![],
    };
    for class in &f.classes {
        c.class(class);
    }
    match c.errors.is_empty() {
        true => Ok(()),
        false => Err(c.errors.join("\n")),
    }
}

struct SpanCheck<'t> {
    text: &'t str,
    errors: Vec<String>,
}

impl SpanCheck<'_> {
    fn at(&self, s: hmcc_lang::Span) -> &str {
        self.text
            .get(s.start as usize..s.end as usize)
            .unwrap_or("<out of range>")
    }

    fn ident(&mut self, i: &Ident) {
        if self.at(i.span) != i.name {
            self.errors.push(format!(
                "ident `{}` has span text `{}`",
                i.name,
                self.at(i.span)
            ));
        }
    }

    fn name(&mut self, n: &Name) {
        let compact: String = self
            .at(n.span)
            .chars()
            .filter(|c| !c.is_whitespace())
            .collect();
        if compact != name(n) {
            self.errors.push(format!(
                "name `{}` has span text `{}`",
                name(n),
                self.at(n.span)
            ));
        }
        for p in &n.parts {
            self.ident(p);
        }
    }

    fn desc(&mut self, d: &Option<StringLit>) {
        if let Some(d) = d {
            if !self.at(d.span).starts_with('"') {
                self.errors
                    .push(format!("description has span text `{}`", self.at(d.span)));
            }
        }
    }

    fn inside(&mut self, inner: hmcc_lang::Span, outer: hmcc_lang::Span, what: &str) {
        if inner.start < outer.start || inner.end > outer.end || inner.start >= inner.end {
            self.errors
                .push(format!("{what} span {inner:?} not inside {outer:?}"));
        }
    }

    fn class(&mut self, c: &ClassDef) {
        self.ident(&c.name);
        self.desc(&c.description);
        match &c.body {
            ClassBody::Enumeration { literals, .. } => {
                for (l, d) in literals {
                    self.ident(l);
                    self.desc(d);
                }
            }
            ClassBody::Short {
                base, modification, ..
            } => {
                self.name(base);
                if let Some(m) = modification {
                    self.modification(m, c.span);
                }
            }
            ClassBody::Parts {
                elements,
                equations,
                end_name,
                ..
            } => {
                self.ident(end_name);
                for e in elements {
                    self.inside(e.span, c.span, "element");
                    match &e.kind {
                        ElementKind::Class(k) => self.class(k),
                        ElementKind::Extends(x) => {
                            self.name(&x.base);
                            if let Some(m) = &x.modification {
                                self.modification(m, e.span);
                            }
                        }
                        ElementKind::Import(Import::Qualified(n) | Import::Unqualified(n)) => {
                            self.name(n)
                        }
                        ElementKind::Import(Import::Renamed(a, n)) => {
                            self.ident(a);
                            self.name(n);
                        }
                        ElementKind::Component(k) => {
                            self.name(&k.type_name);
                            self.ident(&k.name);
                            self.desc(&k.description);
                            if let Some(m) = &k.modification {
                                self.modification(m, e.span);
                            }
                            if let Some(x) = &k.condition {
                                self.expr(x, e.span);
                            }
                        }
                    }
                }
                for s in equations {
                    self.inside(s.span, c.span, "section");
                    for q in &s.equations {
                        self.equation(q, s.span);
                    }
                }
            }
        }
    }

    fn modification(&mut self, m: &Modification, outer: hmcc_lang::Span) {
        self.inside(m.span, outer, "modification");
        for a in &m.args {
            self.inside(a.span, m.span, "argument");
            self.name(&a.name);
            self.desc(&a.description);
            if let Some(inner) = &a.modification {
                self.modification(inner, a.span);
            }
        }
        if let Some(b) = &m.binding {
            self.expr(b, m.span);
        }
    }

    fn equation(&mut self, q: &Equation, outer: hmcc_lang::Span) {
        self.inside(q.span, outer, "equation");
        self.desc(&q.description);
        match &q.kind {
            EquationKind::Simple { lhs, rhs } => {
                self.expr(lhs, q.span);
                self.expr(rhs, q.span);
            }
            EquationKind::Connect { a, b } => {
                self.cref(a, q.span);
                self.cref(b, q.span);
            }
            EquationKind::Call { name, args } => {
                self.cref(name, q.span);
                for a in args {
                    self.expr(&a.value, q.span);
                }
            }
            EquationKind::Tuple { targets, rhs } => {
                for t in targets.iter().flatten() {
                    self.cref(t, q.span);
                }
                self.expr(rhs, q.span);
            }
            EquationKind::If {
                branches,
                else_branch,
            } => {
                for (c, body) in branches {
                    self.expr(c, q.span);
                    for b in body {
                        self.equation(b, q.span);
                    }
                }
                for b in else_branch {
                    self.equation(b, q.span);
                }
            }
            EquationKind::When { branches } => {
                for (c, body) in branches {
                    self.expr(c, q.span);
                    for b in body {
                        self.equation(b, q.span);
                    }
                }
            }
            EquationKind::For { iterators, body } => {
                for i in iterators {
                    self.ident(&i.name);
                    self.expr(&i.range, q.span);
                }
                for b in body {
                    self.equation(b, q.span);
                }
            }
        }
    }

    fn cref(&mut self, r: &ComponentRef, outer: hmcc_lang::Span) {
        self.inside(r.span, outer, "reference");
        for p in &r.parts {
            self.ident(&p.ident);
            for s in &p.subscripts {
                if let Subscript::Expr(e) = s {
                    self.expr(e, r.span);
                }
            }
        }
    }

    fn expr(&mut self, e: &Expr, outer: hmcc_lang::Span) {
        self.inside(e.span, outer, "expression");
        let s = e.span;
        match &e.kind {
            ExprKind::Ref(r) => self.cref(r, s),
            ExprKind::Call { func, args } => {
                self.cref(func, s);
                for a in args {
                    if let Some(n) = &a.name {
                        self.ident(n);
                    }
                    self.expr(&a.value, s);
                }
            }
            ExprKind::Unary { operand, .. } => self.expr(operand, s),
            ExprKind::Binary { lhs, rhs, .. } => {
                self.expr(lhs, s);
                self.expr(rhs, s);
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                for (c, v) in branches {
                    self.expr(c, s);
                    self.expr(v, s);
                }
                self.expr(else_value, s);
            }
            ExprKind::Array(items) => items.iter().for_each(|x| self.expr(x, s)),
            ExprKind::Matrix(rows) => rows.iter().flatten().for_each(|x| self.expr(x, s)),
            ExprKind::Range { start, step, stop } => {
                self.expr(start, s);
                if let Some(st) = step {
                    self.expr(st, s);
                }
                self.expr(stop, s);
            }
            ExprKind::Reduction {
                func,
                body,
                iterators,
            } => {
                if let Some(f) = func {
                    self.cref(f, s);
                }
                self.expr(body, s);
                for i in iterators {
                    self.ident(&i.name);
                    self.expr(&i.range, s);
                }
            }
            ExprKind::Integer(_)
            | ExprKind::Real(_)
            | ExprKind::Bool(_)
            | ExprKind::String(_)
            | ExprKind::End => {}
        }
    }
}

/// Whether a file uses a construct that the fast parser leaves to pest (see `fast.rs`):
/// algorithm sections, `(a, b) = f(x)` equations, reductions and comprehensions, and the
/// keywords of replaceable elements.
pub fn left_to_pest(f: &hmcc_lang::ast::File, text: &str) -> bool {
    let words = [
        "replaceable",
        "redeclare",
        "constrainedby",
        "inner",
        "outer",
    ];
    if text
        .split(|c: char| !c.is_ascii_alphanumeric() && c != '_')
        .any(|w| words.contains(&w))
    {
        return true;
    }
    fn class(c: &hmcc_lang::ast::ClassDef) -> bool {
        let hmcc_lang::ast::ClassBody::Parts {
            elements,
            algorithms,
            ..
        } = &c.body
        else {
            return false;
        };
        !algorithms.is_empty()
            || elements.iter().any(|e| match &e.kind {
                hmcc_lang::ast::ElementKind::Class(c) => class(c),
                _ => false,
            })
    }
    let dump = dump_file(f);
    f.classes.iter().any(class) || dump.contains("(reduce ") || dump.contains("tuple (")
}
