//! Parser fixtures: every `tests/data/parse/ok/*.hmc` must parse (its AST dump is
//! snapshotted) and every `tests/data/parse/err/*.hmc` must fail (its rendered diagnostic is
//! snapshotted). Generated inputs check the nesting and length limits.

mod common;

use hmcc_lang::{parse, render, SourceMap};
use std::path::Path;

fn fixtures(dir: &str) -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/parse")
        .join(dir);
    let mut files: Vec<_> = std::fs::read_dir(&root)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", root.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let text = std::fs::read_to_string(&p)
                .unwrap_or_else(|e| panic!("cannot read {}: {e}", p.display()));
            (name, text)
        })
        .collect()
}

/// Parses `text` as file `name` and renders the error, or panics if it parses.
fn render_error(name: &str, text: &str) -> String {
    let mut sources = SourceMap::new();
    let id = sources.add(format!("{name}.hmc"), text);
    match parse(id, text) {
        Ok(_) => panic!("{name}: expected a parse error"),
        Err(e) => render(&sources, &[e.to_diagnostic(id)]),
    }
}

#[test]
fn ok_fixtures_parse() {
    let files = fixtures("ok");
    assert!(
        files.len() >= 15,
        "expected at least 15 ok fixtures, found {}",
        files.len()
    );
    for (name, text) in files {
        let mut sources = SourceMap::new();
        let id = sources.add(format!("{name}.hmc"), text.as_str());
        let file = match parse(id, &text) {
            Ok(f) => f,
            Err(e) => panic!(
                "{name} failed to parse:\n{}",
                render(&sources, &[e.to_diagnostic(id)])
            ),
        };
        assert_eq!(
            file.span.end as usize,
            text.len(),
            "{name}: file span covers the text"
        );
        if let Err(e) = common::check_spans(&file, &text) {
            panic!("{name}: spans do not match the text:\n{e}");
        }
        insta::assert_snapshot!(format!("ok@{name}"), common::dump_file(&file));
    }
}

#[test]
fn err_fixtures_fail() {
    let files = fixtures("err");
    assert!(
        files.len() >= 8,
        "expected at least 8 err fixtures, found {}",
        files.len()
    );
    for (name, text) in files {
        let rendered = render_error(&name, &text);
        assert!(
            rendered.contains("error[E01"),
            "{name}: parse errors use E01xx codes:\n{rendered}"
        );
        insta::assert_snapshot!(format!("err@{name}"), rendered);
    }
}

fn model_with_rhs(rhs: &str) -> String {
    format!("model M\n  Real x;\nequation\n  x = {rhs};\nend M;\n")
}

#[test]
fn twenty_thousand_parentheses_are_rejected_at_the_201st() {
    let n = 20_000;
    let text = model_with_rhs(&format!("{}1{}", "(".repeat(n), ")".repeat(n)));
    let err = parse(hmcc_lang::SourceId(0), &text).expect_err("too deep");
    assert_eq!(err.code, "E0102");
    let first = text.find('(').expect("has a paren");
    assert_eq!(
        err.span.start as usize,
        first + 200,
        "points at the first bracket beyond the limit"
    );
    assert!(err.message.contains("20000 levels"), "{}", err.message);
    let rendered = render_error("deep_parens", &text);
    assert!(rendered.starts_with("deep_parens.hmc:4:"), "{rendered}");
}

/// Runs `f` on a thread with the 8 MiB stack of a program's main thread: unoptimised pest
/// code needs more than the 2 MiB of a test thread for 200 levels (with less it fails
/// cleanly with E0102, see `small_stacks_fail_cleanly`).
fn with_main_stack(f: impl FnOnce() + Send + 'static) {
    std::thread::Builder::new()
        .stack_size(8 << 20)
        .spawn(f)
        .expect("spawn")
        .join()
        .expect("no panic");
}

#[test]
fn nesting_at_the_limit_parses() {
    with_main_stack(|| {
        // 199 brackets inside the one of `f(...)`: exactly 200 levels, of each kind.
        let n = 199;
        for (open, close) in [
            ("(", ")"),
            ("f(", ")"),
            ("{", "}"),
            ("a[", "]"),
            ("-(", ")"),
        ] {
            let rhs = format!("f({}x{})", open.repeat(n), close.repeat(n));
            let file = parse(hmcc_lang::SourceId(0), &model_with_rhs(&rhs));
            assert!(file.is_ok(), "{open}: {:?}", file.err());
            let rhs = format!("f({}x{})", open.repeat(n + 1), close.repeat(n + 1));
            let err = parse(hmcc_lang::SourceId(0), &model_with_rhs(&rhs)).expect_err("201 levels");
            assert_eq!(err.code, "E0102");
        }
    });
}

#[test]
fn small_stacks_fail_cleanly() {
    // On a 256 KiB stack, 200 levels do not fit: the parser must say so instead of crashing.
    let rhs = format!("f({}1{})", "a[".repeat(199), "]".repeat(199));
    let text = model_with_rhs(&rhs);
    let result = std::thread::Builder::new()
        .stack_size(256 << 10)
        .spawn(move || {
            parse(hmcc_lang::SourceId(0), &text)
                .map(|_| ())
                .map_err(|e| e.code)
        })
        .expect("spawn")
        .join()
        .expect("no crash");
    assert_eq!(result, Err("E0102"));
}

#[test]
fn brackets_in_strings_and_comments_do_not_count() {
    let deep = "(".repeat(500);
    let text = format!("model M \"{deep}\"\n  // {deep}\n  /* {deep} */\n  Real x;\nend M;\n");
    parse(hmcc_lang::SourceId(0), &text).expect("brackets inside strings and comments are ignored");
}

#[test]
fn long_operator_chains_do_not_overflow() {
    // A sum of 900 terms folds into a left-leaning tree 900 deep.
    let terms: Vec<String> = (0..900).map(|i| format!("x{i}")).collect();
    let text = model_with_rhs(&terms.join(" + "));
    let file = parse(hmcc_lang::SourceId(0), &text).expect("900 terms parse");
    let hmcc_lang::ast::ClassBody::Parts { equations, .. } = &file.classes[0].body else {
        panic!("long class")
    };
    let hmcc_lang::ast::EquationKind::Simple { rhs, .. } = &equations[0].equations[0].kind else {
        panic!("simple")
    };
    // Walk down the left spine: 899 additions, last operand x0.
    let mut node = rhs;
    let mut adds = 0;
    while let hmcc_lang::ast::ExprKind::Binary {
        op: hmcc_lang::ast::BinaryOp::Add,
        lhs,
        ..
    } = &node.kind
    {
        adds += 1;
        node = lhs;
    }
    assert_eq!(adds, 899);
    assert_eq!(common::expr(node), "x0");

    // 20 000 terms: rejected cleanly instead of building a tree whose drop would overflow.
    let terms: Vec<String> = (0..20_000).map(|i| format!("x{i}")).collect();
    let text = model_with_rhs(&terms.join(" + "));
    let err = parse(hmcc_lang::SourceId(0), &text).expect_err("too long");
    assert_eq!(err.code, "E0102");
}

#[test]
fn long_elseif_chains_are_flat() {
    let n = 5_000;
    let mut rhs = String::from("if t < 0 then 0");
    for i in 1..n {
        rhs.push_str(&format!(" elseif t < {i} then {i}"));
    }
    rhs.push_str(" else -1");
    let text = model_with_rhs(&rhs);
    let file = parse(hmcc_lang::SourceId(0), &text).expect("elseif chain parses");
    let hmcc_lang::ast::ClassBody::Parts { equations, .. } = &file.classes[0].body else {
        panic!("long class")
    };
    let hmcc_lang::ast::EquationKind::Simple { rhs, .. } = &equations[0].equations[0].kind else {
        panic!("simple")
    };
    let hmcc_lang::ast::ExprKind::If { branches, .. } = &rhs.kind else {
        panic!("if expression")
    };
    assert_eq!(branches.len(), n);
}

#[test]
fn deep_else_if_nesting_is_rejected() {
    // `else if` (two words) nests; 5000 levels must give an error, not a crash.
    let mut rhs = String::new();
    for i in 0..5000 {
        rhs.push_str(&format!("if t < {i} then {i} else "));
    }
    rhs.push('0');
    let err = parse(hmcc_lang::SourceId(0), &model_with_rhs(&rhs)).expect_err("too deep");
    assert_eq!(err.code, "E0102");
}

#[test]
fn deep_equation_nesting_is_rejected() {
    let n = 5000;
    let mut body = String::new();
    for _ in 0..n {
        body.push_str("if c then ");
    }
    body.push_str("x = 1;");
    for _ in 0..n {
        body.push_str(" end if;");
    }
    let text =
        format!("model M\n  Real x;\n  parameter Boolean c = true;\nequation\n  {body}\nend M;\n");
    let err = parse(hmcc_lang::SourceId(0), &text).expect_err("too deep");
    assert_eq!(err.code, "E0102");
}

#[test]
fn repository_models_and_library_parse() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for dir in ["stdlib", "models"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
            continue;
        };
        let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for p in paths
            .into_iter()
            .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
        {
            let text = std::fs::read_to_string(&p).expect("readable");
            let mut sources = SourceMap::new();
            let id = sources.add(p.display().to_string(), text.as_str());
            match parse(id, &text) {
                Ok(file) => {
                    if let Err(e) = common::check_spans(&file, &text) {
                        panic!("{}: spans do not match the text:\n{e}", p.display());
                    }
                }
                Err(e) => panic!("{}", render(&sources, &[e.to_diagnostic(id)])),
            }
        }
    }
}

#[test]
fn constraining_clauses_keep_their_modifiers_and_local_classes_their_replaceable_prefix() {
    let text = "model M\n  replaceable Inertia load constrainedby Inertia(J = 4) \"Load\";\n  replaceable model Shaft = Spring;\n  model Fixed = Spring;\nend M;\n";
    let file = parse(hmcc_lang::SourceId(0), text).expect("parses");
    let hmcc_lang::ast::ClassBody::Parts { elements, .. } = &file.classes[0].body else {
        panic!("a long class");
    };
    let mut replaceable_classes = vec![];
    let mut constraint_args = vec![];
    for e in elements {
        match &e.kind {
            hmcc_lang::ast::ElementKind::Component(c) => {
                assert_eq!(
                    c.constraint.as_ref().map(|n| n.parts[0].name.as_str()),
                    Some("Inertia")
                );
                let m = c
                    .constraint_modification
                    .as_ref()
                    .expect("constrainedby modifier");
                constraint_args.extend(m.args.iter().map(|a| a.name.parts[0].name.clone()));
            }
            hmcc_lang::ast::ElementKind::Class(d) => {
                replaceable_classes.push((d.name.name.clone(), d.replaceable))
            }
            _ => {}
        }
    }
    assert_eq!(constraint_args, ["J"]);
    assert_eq!(
        replaceable_classes,
        [("Shaft".to_string(), true), ("Fixed".to_string(), false)]
    );
}
