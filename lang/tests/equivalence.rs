//! The fast hand-written parser against the pest grammar (`parse_fast` vs `parse_with_pest`)
//! on every `.hmc` file of the repository: parser fixtures (ok and err), the standard
//! library, the shipped models and the test models of the other crates. Where pest accepts,
//! the fast parser must build the identical tree (spans included); where pest rejects, the
//! fast parser must reject too; and `parse` must return exactly what pest returns, errors
//! included.

mod common;

use hmcc_lang::parser::{parse_fast, parse_with_pest};
use hmcc_lang::{parse, SourceId};
use std::path::{Path, PathBuf};

/// All `.hmc` files below `dir`, recursively, sorted.
fn hmc_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        if p.is_dir() {
            hmc_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "hmc") {
            out.push(p);
        }
    }
}

/// Checks one text; returns whether pest accepted it.
fn check(label: &str, text: &str) -> bool {
    let pest = parse_with_pest(SourceId(0), text);
    let fast = parse_fast(text);
    assert_eq!(
        parse(SourceId(0), text),
        pest,
        "{label}: parse differs from the pest path"
    );
    match (&pest, fast) {
        (Ok(reference), Some(tree)) => {
            assert!(
                tree == *reference,
                "{label}: the fast parser builds a different tree"
            );
            true
        }
        (Ok(reference), None) if common::left_to_pest(reference, text) => true,
        (Ok(_), None) => panic!("{label}: the fast parser gives up on a valid file"),
        (Err(_), None) => false,
        (Err(e), Some(_)) => panic!("{label}: the fast parser accepts what pest rejects: {e:?}"),
    }
}

#[test]
fn every_repository_file_parses_identically() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = Vec::new();
    for dir in [
        "lang/tests/data",
        "stdlib",
        "models",
        "tests",
        "compiler/tests",
    ] {
        hmc_files(&root.join(dir), &mut files);
    }
    let (mut accepted, mut rejected) = (0, 0);
    for p in &files {
        let text = std::fs::read_to_string(p).expect("readable");
        let label = p.display().to_string();
        let ok = check(&label, &text);
        let in_err_dir = label.contains("/parse/err/");
        if label.contains("/parse/") {
            assert_eq!(ok, !in_err_dir, "{label}: fixture outcome");
        }
        match ok {
            true => accepted += 1,
            false => rejected += 1,
        }
    }
    assert!(accepted >= 40, "only {accepted} accepted files");
    assert!(rejected >= 25, "only {rejected} rejected files");
}

#[test]
fn every_prefix_of_a_fixture_agrees() {
    // Truncations stop the input everywhere: inside tokens, strings, comments and blocks.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/parse/ok");
    let mut files = Vec::new();
    hmc_files(&path, &mut files);
    for p in files.iter().step_by(3) {
        let text = std::fs::read_to_string(p).expect("readable");
        for (cut, _) in text.char_indices().step_by(7) {
            check(&format!("{}[..{cut}]", p.display()), &text[..cut]);
        }
    }
}

fn model_with_rhs(rhs: &str) -> String {
    format!("model M\n  Real x;\nequation\n  x = {rhs};\nend M;\n")
}

#[test]
fn deep_nesting_is_left_to_pest() {
    // Within pest's limits but beyond the fast parser's: same result through the fallback.
    for n in [20, 30, 60] {
        let text = model_with_rhs(&format!("{}1{}", "(".repeat(n), ")".repeat(n)));
        let pest = parse_with_pest(SourceId(0), &text);
        assert!(pest.is_ok(), "{n} levels");
        assert_eq!(parse(SourceId(0), &text), pest);
        assert_eq!(parse_fast(&text).is_some(), n < 24, "{n} levels");
    }
}

#[test]
fn builder_checks_are_kept() {
    // Accepted by the grammar, rejected by the tree builder: the fast parser must not accept.
    for rhs in [
        "a < b < c",
        "a * -b",
        "a < not b",
        "99999999999999999999",
        "1e999",
        "\"\\q\"",
    ] {
        let text = model_with_rhs(rhs);
        assert!(parse_fast(&text).is_none(), "{rhs}");
        assert!(parse_with_pest(SourceId(0), &text).is_err(), "{rhs}");
    }
    // ... but only where the builder looks: an import's comment is never decoded.
    let text = "package P\n  import A.B \"\\q\";\nend P;\n";
    check("import comment", text);
    assert!(parse_fast(text).is_some());
    // A backtracked alternative does not leave its failed check behind: `x = "\q"` inside
    // an import's annotation is parsed but never built.
    let text = "package P\n  import A.B annotation(x = 1 < 2 < 3);\nend P;\n";
    check("import annotation", text);
}

#[test]
fn small_stacks_never_crash_the_fast_parser() {
    // Every nesting depth the fast parser handles, on stacks from tiny to ample: it parses
    // the same tree as pest on a big stack, or leaves the input to pest (E0102 there).
    for kib in [96, 128, 192, 512] {
        for n in (1..30).step_by(4) {
            let text = model_with_rhs(&format!("f({}1{})", "a[".repeat(n), "]".repeat(n)));
            let reference = parse_with_pest(SourceId(0), &text).expect("fits a test thread");
            let result = std::thread::Builder::new()
                .stack_size(kib << 10)
                .spawn(move || (parse_fast(&text), parse(SourceId(0), &text)))
                .expect("spawn")
                .join()
                .expect("no crash");
            if let (Some(tree), _) | (None, Ok(tree)) = &result {
                assert!(*tree == reference, "{n} levels on {kib} KiB");
            }
            if let (_, Err(e)) = &result {
                assert_eq!(e.code, "E0102", "{n} levels on {kib} KiB");
            }
        }
    }
}

#[test]
fn tricky_constructs_agree() {
    // Bodies of `model M ... end M;` (valid and invalid), chosen at the grammar's choice
    // points, around its lookaheads and where pest's spans pick up trailing blanks.
    let bodies = [
        "Real x[2, 3](each start = 0) = {{1, 2, 3}, {4, 5, 6}} \"d\" + \"e\" annotation(a = 1);",
        "Real m[2, 2] = [1, 2; 3, 4]; Real v[:] = {1, 2};",
        "equation x = m[end, :]; y = m[1:2, 1:2:end];",
        "equation x = a .^ 2 .+ b ./ c .* d .- e;",
        "equation x = a ^ -b;",
        "equation x = a ^ b ^ c;",
        "equation x = - a ^ 2; y = not a < b and c or d;",
        "equation x = f(a == 1, b = 2, c = = 3);",
        "equation x = f(a = b == c);",
        "equation der(x) = -x; when initial() then reinit(x, 1); end when;",
        "equation initial () = x;",
        "initial equation x = 1; equation y = 2; initial equation z = 3;",
        "equation if a then x = 1; elseif b then x = 2; else x = 3; end if;",
        "equation when a then x = 1; elsewhen b then x = 2; end when;",
        "equation for i in 1:3, j in {1, 2} loop x[i] = j; end for;",
        "equation for i in 1:3 loop end for; if a then else end if;",
        "equation connect(a.b[1], c.d); connect(a, b) \"wire\" annotation(Line(points = {{0, 0}, {1, 1}}));",
        "equation assert(x > 0, \"x \\\"positive\\\"\\n\"); terminate(\"t\");",
        "equation x = if a then 1 elseif b then 2 else if c then 3 else 4;",
        "equation x = if a then 1;",
        "equation x = 1. + 1.e5 + 2.5E-3 + 007;",
        "equation x = 1e; ",
        "equation x = 1..2;",
        "equation x = .5;",
        "equation x = 1.2.3;",
        "equation x = a . b . c [1] . d;",
        "equation x = a.b.*;",
        "equation (x) = (((y)));",
        "equation (f(x));",
        "equation x;",
        "equation x = y = z;",
        "equation x = true and false or end;",
        "equation x = \"a\" + \"b\";",
        "equation x = {};",
        "equation x = [];",
        "equation x = f();",
        "equation x = a:b; y = a : b : c ;",
        "parameter Real p = 1 if q; input Real u; output Real y; flow Real f; discrete Real d;",
        "final parameter Real p(final min = 0) = 1; constant Integer n = 2;",
        "extends Base(x = 1) annotation(a = 1); extends B2;",
        "import A.B; import A.*; import C = A.B.C; import A.B \"comment\";",
        "protected Real x; public Real y; equation x = y; protected Real z;",
        "model Inner Real a; end Inner; Inner i;",
        "encapsulated partial block B end B; type T = Real[3](unit = \"m\") \"len\";",
        "connector C = input Real \"c\" annotation(x = 1);",
        "annotation(Documentation(info = \"<html>\"));",
        "Real x /* c */ ( /* c */ start /* c */ = /* c */ 1 /* c */ ) /* c */ ; // end",
        "Real \u{FEFF}x\u{0C};",
        "Real x; equation x = y // comment at the very end",
        "Real x = ;",
        "Real end;",
        "Real x = a <> b == c;",
        "Real x = a < not b;",
        "Real x = a * -b;",
        "Real x = 99999999999999999999;",
        "Real x = \"\\q\";",
        "Real x(start = 1) = 2 = 3;",
        "Real x := 1;",
        "each Real x;",
        "Real x, y[2], z(start = 1) if c \"d\";",
        "Real x,;",
        "within P;",
    ];
    for body in bodies {
        for sep in [" ", "\n  ", " /* c */ ", "//\n"] {
            let spaced = body.replace(' ', sep);
            for text in [
                format!("model M\n  {body}\nend M;\n"),
                format!("within P.Q;\nmodel M {body} end M;"),
                format!("\u{FEFF}// header\nmodel M \"d\"\n  {spaced}\nend M;"),
            ] {
                check(&format!("{text:?}"), &text);
            }
        }
    }
    for text in [
        "",
        "within;",
        "within P;",
        "within P; model M end M;",
        "final model M end M;",
        "model M end N;",
        "model M end M",
        "model end M;",
        "/* open",
        "model M \"open",
        "model M end M; /* c */",
        "package P model M end M; end P; model N end N;",
    ] {
        check(&format!("{text:?}"), text);
    }
}

#[test]
fn expression_depth_limit_agrees_at_the_boundary() {
    // A chain of n operands is n levels deep (MAX_EXPR_DEPTH = 1000); prefixes, powers,
    // calls, arrays, ranges and `if` add one level each around it.
    let chain = |n: usize, op: &str| (0..n).map(|i| format!("x{i}")).collect::<Vec<_>>().join(op);
    for n in [1000, 1001] {
        for wrap in [
            "{c}",
            "-({c})",
            "({c}) ^ 2",
            "f({c})",
            "{{{c}}}",
            "[{c}]",
            "({c}):3",
            "if {c} then 1 else 2",
            "not ({c})",
            "a[{c}]",
            "der({c})",
        ] {
            let rhs = wrap.replace("{c}", &chain(n, " + "));
            check(&format!("{wrap} with {n} operands"), &model_with_rhs(&rhs));
        }
        for op in [" and ", " * "] {
            check(
                &format!("{n} operands of {op}"),
                &model_with_rhs(&chain(n, op)),
            );
        }
    }
}
