//! Property tests of the parser: arbitrary text, token soups and mutated fixtures never make
//! it panic and always give errors located inside the text; randomly generated expressions,
//! printed with the fewest parentheses Modelica's precedence allows, parse back to the same
//! tree. The fast hand-written parser and the pest grammar agree on all of these inputs and
//! on fixtures mutated several times: both accept with equal trees, or both reject.

mod common;

use hmcc_lang::parser::{parse_fast, parse_with_pest};
use hmcc_lang::{parse, render, SourceId, SourceMap};
use proptest::prelude::*;

/// Parses `text`; on error checks the span and that the diagnostic renders.
fn check_no_panic(text: &str) {
    match parse(SourceId(0), text) {
        Ok(file) => {
            assert_eq!(file.span.end as usize, text.len());
            if let Err(e) = common::check_spans(&file, text) {
                panic!("spans do not match the text:\n{e}");
            }
        }
        Err(e) => {
            let (s, t) = (e.span.start as usize, e.span.end as usize);
            assert!(
                s <= t && t <= text.len(),
                "span {s}..{t} outside text of {} bytes",
                text.len()
            );
            assert!(
                text.is_char_boundary(s) && text.is_char_boundary(t),
                "span {s}..{t} splits a character"
            );
            assert!(e.code.starts_with("E01"), "code {}", e.code);
            let mut sources = SourceMap::new();
            let id = sources.add("soup.hmc", text);
            let rendered = render(&sources, &[e.to_diagnostic(id)]);
            assert!(rendered.contains(&e.message));
        }
    }
}

/// The fast parser and the pest path agree on `text`: equal trees or both reject, and
/// `parse` returns exactly pest's result.
fn check_agreement(text: &str) -> Result<(), TestCaseError> {
    let pest = parse_with_pest(SourceId(0), text);
    match (&pest, parse_fast(text)) {
        (Ok(reference), Some(tree)) => {
            prop_assert!(tree == *reference, "trees differ for {:?}", text)
        }
        (Err(_), None) => {}
        (Ok(reference), None) if common::left_to_pest(reference, text) => {}
        (Ok(_), None) => {
            return Err(TestCaseError::fail(format!(
                "the fast parser gives up on {text:?}, which pest accepts"
            )))
        }
        (Err(e), Some(_)) => {
            return Err(TestCaseError::fail(format!(
                "the fast parser accepts {text:?}, which pest rejects: {e:?}"
            )))
        }
    }
    prop_assert_eq!(parse(SourceId(0), text), pest);
    Ok(())
}

/// Characters inserted by the mutation property: delimiters, operator pieces, quotes,
/// comment starts, blanks and letters that turn identifiers into keywords or numbers into
/// bad literals.
const MUTATION_CHARS: &[char] = &[
    ' ', '\n', '\t', '(', ')', '[', ']', '{', '}', ';', ',', '.', ':', '=', '+', '-', '*', '/',
    '^', '<', '>', '"', '\\', 'e', 'E', 'd', 'x', '_', '0', '9', '\u{FEFF}', '\u{0C}',
];

/// Blanks and comments put between the tokens of a printed expression.
const TRIVIA: &[&str] = &[" ", "  ", "\n", "\t", "/* c */", "// c\n", " /**/ "];

/// One edit of a text: delete `cut` bytes at `at`, then insert a token or a character.
type Edit = (prop::sample::Index, usize, Option<&'static str>, char);

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    prop::collection::vec(
        (
            any::<prop::sample::Index>(),
            0usize..6,
            prop::option::of(prop::sample::select(VOCABULARY)),
            prop::sample::select(MUTATION_CHARS),
        ),
        1..4,
    )
}

/// Applies `edits` to `text`, keeping character boundaries.
fn mutate(text: &str, edits: &[Edit]) -> String {
    let mut text = text.to_string();
    for (at, cut, token, ch) in edits {
        let mut pos = at.index(text.len() + 1);
        while !text.is_char_boundary(pos) {
            pos -= 1;
        }
        let mut end = (pos + cut).min(text.len());
        while !text.is_char_boundary(end) {
            end += 1;
        }
        let insert = token.map_or_else(|| ch.to_string(), str::to_string);
        text.replace_range(pos..end, &insert);
    }
    text
}

/// Every fixture under `tests/data/parse` (ok and err).
fn all_fixture_texts() -> Vec<String> {
    let mut texts = fixture_texts();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/parse/err");
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .expect("fixtures")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    texts.extend(
        paths
            .iter()
            .map(|p| std::fs::read_to_string(p).expect("readable")),
    );
    texts
}

const VOCABULARY: &[&str] = &[
    "model",
    "package",
    "connector",
    "type",
    "end",
    "M",
    "x",
    "y",
    "der",
    "equation",
    "initial",
    "if",
    "then",
    "else",
    "elseif",
    "when",
    "elsewhen",
    "for",
    "in",
    "loop",
    "connect",
    "parameter",
    "Real",
    "=",
    ";",
    ",",
    "(",
    ")",
    "[",
    "]",
    "{",
    "}",
    ".",
    ":",
    "+",
    "-",
    "*",
    "/",
    "^",
    "<",
    "<=",
    "==",
    "<>",
    "and",
    "or",
    "not",
    "1",
    "2.5",
    "1e-3",
    "\"s\"",
    "\"",
    "annotation",
    "extends",
    "import",
    "*",
    "/*",
    "*/",
    "//",
    "\n",
    "'",
    "algorithm",
    ":=",
    "protected",
    "public",
    "true",
    "within",
    "1.2.3",
    "\\",
    "é",
    "each",
    "final",
];

fn soup() -> impl Strategy<Value = String> {
    prop::collection::vec(prop::sample::select(VOCABULARY), 0..80).prop_map(|t| t.join(" "))
}

fn fixture_texts() -> Vec<String> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/parse/ok");
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .expect("fixtures")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| std::fs::read_to_string(p).expect("readable"))
        .collect()
}

// ------------------------------------------------------------------ generated expressions

/// A generated expression; `dump` matches `common::expr` on the parsed tree.
#[derive(Debug, Clone)]
enum Gen {
    Int(i64),
    Real(f64, &'static str),
    Bool(bool),
    Ref(Vec<(&'static str, Vec<Gen>)>),
    Call(&'static str, Vec<(Option<&'static str>, Gen)>),
    Array(Vec<Gen>),
    Neg(Box<Gen>),
    Not(Box<Gen>),
    Bin(&'static str, Box<Gen>, Box<Gen>),
    If(Vec<(Gen, Gen)>, Box<Gen>),
}

const IDENTS: &[&str] = &["x", "y", "flange_a", "w_rel", "ends", "iff", "time", "J1"];
const FUNCS: &[&str] = &["sin", "f", "pre", "interpolate1D", "smooth"];
const NAMED: &[&str] = &["a", "extrapolate"];
const REALS: &[(f64, &str)] = &[
    (0.5, "0.5"),
    (1.5, "1.5"),
    (1e-3, "1e-3"),
    (2.5e4, "2.5E+4"),
    (3.0, "3."),
];
const OPS: &[&str] = &[
    "+", "-", "*", "/", "^", "and", "or", "<", "<=", ">", ">=", "==", "<>",
];

/// Precedence as in the parser: if 0, or 1, and 2, not 3, relations 4, +- and unary minus 5,
/// */ 6, ^ 7, primaries 8.
fn prec(g: &Gen) -> u8 {
    match g {
        Gen::If(..) => 0,
        Gen::Not(_) => 3,
        Gen::Neg(_) => 5,
        Gen::Bin(op, ..) => match *op {
            "or" => 1,
            "and" => 2,
            "+" | "-" => 5,
            "*" | "/" => 6,
            "^" => 7,
            _ => 4,
        },
        _ => 8,
    }
}

fn wrap(g: &Gen, parens: bool) -> String {
    if parens {
        format!("({})", print(g))
    } else {
        print(g)
    }
}

/// Modelica text with the fewest parentheses the grammar needs.
fn print(g: &Gen) -> String {
    match g {
        Gen::Int(i) => i.to_string(),
        Gen::Real(_, text) => text.to_string(),
        Gen::Bool(b) => b.to_string(),
        Gen::Ref(parts) => parts
            .iter()
            .map(|(id, subs)| {
                if subs.is_empty() {
                    id.to_string()
                } else {
                    format!(
                        "{id}[{}]",
                        subs.iter().map(print).collect::<Vec<_>>().join(", ")
                    )
                }
            })
            .collect::<Vec<_>>()
            .join("."),
        Gen::Call(f, args) => format!(
            "{f}({})",
            args.iter()
                .map(|(n, v)| match n {
                    Some(n) => format!("{n} = {}", print(v)),
                    None => print(v),
                })
                .collect::<Vec<_>>()
                .join(", ")
        ),
        Gen::Array(items) => format!(
            "{{{}}}",
            items.iter().map(print).collect::<Vec<_>>().join(", ")
        ),
        Gen::Neg(x) => format!("-{}", wrap(x, prec(x) < 6)),
        Gen::Not(x) => format!("not {}", wrap(x, prec(x) < 4)),
        Gen::Bin(op, l, r) => {
            let p = prec(g);
            let (lp, rp) = match p {
                7 => (prec(l) < 8, prec(r) < 8),
                4 => (prec(l) <= 4, prec(r) <= 4),
                _ => (prec(l) < p, prec(r) <= p),
            };
            format!("{} {op} {}", wrap(l, lp), wrap(r, rp))
        }
        Gen::If(branches, e) => {
            let mut s = String::new();
            for (i, (c, v)) in branches.iter().enumerate() {
                s.push_str(if i == 0 { "if " } else { " elseif " });
                s.push_str(&format!("{} then {}", print(c), print(v)));
            }
            format!("{s} else {}", print(e))
        }
    }
}

/// The prefix form `common::expr` prints for the parsed tree.
fn dump(g: &Gen) -> String {
    match g {
        Gen::Int(i) => i.to_string(),
        Gen::Real(v, _) => format!("{v:?}"),
        Gen::Bool(b) => b.to_string(),
        Gen::Ref(parts) => parts
            .iter()
            .map(|(id, subs)| {
                if subs.is_empty() {
                    id.to_string()
                } else {
                    format!(
                        "{id}[{}]",
                        subs.iter().map(dump).collect::<Vec<_>>().join(", ")
                    )
                }
            })
            .collect::<Vec<_>>()
            .join("."),
        Gen::Call(f, args) if args.is_empty() => format!("(call {f})"),
        Gen::Call(f, args) => format!(
            "(call {f} {})",
            args.iter()
                .map(|(n, v)| match n {
                    Some(n) => format!("{n}={}", dump(v)),
                    None => dump(v),
                })
                .collect::<Vec<_>>()
                .join(" ")
        ),
        Gen::Array(items) => format!(
            "{{{}}}",
            items.iter().map(dump).collect::<Vec<_>>().join(" ")
        ),
        Gen::Neg(x) => format!("(neg {})", dump(x)),
        Gen::Not(x) => format!("(not {})", dump(x)),
        Gen::Bin(op, l, r) => format!("({op} {} {})", dump(l), dump(r)),
        Gen::If(branches, e) => {
            let mut s = String::from("(if");
            for (c, v) in branches {
                s.push_str(&format!(" {} {}", dump(c), dump(v)));
            }
            format!("{s} else {})", dump(e))
        }
    }
}

fn leaf() -> impl Strategy<Value = Gen> {
    prop_oneof![
        (0i64..1000).prop_map(Gen::Int),
        prop::sample::select(REALS).prop_map(|(v, t)| Gen::Real(v, t)),
        any::<bool>().prop_map(Gen::Bool),
        prop::collection::vec(prop::sample::select(IDENTS), 1..3)
            .prop_map(|ids| Gen::Ref(ids.into_iter().map(|i| (i, vec![])).collect())),
    ]
}

fn gen_expr() -> impl Strategy<Value = Gen> {
    leaf().prop_recursive(6, 64, 4, |inner| {
        prop_oneof![
            3 => (prop::sample::select(OPS), inner.clone(), inner.clone())
                .prop_map(|(op, l, r)| Gen::Bin(op, Box::new(l), Box::new(r))),
            1 => inner.clone().prop_map(|x| Gen::Neg(Box::new(x))),
            1 => inner.clone().prop_map(|x| Gen::Not(Box::new(x))),
            1 => (prop::collection::vec((inner.clone(), inner.clone()), 1..3), inner.clone())
                .prop_map(|(b, e)| Gen::If(b, Box::new(e))),
            1 => (
                prop::sample::select(FUNCS),
                prop::collection::vec((prop::option::of(prop::sample::select(NAMED)), inner.clone()), 0..3)
            )
                .prop_map(|(f, args)| Gen::Call(f, args)),
            1 => prop::collection::vec(inner.clone(), 1..3).prop_map(Gen::Array),
            1 => (prop::sample::select(IDENTS), prop::collection::vec(inner.clone(), 1..3))
                .prop_map(|(id, subs)| Gen::Ref(vec![(id, subs), ("phi", vec![])])),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in ".{0,200}") {
        check_no_panic(&text);
    }

    #[test]
    fn token_soups_never_panic(body in soup()) {
        check_no_panic(&body);
        check_no_panic(&format!("model M\n  Real x;\nequation\n  {body}\nend M;\n"));
    }

    #[test]
    fn mutated_fixtures_never_panic(
        index in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        cut in 0usize..8,
        insert in prop::sample::select(VOCABULARY),
    ) {
        let texts = fixture_texts();
        let text = index.get(&texts);
        let mut pos = at.index(text.len() + 1);
        while !text.is_char_boundary(pos) {
            pos -= 1;
        }
        let mut end = (pos + cut).min(text.len());
        while !text.is_char_boundary(end) {
            end += 1;
        }
        let mutated = format!("{}{insert}{}", &text[..pos], &text[end..]);
        check_no_panic(&mutated);
    }

    #[test]
    fn printed_expressions_parse_back_to_the_same_tree(g in gen_expr()) {
        let source = print(&g);
        let text = format!("model M\nequation\n  z = {source};\nend M;\n");
        let file = match parse(SourceId(0), &text) {
            Ok(f) => f,
            Err(e) => return Err(TestCaseError::fail(format!("`{source}` failed: {}", e.message))),
        };
        let hmcc_lang::ast::ClassBody::Parts { equations, .. } = &file.classes[0].body else {
            return Err(TestCaseError::fail("not a long class"));
        };
        let hmcc_lang::ast::EquationKind::Simple { rhs, .. } = &equations[0].equations[0].kind else {
            return Err(TestCaseError::fail("not a simple equation"));
        };
        prop_assert_eq!(common::expr(rhs), dump(&g), "source: {}", source);
        // The span of the right-hand side is exactly the printed text.
        prop_assert_eq!(&text[rhs.span.start as usize..rhs.span.end as usize], source.as_str());
    }

    #[test]
    fn fast_and_pest_agree_on_token_soups(body in soup()) {
        check_agreement(&body)?;
        check_agreement(&format!("model M\n  Real x;\nequation\n  {body}\nend M;\n"))?;
    }

    #[test]
    fn fast_and_pest_agree_on_mutated_fixtures(
        index in any::<prop::sample::Index>(),
        edits in edits(),
    ) {
        let texts = all_fixture_texts();
        let text: &String = index.get(&texts);
        check_agreement(&mutate(text, &edits))?;
    }

    #[test]
    fn fast_and_pest_agree_on_expressions_with_trivia(
        g in gen_expr(),
        blanks in prop::collection::vec(prop::sample::select(TRIVIA), 64),
        edits in edits(),
    ) {
        // Each blank of the printed expression becomes some trivia, which moves the spans
        // that pest's rules extend over trailing blanks.
        let mut source = String::new();
        for (i, piece) in print(&g).split(' ').enumerate() {
            if i > 0 {
                source.push_str(blanks[i % blanks.len()]);
            }
            source.push_str(piece);
        }
        let text = format!("model M \"d\" + \"e\"\n  Real z(start = {source}) ;\nequation\n  z = {source} ;\nend M;\n");
        check_agreement(&text)?;
        check_agreement(&mutate(&text, &edits))?;
    }
}

/// The library, the shipped models and the component test models: larger texts with
/// imports, short classes, annotations and every kind of equation.
fn repository_texts() -> Vec<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut texts = Vec::new();
    for dir in ["stdlib", "models", "tests/components"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir)) else {
            continue;
        };
        let mut paths: Vec<_> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
            .collect();
        paths.sort();
        texts.extend(
            paths
                .iter()
                .map(|p| std::fs::read_to_string(p).expect("readable")),
        );
    }
    texts
}

proptest! {
    // Each case parses a whole library file twice (pest is slow unoptimised): few cases.
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn fast_and_pest_agree_on_mutated_repository_files(
        index in any::<prop::sample::Index>(),
        edits in edits(),
    ) {
        let texts = repository_texts();
        prop_assume!(!texts.is_empty());
        let text: &String = index.get(&texts);
        check_agreement(&mutate(text, &edits))?;
    }
}
