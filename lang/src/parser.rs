//! Parser for `.hmc` text: pest grammar (`grammar.pest`) plus a tree builder.
//!
//! Contract: [`parse`] never panics, never recurses without bound and never loops forever on
//! any input. It returns the whole [`File`] or the first [`ParseError`]. Before pest runs, a
//! lexical pass rejects unterminated strings/comments and bracket nesting deeper than
//! [`MAX_BRACKET_DEPTH`]. While building the tree, nesting of `if`/`when`/`for` and classes is
//! limited to [`MAX_BLOCK_DEPTH`], and every expression tree to [`MAX_EXPR_DEPTH`] levels
//! (operator chains are folded iteratively, but a 100 000-term sum would still give a tree too
//! deep for the recursive `Drop`, `Clone` and passes that consume it). pest checks the
//! remaining native stack at its checkpoints and so does the tree builder, so a thread with a
//! small stack gets E0102 rather than a crash.
//! After the lexical pass, [`parse`] first tries the faster hand-written parser of `fast.rs`,
//! which builds the same tree for every input this module accepts and hands every other input
//! back to it; [`parse_with_pest`] and [`parse_fast`] run one path each, for tests.
//! Error codes: E0101 syntax error, E0102 nesting too deep, E0103 bad number literal,
//! E0104 bad string/comment, E0105 unsupported Modelica construct.

use crate::ast::*;
use crate::diagnostic::Diagnostic;
use crate::source::{Loc, SourceId, Span};
use pest::iterators::Pair;
use pest::Parser as _;

mod grammar {
    //! The pest-generated parser; `Rule` stays private to this module tree.
    #[derive(pest_derive::Parser)]
    #[grammar = "grammar.pest"]
    pub(super) struct HmcParser;
}

use grammar::{HmcParser, Rule};

/// Deepest bracket nesting (`(`, `[`, `{` together) accepted by [`parse`].
pub const MAX_BRACKET_DEPTH: usize = 200;
/// Deepest nesting of `if`/`when`/`for` equations, `if` expressions and classes.
pub const MAX_BLOCK_DEPTH: usize = 200;
/// Deepest expression tree (a chain `a + b + c` of n operands is n levels deep).
pub const MAX_EXPR_DEPTH: u32 = 1000;

/// A syntax error with its location and the tokens that would have been accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    /// Stable diagnostic code (`E0101` ... `E0105`, see the module documentation).
    pub code: &'static str,
    /// One-line message naming what was found and what was expected.
    pub message: String,
    /// The offending token (or the bracket that is nested too deeply).
    pub span: Span,
    /// Readable names of what would have been accepted (may be empty).
    pub expected: Vec<String>,
}

impl ParseError {
    pub(crate) fn new(code: &'static str, message: impl Into<String>, span: Span) -> Self {
        ParseError {
            code,
            message: message.into(),
            span,
            expected: vec![],
        }
    }

    /// Converts the error into a diagnostic located in `source`.
    pub fn to_diagnostic(&self, source: SourceId) -> Diagnostic {
        let label = match self.expected.len() {
            0 => String::new(),
            _ => format!("expected {}", join_or(&self.expected)),
        };
        Diagnostic::error(self.code, self.message.clone())
            .with_primary(Loc::new(source, self.span), label)
    }
}

type Result<T> = std::result::Result<T, ParseError>;

/// Parses one `.hmc` text into its AST.
///
/// The hand-written parser of `fast.rs` builds the tree; whenever it cannot (any syntax
/// error, a check of the tree builder failing, or nesting deep enough that stack limits may
/// matter) the pest grammar decides, so that results and every error are those of
/// [`parse_with_pest`].
pub fn parse(_source: SourceId, text: &str) -> Result<File> {
    lexical_check(text)?;
    match crate::fast::parse(text) {
        Some(file) => Ok(file),
        None => pest_parse(text),
    }
}

/// [`parse`] using only the pest grammar and its tree builder: the reference that the fast
/// parser must agree with. Exposed for the equivalence tests; use [`parse`].
#[doc(hidden)]
pub fn parse_with_pest(_source: SourceId, text: &str) -> Result<File> {
    lexical_check(text)?;
    pest_parse(text)
}

/// [`parse`] using only the fast parser: `None` wherever [`parse`] would fall back to pest.
/// Exposed for the equivalence tests; use [`parse`].
#[doc(hidden)]
pub fn parse_fast(text: &str) -> Option<File> {
    lexical_check(text).ok()?;
    crate::fast::parse(text)
}

/// The pest grammar and tree builder, after the lexical pre-pass.
fn pest_parse(text: &str) -> Result<File> {
    let mut pairs = match HmcParser::parse(Rule::file, text) {
        Ok(pairs) => pairs,
        Err(first) => {
            let detailed = detailed_error(text).unwrap_or(first);
            return Err(convert_pest_error(text, &detailed));
        }
    };
    let file = pairs
        .next()
        .ok_or_else(|| ParseError::new("E0101", "empty parse", Span::new(0, text.len())))?;
    Builder {
        text,
        block_depth: 0,
        nesting: 0,
    }
    .file(file)
}

/// Failed parses currently re-running with pest's detailed error tracking.
static DETAILED_PARSES: std::sync::Mutex<usize> = std::sync::Mutex::new(0);

/// Parses `text` again with pest's detailed tracking of expected tokens, which costs about as
/// much as the parse itself and is only needed for the message. The switch is process-wide
/// (read when a parse starts): it is on while at least one such re-parse runs, counted under a
/// lock so that concurrent failing parses keep it, and off again afterwards so that later
/// successful parses do not pay for the tracking.
fn detailed_error(text: &str) -> Option<pest::error::Error<Rule>> {
    let lock = || DETAILED_PARSES.lock().unwrap_or_else(|e| e.into_inner());
    {
        let mut n = lock();
        *n += 1;
        pest::set_error_detail(true);
    }
    let result = HmcParser::parse(Rule::file, text).err();
    let mut n = lock();
    *n -= 1;
    if *n == 0 {
        pest::set_error_detail(false);
    }
    result
}

// ------------------------------------------------------------------------------------------
// Lexical pre-pass

/// The bytes that [`lexical_check`] acts on: comment starts, quotes and brackets.
static LEXICAL_SPECIAL: [bool; 256] = {
    let mut t = [false; 256];
    let mut k = 0;
    let special = b"/\"([{)]}";
    while k < special.len() {
        t[special[k] as usize] = true;
        k += 1;
    }
    t
};

/// Rejects unterminated strings and comments and too-deep bracket nesting, skipping the
/// contents of strings and comments. Linear in the input.
fn lexical_check(text: &str) -> Result<()> {
    let b = text.as_bytes();
    let mut i = 0;
    let mut depth = 0usize;
    let mut max_depth = 0usize;
    let mut first_too_deep: Option<usize> = None;
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'*') => match text[i + 2..].find("*/") {
                Some(k) => i += 2 + k + 2,
                None => {
                    return Err(ParseError::new(
                        "E0104",
                        "unterminated block comment",
                        Span::new(i, i + 2),
                    ));
                }
            },
            b'"' => {
                let start = i;
                i += 1;
                loop {
                    match b.get(i) {
                        None => {
                            return Err(ParseError::new(
                                "E0104",
                                "unterminated string literal",
                                Span::new(start, start + 1),
                            ));
                        }
                        Some(b'\\') => i += 2,
                        Some(b'"') => {
                            i += 1;
                            break;
                        }
                        Some(_) => i += 1,
                    }
                }
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                max_depth = max_depth.max(depth);
                if depth > MAX_BRACKET_DEPTH && first_too_deep.is_none() {
                    first_too_deep = Some(i);
                }
                i += 1;
            }
            b')' | b']' | b'}' => {
                depth = depth.saturating_sub(1);
                i += 1;
            }
            _ => {
                i += 1;
                while i < b.len() && !LEXICAL_SPECIAL[b[i] as usize] {
                    i += 1;
                }
            }
        }
    }
    match first_too_deep {
        Some(at) => Err(ParseError::new(
            "E0102",
            format!("expression nested too deeply ({max_depth} levels; at most {MAX_BRACKET_DEPTH} are supported)"),
            Span::new(at, at + 1),
        )),
        None => crate::nesting::block_nesting_check(text),
    }
}

// ------------------------------------------------------------------------------------------
// pest errors → ParseError

/// The kinds of tokens the error reporter distinguishes.
enum Token {
    Eof,
    Ident,
    Keyword,
    Number,
    String,
    Symbol,
}

/// Skips whitespace and comments from `pos`.
fn skip_trivia(text: &str, mut pos: usize) -> usize {
    let b = text.as_bytes();
    loop {
        match b.get(pos) {
            Some(b' ' | b'\t' | b'\r' | b'\n' | 0x0c) => pos += 1,
            Some(b'/') if b.get(pos + 1) == Some(&b'/') => {
                while pos < b.len() && b[pos] != b'\n' {
                    pos += 1;
                }
            }
            Some(b'/') if b.get(pos + 1) == Some(&b'*') => match text[pos + 2..].find("*/") {
                Some(k) => pos += 4 + k,
                None => return b.len(),
            },
            _ => return pos,
        }
    }
}

const KEYWORDS: &[&str] = &[
    "algorithm",
    "and",
    "annotation",
    "block",
    "break",
    "class",
    "connect",
    "connector",
    "constant",
    "constrainedby",
    "der",
    "discrete",
    "each",
    "else",
    "elseif",
    "elsewhen",
    "encapsulated",
    "end",
    "enumeration",
    "equation",
    "expandable",
    "extends",
    "external",
    "false",
    "final",
    "flow",
    "for",
    "function",
    "if",
    "import",
    "impure",
    "in",
    "initial",
    "inner",
    "input",
    "loop",
    "model",
    "not",
    "operator",
    "or",
    "outer",
    "output",
    "package",
    "parameter",
    "partial",
    "protected",
    "public",
    "pure",
    "record",
    "redeclare",
    "replaceable",
    "return",
    "stream",
    "then",
    "true",
    "type",
    "when",
    "while",
    "within",
];

/// The token starting at `pos` (which must be a char boundary) and its end.
fn token_at(text: &str, pos: usize) -> (Token, usize) {
    let b = text.as_bytes();
    let Some(&c) = b.get(pos) else {
        return (Token::Eof, pos);
    };
    let is_word = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    if c.is_ascii_alphabetic() || c == b'_' {
        let mut end = pos;
        while end < b.len() && is_word(b[end]) {
            end += 1;
        }
        let kind = if KEYWORDS.contains(&&text[pos..end]) {
            Token::Keyword
        } else {
            Token::Ident
        };
        return (kind, end);
    }
    if c.is_ascii_digit() {
        let mut end = pos;
        while end < b.len() {
            let d = b[end];
            let sign_after_e =
                (d == b'+' || d == b'-') && end > pos && matches!(b[end - 1], b'e' | b'E');
            if is_word(d) || d == b'.' || sign_after_e {
                end += 1;
            } else {
                break;
            }
        }
        return (Token::Number, end);
    }
    if c == b'"' {
        let mut end = pos + 1;
        while end < b.len() && b[end] != b'"' {
            end += if b[end] == b'\\' { 2 } else { 1 };
        }
        return (Token::String, (end + 1).min(b.len()));
    }
    for op in [":=", "<=", ">=", "==", "<>", ".+", ".-", ".*", "./", ".^"] {
        if text[pos..].starts_with(op) {
            return (Token::Symbol, pos + 2);
        }
    }
    let len = text[pos..].chars().next().map_or(1, char::len_utf8);
    (Token::Symbol, pos + len)
}

/// Whether `s` is a well-formed number literal of the grammar.
fn is_valid_number(s: &str) -> bool {
    let b = s.as_bytes();
    let mut i = 0;
    let digits = |i: &mut usize| {
        let start = *i;
        while *i < b.len() && b[*i].is_ascii_digit() {
            *i += 1;
        }
        *i > start
    };
    if !digits(&mut i) {
        return false;
    }
    if b.get(i) == Some(&b'.') {
        i += 1;
        digits(&mut i);
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        i += 1;
        if matches!(b.get(i), Some(b'+' | b'-')) {
            i += 1;
        }
        if !digits(&mut i) {
            return false;
        }
    }
    i == b.len()
}

/// Readable name of a grammar rule in "expected ..." lists, or `None` for rules that only
/// make noise there.
fn rule_name(rule: Rule) -> Option<&'static str> {
    Some(match rule {
        Rule::IDENT | Rule::name | Rule::component_ref | Rule::ref_part => "identifier",
        Rule::number => "number",
        Rule::string | Rule::string_comment => "string",
        Rule::expression
        | Rule::simple_expression
        | Rule::operation
        | Rule::operand
        | Rule::primary
        | Rule::subscript
        | Rule::function_arg => "expression",
        Rule::equation | Rule::equation_list => "equation",
        Rule::element | Rule::component_clause => "declaration",
        Rule::class_definition | Rule::class_kind => "class definition",
        Rule::rel_op | Rule::add_op | Rule::mul_op | Rule::pow_op | Rule::K_AND | Rule::K_OR => {
            "operator"
        }
        Rule::array_subscripts => "`[`",
        Rule::class_modification | Rule::call_args | Rule::modification => "`(`",
        Rule::annotation | Rule::K_ANNOTATION => "`annotation`",
        Rule::K_END => "`end`",
        Rule::K_THEN => "`then`",
        Rule::K_ELSE => "`else`",
        Rule::K_ELSEIF => "`elseif`",
        Rule::K_ELSEWHEN => "`elsewhen`",
        Rule::K_LOOP => "`loop`",
        Rule::K_IN => "`in`",
        Rule::K_IF | Rule::condition => "`if`",
        Rule::K_FOR => "`for`",
        Rule::K_WHEN => "`when`",
        Rule::K_EQUATION | Rule::equation_section => "`equation`",
        Rule::EOI => "end of file",
        _ => return None,
    })
}

/// Sort key putting the most telling expectations first.
fn expectation_rank(s: &str) -> usize {
    match s {
        "`;`" => 0,
        "`)`" | "`]`" | "`}`" => 1,
        "`=`" | "`then`" | "`else`" | "`loop`" | "`in`" | "`if`" | "`for`" | "`when`" => 2,
        "identifier" => 3,
        "expression" => 4,
        "`,`" => 5,
        "`end`" => 6,
        "end of file" => 50,
        _ if s.starts_with('`') && s.len() <= 4 => 20,
        _ => 10,
    }
}

fn join_or(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [a] => a.clone(),
        [init @ .., last] => format!("{} or {}", init.join(", "), last),
    }
}

/// Turns a pest error into a [`ParseError`] that names the offending token.
fn convert_pest_error(text: &str, e: &pest::error::Error<Rule>) -> ParseError {
    let raw_pos = match e.location {
        pest::error::InputLocation::Pos(p) => p,
        pest::error::InputLocation::Span((s, _)) => s,
    };
    let pos = skip_trivia(text, raw_pos.min(text.len()));
    if let pest::error::ErrorVariant::CustomError { message } = &e.variant {
        let code = if message.contains("limit") {
            "E0102"
        } else {
            "E0101"
        };
        let msg = if code == "E0102" {
            "input nested too deeply for the available stack".to_string()
        } else {
            message.clone()
        };
        return ParseError::new(code, msg, Span::new(pos, pos + 1));
    }
    let mut expected: Vec<String> = Vec::new();
    let mut push = |s: String| {
        if !expected.contains(&s) {
            expected.push(s);
        }
    };
    if let pest::error::ErrorVariant::ParsingError { positives, .. } = &e.variant {
        for r in positives {
            if let Some(n) = rule_name(*r) {
                push(n.to_string());
            }
        }
    }
    if let Some(attempts) = e.parse_attempts() {
        for t in attempts.expected_tokens() {
            // `ParsingToken` is not exported; its `Display` is the literal text for plain
            // tokens, `a..b` for character ranges and `BUILTIN_RULE` for built-ins.
            let token = t.to_string();
            let is_range = token.chars().count() == 4 && token.get(1..3) == Some("..");
            let is_word = token.bytes().all(|c| c.is_ascii_alphabetic() || c == b'_');
            const OPERATORS: &[&str] = &[
                "+", "-", "*", "/", "^", ".+", ".-", ".*", "./", ".^", "<", "<=", ">", ">=", "==",
                "<>",
            ];
            if OPERATORS.contains(&token.as_str()) || token == "and" || token == "or" {
                push("operator".to_string());
            } else if !token.is_empty()
                && !is_range
                && (!is_word || KEYWORDS.contains(&token.as_str()))
            {
                push(format!("`{token}`"));
            }
        }
    }
    normalize_expected(&mut expected);

    let (kind, end) = token_at(text, pos);
    let tok = &text[pos..end];
    let span = Span::new(pos, end.max(pos));
    let found = match kind {
        Token::Eof => "end of file".to_string(),
        Token::Keyword => format!("keyword `{tok}`"),
        Token::String => "a string".to_string(),
        _ => format!("`{tok}`"),
    };
    // `x := 1`: pest stops at the `=` after having read `:` as the start of a range.
    if tok == "=" && text[..pos].ends_with(':') {
        return ParseError::new(
            "E0105",
            unsupported_message(&Token::Symbol, ":=").unwrap_or_default(),
            Span::new(pos - 1, end),
        );
    }
    if tok == "for" && expected.iter().any(|e| e == "`)`" || e == "`}`") {
        return ParseError::new(
            "E0105",
            "iterators in reductions and array constructors (`sum(x[i] for i in 1:n)`, `{f(i) for i in 1:n}`) are not supported; apply `sum`, `min`, `max`, `product` to an array (`sum(x)`) or write a `for` loop",
            span,
        );
    }
    if let Some(unsupported) = unsupported_message(&kind, tok) {
        return ParseError::new("E0105", unsupported, span);
    }
    if matches!(kind, Token::Number) && !is_valid_number(tok) {
        return ParseError::new("E0103", format!("invalid number literal `{tok}`"), span);
    }
    let after_operand = expected.iter().any(|e| e == "operator");
    if (tok == "^" || tok == ".^") && after_operand {
        return ParseError::new(
            "E0101",
            format!(
                "`{tok}` cannot be chained: write `a {tok} (b {tok} c)` or `(a {tok} b) {tok} c`"
            ),
            span,
        );
    }
    if expected.first().is_some_and(|e| e == "`;`") {
        if let Some(prev_end) = end_of_previous_line(text, pos) {
            return ParseError {
                code: "E0101",
                message: format!(
                    "expected `;` at the end of this line, found {found} on the next line"
                ),
                span: Span::new(prev_end, prev_end),
                expected: vec!["`;`".into()],
            };
        }
    }
    if matches!(kind, Token::Ident)
        && expected.iter().any(|e| e == "`=`")
        && follows_word(text, pos)
    {
        return ParseError {
            code: "E0101",
            message: format!(
                "expected `=`, found {found}; declarations go before the first equation section or after `public`/`protected`"
            ),
            span,
            expected,
        };
    }
    if matches!(kind, Token::Eof) && expected.iter().any(|e| e == "`end`") {
        return ParseError {
            code: "E0101",
            message: "unexpected end of file: a class or an `if`/`for`/`when` block is not closed with `end`".into(),
            span,
            expected,
        };
    }
    let reserved = matches!(kind, Token::Keyword) && expected.iter().any(|e| e == "identifier");
    let message = match (expected.is_empty(), reserved) {
        (true, _) => format!("unexpected {found}"),
        (false, false) => format!("expected {}, found {found}", join_or(&expected)),
        (false, true) => format!(
            "expected {}, found {found}, which is reserved and cannot be used as a name",
            join_or(&expected)
        ),
    };
    ParseError {
        code: "E0101",
        message,
        span,
        expected,
    }
}

/// Drops expectations implied by broader ones, orders them by how telling they are and keeps
/// a handful.
fn normalize_expected(expected: &mut Vec<String>) {
    let has = |e: &Vec<String>, x: &str| e.iter().any(|s| s == x);
    let trivia = |s: &str| {
        let inner = s.trim_matches('`');
        inner.is_empty()
            || inner.chars().all(|c| c.is_whitespace() || c == '\u{FEFF}')
            || matches!(inner, "//" | "/*")
    };
    expected.retain(|s| !trivia(s));
    const EXPRESSION_START: &[&str] = &[
        "identifier",
        "number",
        "string",
        "`(`",
        "`[`",
        "`{`",
        "`der`",
        "`true`",
        "`false`",
        "`initial`",
        "`end`",
        "`not`",
        "`if`",
        "operator",
    ];
    const DECLARATION_START: &[&str] = &[
        "`parameter`",
        "`constant`",
        "`discrete`",
        "`input`",
        "`output`",
        "`flow`",
        "`final`",
        "`import`",
        "`extends`",
        "`public`",
        "`protected`",
        "`encapsulated`",
        "`partial`",
        "class definition",
    ];
    const CLASS_START: &[&str] = &[
        "`package`",
        "`model`",
        "`block`",
        "`connector`",
        "`record`",
        "`type`",
        "`function`",
        "`encapsulated`",
        "`partial`",
        "`final`",
    ];
    if has(expected, "expression") || has(expected, "equation") {
        let keep_end = has(expected, "equation");
        expected.retain(|s| !EXPRESSION_START.contains(&s.as_str()) || (keep_end && s == "`end`"));
    }
    if has(expected, "equation") {
        expected.retain(|s| !matches!(s.as_str(), "`for`" | "`when`" | "`if`" | "`connect`"));
    }
    if has(expected, "declaration") {
        expected.retain(|s| {
            !DECLARATION_START.contains(&s.as_str()) && !CLASS_START.contains(&s.as_str())
        });
    } else if has(expected, "`model`") {
        expected.retain(|s| !CLASS_START.contains(&s.as_str()));
        expected.push("class definition".into());
    }
    if has(expected, "operator") || has(expected, "string") {
        expected.retain(|s| !matches!(s.as_str(), "`.`" | "`:`" | "`\"`"));
    }
    expected.sort_by_key(|s| expectation_rank(s));
    expected.truncate(5);
}

/// Whether the code just before `pos` (over blanks) ends in an identifier character, as in
/// `Real y` read as an equation.
fn follows_word(text: &str, pos: usize) -> bool {
    let before = text[..pos].trim_end();
    before.len() < pos && before.ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_')
}

/// If `pos` starts a line (only blanks before it) and the previous line ends in code rather
/// than a comment, the byte just after that code.
fn end_of_previous_line(text: &str, pos: usize) -> Option<usize> {
    let before = &text[..pos];
    let trimmed = before.trim_end_matches([' ', '\t', '\r']);
    if !trimmed.ends_with('\n') {
        return None;
    }
    let code_end = trimmed.trim_end().len();
    let line_start = text[..code_end].rfind('\n').map_or(0, |i| i + 1);
    let line = &text[line_start..code_end];
    if code_end == 0 || line.contains("//") || line.contains("*/") {
        return None;
    }
    Some(code_end)
}

/// A specific message for Modelica features that `.hmc` leaves out.
fn unsupported_message(kind: &Token, tok: &str) -> Option<String> {
    let what = match (kind, tok) {
        (Token::Keyword, "algorithm") => {
            "an `algorithm` section cannot start here: it follows the elements or another section of a class"
        }
        (Token::Keyword, "class") => {
            "the `class` restriction is not supported; use `model`, `block`, `record`, ..."
        }
        (Token::Keyword, "stream") => "`stream` connectors are not supported",
        (Token::Keyword, "expandable") => "expandable connectors are not supported",
        (Token::Keyword, "external") => "external functions are not supported",
        (Token::Keyword, "operator") => "operator records and overloading are not supported",
        (Token::Keyword, "pure" | "impure") => {
            "`pure`/`impure` function prefixes are not supported"
        }
        (Token::Keyword, "while" | "break" | "return") => {
            "`while`, `break` and `return` are statements: write them in an `algorithm` section"
        }
        (Token::Symbol, ":=") => {
            "`:=` assignments belong to algorithm sections; in an equation section write `=`"
        }
        _ => return None,
    };
    Some(what.to_string())
}

// ------------------------------------------------------------------------------------------
// Tree building

/// The conditions of an `if` or `when` statement with their statements.
type StatementBranches = Vec<(Expr, Vec<Statement>)>;

/// A call, or a reduction when the single argument was followed by iterators.
fn call_kind(
    func: ComponentRef,
    mut args: Vec<FunctionArg>,
    iterators: Option<Vec<ForIterator>>,
) -> ExprKind {
    match (iterators, args.pop()) {
        (Some(iterators), Some(body)) => ExprKind::Reduction {
            func: Some(func),
            body: Box::new(body.value),
            iterators,
        },
        (_, last) => {
            args.extend(last);
            ExprKind::Call { func, args }
        }
    }
}

fn span_of(p: &Pair<Rule>) -> Span {
    Span::new(p.as_span().start(), p.as_span().end())
}

/// The only child of `p`, if it has exactly one.
fn only_child<'i>(p: &Pair<'i, Rule>) -> Option<Pair<'i, Rule>> {
    let mut it = p.clone().into_inner();
    match (it.next(), it.next()) {
        (Some(only), None) => Some(only),
        _ => None,
    }
}

fn ident(p: &Pair<Rule>) -> Ident {
    Ident {
        name: p.as_str().to_string(),
        span: span_of(p),
    }
}

/// Converts pest pairs to AST nodes, tracking nesting depth.
struct Builder<'t> {
    text: &'t str,
    /// Current nesting of `if`/`when`/`for` and classes.
    block_depth: usize,
    /// Current recursion depth of expression and modification conversion.
    nesting: usize,
}

/// Whether the current thread has the native stack reserve that pest itself requires at each
/// of its checkpoints (pest measures the real stack bounds of the thread).
pub(crate) fn stack_available() -> bool {
    pest::ParserState::<Rule>::new("")
        .check_stack_limit()
        .is_ok()
}

impl Builder<'_> {
    /// Error with a message pointing at the token starting at or after `pos`.
    fn error_at(&self, code: &'static str, message: String, pos: usize) -> ParseError {
        let pos = skip_trivia(self.text, pos);
        let (_, end) = token_at(self.text, pos);
        ParseError::new(code, message, Span::new(pos, end))
    }

    /// Counts one level of recursion and, every few levels, checks that enough native stack
    /// is left (the recursion follows the nesting that pest accepted, but a frame here may
    /// be larger than pest's).
    fn descend(&mut self, at: usize) -> Result<()> {
        self.nesting += 1;
        if self.nesting.is_multiple_of(4) && !stack_available() {
            return Err(ParseError::new(
                "E0102",
                "input nested too deeply for the available stack",
                Span::new(at, at + 1),
            ));
        }
        Ok(())
    }

    fn enter_block(&mut self, p: &Pair<Rule>) -> Result<()> {
        self.block_depth += 1;
        if self.block_depth > MAX_BLOCK_DEPTH {
            return Err(ParseError::new(
                "E0102",
                format!(
                    "`if`/`when`/`for` blocks and classes nested too deeply (at most {MAX_BLOCK_DEPTH} levels are supported)"
                ),
                Span::new(p.as_span().start(), p.as_span().start() + 1),
            ));
        }
        if !stack_available() {
            let at = p.as_span().start();
            return Err(ParseError::new(
                "E0102",
                "input nested too deeply for the available stack",
                Span::new(at, at + 1),
            ));
        }
        Ok(())
    }

    fn leave_block(&mut self) {
        self.block_depth -= 1;
    }

    fn file(&mut self, p: Pair<Rule>) -> Result<File> {
        let span = span_of(&p);
        let mut within = None;
        let mut classes = Vec::new();
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::within_clause => {
                    within = c
                        .into_inner()
                        .find(|x| x.as_rule() == Rule::name)
                        .map(|n| self.name(n));
                }
                Rule::class_definition => classes.push(self.class_definition(c)?),
                _ => {}
            }
        }
        Ok(File {
            within,
            classes,
            span,
        })
    }

    fn name(&self, p: Pair<Rule>) -> Name {
        let span = span_of(&p);
        let mut global = false;
        let mut parts = vec![];
        for i in p.into_inner() {
            match i.as_rule() {
                Rule::global_dot => global = true,
                _ => parts.push(ident(&i)),
            }
        }
        Name {
            global,
            parts,
            span,
        }
    }

    fn class_definition(&mut self, p: Pair<Rule>) -> Result<ClassDef> {
        self.enter_block(&p)?;
        let span = span_of(&p);
        let mut partial = false;
        let mut encapsulated = false;
        let mut kind = ClassKind::Model;
        let mut result = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::K_PARTIAL => partial = true,
                Rule::K_ENCAPSULATED => encapsulated = true,
                Rule::class_kind => kind = class_kind(&c),
                Rule::long_class => result = Some(self.long_class(c)?),
                Rule::short_class => result = Some(self.short_class(c)?),
                Rule::enumeration_class => result = Some(self.enumeration_class(c)?),
                _ => {}
            }
        }
        self.leave_block();
        let (name, description, body) = result
            .ok_or_else(|| ParseError::new("E0101", "class definition without a body", span))?;
        Ok(ClassDef {
            kind,
            partial,
            encapsulated,
            name,
            description,
            body,
            constraint: None,
            replaceable: false,
            span,
        })
    }

    fn long_class(&mut self, p: Pair<Rule>) -> Result<(Ident, Option<StringLit>, ClassBody)> {
        let span = span_of(&p);
        let mut it = p.into_inner();
        let mut name = None;
        let mut description = None;
        let mut elements = Vec::new();
        let mut equations = Vec::new();
        let mut algorithms = Vec::new();
        let mut annotation = None;
        let mut end_name = None;
        for c in it.by_ref() {
            match c.as_rule() {
                Rule::IDENT if name.is_none() => name = Some(ident(&c)),
                Rule::IDENT => end_name = Some(ident(&c)),
                Rule::string_comment => description = self.string_comment(c)?,
                Rule::composition => {
                    let mut visibility = Visibility::Public;
                    for item in c.into_inner() {
                        match item.as_rule() {
                            Rule::visibility => {
                                visibility = match item.into_inner().next().map(|k| k.as_rule()) {
                                    Some(Rule::K_PROTECTED) => Visibility::Protected,
                                    _ => Visibility::Public,
                                }
                            }
                            Rule::equation_section => equations.push(self.equation_section(item)?),
                            Rule::algorithm_section => {
                                algorithms.push(self.algorithm_section(item)?)
                            }
                            Rule::annotation_item => {
                                if let Some(a) = item.into_inner().next() {
                                    annotation = Some(self.annotation(a)?);
                                }
                            }
                            Rule::element => self.element(item, visibility, &mut elements)?,
                            _ => {}
                        }
                    }
                }
                _ => {}
            }
        }
        match (name, end_name) {
            (Some(name), Some(end_name)) => Ok((
                name,
                description,
                ClassBody::Parts {
                    elements,
                    equations,
                    algorithms,
                    annotation,
                    end_name,
                },
            )),
            _ => Err(ParseError::new("E0101", "class without a name", span)),
        }
    }

    fn enumeration_class(
        &mut self,
        p: Pair<Rule>,
    ) -> Result<(Ident, Option<StringLit>, ClassBody)> {
        let span = span_of(&p);
        let mut name = None;
        let mut literals = vec![];
        let mut description = None;
        let mut annotation = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::IDENT => name = Some(ident(&c)),
                Rule::enumeration_literal => {
                    let mut lit = None;
                    let mut descr = None;
                    for d in c.into_inner() {
                        match d.as_rule() {
                            Rule::IDENT => lit = Some(ident(&d)),
                            Rule::comment => descr = self.comment(d)?.0,
                            _ => {}
                        }
                    }
                    if let Some(l) = lit {
                        literals.push((l, descr));
                    }
                }
                Rule::comment => (description, annotation) = self.comment(c)?,
                _ => {}
            }
        }
        match name {
            Some(name) => Ok((
                name,
                description,
                ClassBody::Enumeration {
                    literals,
                    annotation,
                },
            )),
            None => Err(ParseError::new("E0101", "enumeration without a name", span)),
        }
    }

    fn short_class(&mut self, p: Pair<Rule>) -> Result<(Ident, Option<StringLit>, ClassBody)> {
        let span = span_of(&p);
        let mut name = None;
        let mut prefixes = Prefixes::default();
        let mut base = None;
        let mut subscripts = Vec::new();
        let mut modification = None;
        let mut description = None;
        let mut annotation = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::IDENT => name = Some(ident(&c)),
                Rule::type_prefix => type_prefix(c, &mut prefixes),
                Rule::name => base = Some(self.name(c)),
                Rule::array_subscripts => subscripts = self.subscripts(c)?.0,
                Rule::class_modification => {
                    let mspan = span_of(&c);
                    let args = self.class_modification(c)?;
                    modification = Some(Modification {
                        args,
                        binding: None,
                        span: mspan,
                    });
                }
                Rule::comment => (description, annotation) = self.comment(c)?,
                _ => {}
            }
        }
        match (name, base) {
            (Some(name), Some(base)) => Ok((
                name,
                description,
                ClassBody::Short {
                    prefixes,
                    base,
                    subscripts,
                    modification,
                    annotation,
                },
            )),
            _ => Err(ParseError::new(
                "E0101",
                "incomplete short class definition",
                span,
            )),
        }
    }

    fn element(
        &mut self,
        p: Pair<Rule>,
        visibility: Visibility,
        out: &mut Vec<Element>,
    ) -> Result<()> {
        let span = span_of(&p);
        let mut final_ = false;
        let (mut redeclare, mut replaceable) = (false, false);
        let (mut inner, mut outer) = (false, false);
        let first = out.len();
        for c in p.into_inner() {
            let kind = match c.as_rule() {
                Rule::constraining_clause => {
                    let (mut n, mut modification) = (None, None);
                    for x in c.into_inner() {
                        match x.as_rule() {
                            Rule::name => n = Some(self.name(x)),
                            Rule::class_modification
                                if out[first..]
                                    .iter()
                                    .any(|e| matches!(e.kind, ElementKind::Class(_))) =>
                            {
                                return Err(ParseError::new(
                                    "E0105",
                                    "modifiers of the `constrainedby` clause of a local class are not supported; modify the components of the class instead",
                                    span_of(&x),
                                ));
                            }
                            Rule::class_modification => {
                                let span = span_of(&x);
                                modification = Some(Modification {
                                    args: self.class_modification(x)?,
                                    binding: None,
                                    span,
                                });
                            }
                            _ => {}
                        }
                    }
                    let Some(n) = n else {
                        continue;
                    };
                    for e in &mut out[first..] {
                        match &mut e.kind {
                            ElementKind::Class(d) => d.constraint = Some(n.clone()),
                            ElementKind::Component(comp) => {
                                comp.constraint = Some(n.clone());
                                comp.constraint_modification = modification.clone();
                            }
                            _ => {}
                        }
                    }
                    continue;
                }
                Rule::K_INNER => {
                    inner = true;
                    continue;
                }
                Rule::K_OUTER => {
                    outer = true;
                    continue;
                }
                Rule::K_FINAL => {
                    final_ = true;
                    continue;
                }
                Rule::K_REDECLARE => {
                    redeclare = true;
                    continue;
                }
                Rule::K_REPLACEABLE => {
                    replaceable = true;
                    continue;
                }
                Rule::import_clause => ElementKind::Import(self.import(c)),
                Rule::extends_clause => ElementKind::Extends(self.extends(c)?),
                Rule::class_definition if redeclare => {
                    return Err(ParseError::new(
                        "E0105",
                        "a `redeclare` of a class in a class body is not supported; redeclare it in the `extends` clause: `extends Base(redeclare model Name = Other)`",
                        span_of(&c),
                    ))
                }
                Rule::class_definition if inner || outer => {
                    return Err(ParseError::new(
                        "E0105",
                        "`inner`/`outer` classes are not supported; declare an `inner` component and `outer` components of its class",
                        span_of(&c),
                    ))
                }
                Rule::class_definition => {
                    let mut def = self.class_definition(c)?;
                    def.replaceable = replaceable;
                    ElementKind::Class(Box::new(def))
                }
                Rule::component_clause => {
                    let first = out.len();
                    self.component_clause(c, final_, visibility, out)?;
                    for e in &mut out[first..] {
                        if let ElementKind::Component(comp) = &mut e.kind {
                            comp.prefixes.redeclare = redeclare;
                            comp.prefixes.replaceable = replaceable;
                            comp.prefixes.inner = inner;
                            comp.prefixes.outer = outer;
                        }
                    }
                    continue;
                }
                _ => continue,
            };
            out.push(Element {
                visibility,
                kind,
                span,
            });
        }
        Ok(())
    }

    fn import(&self, p: Pair<Rule>) -> Import {
        let mut result = Import::Qualified(Name {
            global: false,
            parts: vec![],
            span: span_of(&p),
        });
        for c in p.into_inner() {
            let rule = c.as_rule();
            let mut inner = c.into_inner();
            match rule {
                Rule::import_renamed => {
                    if let (Some(alias), Some(target)) = (inner.next(), inner.next()) {
                        result = Import::Renamed(ident(&alias), self.name(target));
                    }
                }
                Rule::import_unqualified => {
                    if let Some(n) = inner.next() {
                        result = Import::Unqualified(self.name(n));
                    }
                }
                Rule::import_qualified => {
                    if let Some(n) = inner.next() {
                        result = Import::Qualified(self.name(n));
                    }
                }
                _ => {}
            }
        }
        result
    }

    fn extends(&mut self, p: Pair<Rule>) -> Result<Extends> {
        let span = span_of(&p);
        let mut base = None;
        let mut modification = None;
        let mut annotation = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::name => base = Some(self.name(c)),
                Rule::class_modification => {
                    let mspan = span_of(&c);
                    let args = self.class_modification(c)?;
                    modification = Some(Modification {
                        args,
                        binding: None,
                        span: mspan,
                    });
                }
                Rule::annotation => annotation = Some(self.annotation(c)?),
                _ => {}
            }
        }
        let base =
            base.ok_or_else(|| ParseError::new("E0101", "`extends` without a base class", span))?;
        Ok(Extends {
            base,
            modification,
            annotation,
        })
    }

    fn component_clause(
        &mut self,
        p: Pair<Rule>,
        final_: bool,
        visibility: Visibility,
        out: &mut Vec<Element>,
    ) -> Result<()> {
        let start = p.as_span().start();
        let mut prefixes = Prefixes {
            final_,
            ..Prefixes::default()
        };
        let mut type_name = None;
        let mut type_subscripts = Vec::new();
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::type_prefix => type_prefix(c, &mut prefixes),
                Rule::name => type_name = Some(self.name(c)),
                Rule::array_subscripts => type_subscripts = self.subscripts(c)?.0,
                Rule::component_decl => {
                    let Some(type_name) = type_name.clone() else {
                        continue;
                    };
                    let span = Span::new(start, c.as_span().end());
                    let mut component = Component {
                        prefixes,
                        type_name,
                        type_subscripts: type_subscripts.clone(),
                        name: Ident {
                            name: String::new(),
                            span,
                        },
                        subscripts: vec![],
                        modification: None,
                        condition: None,
                        description: None,
                        annotation: None,
                        constraint: None,
                        constraint_modification: None,
                    };
                    for d in c.into_inner() {
                        match d.as_rule() {
                            Rule::IDENT => component.name = ident(&d),
                            Rule::array_subscripts => component.subscripts = self.subscripts(d)?.0,
                            Rule::modification => {
                                component.modification = Some(self.modification(d)?)
                            }
                            Rule::condition => {
                                if let Some(e) =
                                    d.into_inner().find(|x| x.as_rule() == Rule::expression)
                                {
                                    component.condition = Some(self.expr(e)?.0);
                                }
                            }
                            Rule::comment => {
                                (component.description, component.annotation) = self.comment(d)?
                            }
                            _ => {}
                        }
                    }
                    out.push(Element {
                        visibility,
                        kind: ElementKind::Component(Box::new(component)),
                        span,
                    });
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn modification(&mut self, p: Pair<Rule>) -> Result<Modification> {
        self.descend(p.as_span().start())?;
        let r = self.modification_inner(p);
        self.nesting -= 1;
        r
    }

    fn modification_inner(&mut self, p: Pair<Rule>) -> Result<Modification> {
        let span = span_of(&p);
        let mut args = Vec::new();
        let mut binding = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::class_modification => args = self.class_modification(c)?,
                Rule::expression => binding = Some(self.expr(c)?.0),
                _ => {}
            }
        }
        Ok(Modification {
            args,
            binding,
            span,
        })
    }

    fn class_modification(&mut self, p: Pair<Rule>) -> Result<Vec<ModArg>> {
        let mut args = Vec::new();
        for a in p.into_inner() {
            let span = span_of(&a);
            let mut arg = ModArg {
                each: false,
                final_: false,
                name: Name {
                    global: false,
                    parts: vec![],
                    span,
                },
                modification: None,
                redeclare: None,
                description: None,
                span,
            };
            for c in a.into_inner() {
                match c.as_rule() {
                    Rule::element_redeclaration => self.redeclaration(c, &mut arg)?,
                    Rule::K_EACH => arg.each = true,
                    Rule::K_FINAL => arg.final_ = true,
                    Rule::name => {
                        arg.name = self.name(c);
                        if arg.name.global {
                            return Err(ParseError::new(
                                "E0101",
                                "a modifier names an element of the class; remove the leading `.`",
                                arg.name.span,
                            ));
                        }
                    }
                    Rule::modification => arg.modification = Some(self.modification(c)?),
                    Rule::string_comment => arg.description = self.string_comment(c)?,
                    _ => {}
                }
            }
            args.push(arg);
        }
        Ok(args)
    }

    /// `redeclare WetClutch clutch(...)` or `redeclare model Gear = Planetary` into `arg`.
    fn redeclaration(&mut self, p: Pair<Rule>, arg: &mut ModArg) -> Result<()> {
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::K_EACH => arg.each = true,
                Rule::K_FINAL => arg.final_ = true,
                Rule::class_definition => {
                    let def = self.class_definition(c)?;
                    arg.name = Name {
                        global: false,
                        parts: vec![def.name.clone()],
                        span: def.name.span,
                    };
                    arg.redeclare = Some(Box::new(Redeclaration::Class(def)));
                }
                Rule::component_clause1 => {
                    let mut out = vec![];
                    self.component_clause(c, false, Visibility::Public, &mut out)?;
                    if let Some(ElementKind::Component(comp)) =
                        out.into_iter().next().map(|e| e.kind)
                    {
                        arg.name = Name {
                            global: false,
                            parts: vec![comp.name.clone()],
                            span: comp.name.span,
                        };
                        arg.redeclare = Some(Box::new(Redeclaration::Component(*comp)));
                    }
                }
                Rule::constraining_clause => {
                    return Err(ParseError::new(
                        "E0105",
                        "a `constrainedby` clause in a modifier's redeclaration is not supported; \
                         put the constraint on the replaceable declaration instead",
                        span_of(&c),
                    ));
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn comment(&mut self, p: Pair<Rule>) -> Result<(Option<StringLit>, Option<Annotation>)> {
        let mut description = None;
        let mut annotation = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::string_comment => description = self.string_comment(c)?,
                Rule::annotation => annotation = Some(self.annotation(c)?),
                _ => {}
            }
        }
        Ok((description, annotation))
    }

    fn string_comment(&self, p: Pair<Rule>) -> Result<Option<StringLit>> {
        let span = span_of(&p);
        let mut value: Option<String> = None;
        for s in p.into_inner() {
            let part = self.string(s)?;
            value.get_or_insert_with(String::new).push_str(&part);
        }
        Ok(value.map(|value| StringLit { value, span }))
    }

    fn annotation(&mut self, p: Pair<Rule>) -> Result<Annotation> {
        let span = span_of(&p);
        let m = p
            .into_inner()
            .find(|c| c.as_rule() == Rule::class_modification)
            .ok_or_else(|| ParseError::new("E0101", "annotation without arguments", span))?;
        let mspan = span_of(&m);
        let args = self.class_modification(m)?;
        Ok(Annotation {
            modification: Modification {
                args,
                binding: None,
                span: mspan,
            },
            span,
        })
    }

    /// Decodes a string literal pair (quotes included).
    fn string(&self, p: Pair<Rule>) -> Result<String> {
        decode_string(self.text, p.as_span().start(), p.as_span().end())
    }

    // -------------------------------------------------------------------------- equations

    /// The `initial` keyword and the items (of rule `item`) of an equation or algorithm section.
    fn section_items<T>(
        &mut self,
        p: Pair<Rule>,
        item: Rule,
        parse: fn(&mut Self, Pair<Rule>) -> Result<T>,
    ) -> Result<(bool, Vec<T>)> {
        let mut initial = false;
        let mut items = Vec::new();
        for c in p.into_inner() {
            if c.as_rule() == Rule::K_INITIAL {
                initial = true;
            } else if c.as_rule() == item {
                items.push(parse(self, c)?);
            }
        }
        Ok((initial, items))
    }

    fn equation_section(&mut self, p: Pair<Rule>) -> Result<EquationSection> {
        let span = span_of(&p);
        let (initial, equations) = self.section_items(p, Rule::equation, Self::equation)?;
        Ok(EquationSection {
            initial,
            equations,
            span,
        })
    }

    fn equation_list(&mut self, p: Pair<Rule>) -> Result<Vec<Equation>> {
        p.into_inner().map(|e| self.equation(e)).collect()
    }

    fn equation(&mut self, p: Pair<Rule>) -> Result<Equation> {
        let span = span_of(&p);
        let mut kind = None;
        let mut description = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::comment => description = self.comment(c)?.0,
                Rule::simple_equation => kind = Some(self.simple_equation(c)?),
                Rule::tuple_equation => {
                    let mut it = c.into_inner();
                    if let (Some(l), Some(r)) = (it.next(), it.next()) {
                        kind = Some(EquationKind::Tuple {
                            targets: self.output_list(l)?,
                            rhs: self.expr(r)?.0,
                        });
                    }
                }
                Rule::connect_clause => {
                    let mut refs = c
                        .into_inner()
                        .filter(|x| x.as_rule() == Rule::component_ref);
                    if let (Some(a), Some(b)) = (refs.next(), refs.next()) {
                        kind = Some(EquationKind::Connect {
                            a: self.component_ref(a)?.0,
                            b: self.component_ref(b)?.0,
                        });
                    }
                }
                Rule::if_equation | Rule::when_equation => {
                    self.enter_block(&c)?;
                    let is_if = c.as_rule() == Rule::if_equation;
                    let mut branches = Vec::new();
                    let mut else_branch = Vec::new();
                    let mut cond = None;
                    let mut in_else = false;
                    for x in c.into_inner() {
                        match x.as_rule() {
                            Rule::expression => cond = Some(self.expr(x)?.0),
                            Rule::K_ELSE => in_else = true,
                            Rule::equation_list if in_else => {
                                else_branch = self.equation_list(x)?
                            }
                            Rule::equation_list => {
                                let body = self.equation_list(x)?;
                                if let Some(cond) = cond.take() {
                                    branches.push((cond, body));
                                }
                            }
                            _ => {}
                        }
                    }
                    self.leave_block();
                    kind = Some(if is_if {
                        EquationKind::If {
                            branches,
                            else_branch,
                        }
                    } else {
                        EquationKind::When { branches }
                    });
                }
                Rule::for_equation => {
                    let (iterators, body) =
                        self.for_loop(c, Rule::equation_list, Self::equation_list)?;
                    kind = Some(EquationKind::For { iterators, body });
                }
                _ => {}
            }
        }
        let kind = kind.ok_or_else(|| ParseError::new("E0101", "empty equation", span))?;
        Ok(Equation {
            kind,
            description,
            span,
        })
    }

    /// `(a, , b)`: one entry per output, `None` for an empty place.
    fn output_list(&mut self, p: Pair<Rule>) -> Result<Vec<Option<ComponentRef>>> {
        let mut out = Vec::new();
        for item in p.into_inner() {
            match item.into_inner().next() {
                Some(r) => out.push(Some(self.component_ref(r)?.0)),
                None => out.push(None),
            }
        }
        Ok(out)
    }

    // -------------------------------------------------------------------------- algorithms

    fn algorithm_section(&mut self, p: Pair<Rule>) -> Result<AlgorithmSection> {
        let span = span_of(&p);
        let (initial, statements) = self.section_items(p, Rule::statement, Self::statement)?;
        Ok(AlgorithmSection {
            initial,
            statements,
            span,
        })
    }

    fn statement_list(&mut self, p: Pair<Rule>) -> Result<Vec<Statement>> {
        p.into_inner().map(|s| self.statement(s)).collect()
    }

    /// Conditions with their statement lists, and the `else` list, of an `if` or `when`.
    fn statement_branches(&mut self, p: Pair<Rule>) -> Result<(StatementBranches, Vec<Statement>)> {
        let mut branches = Vec::new();
        let mut else_branch = Vec::new();
        let mut cond = None;
        let mut in_else = false;
        for x in p.into_inner() {
            match x.as_rule() {
                Rule::expression => cond = Some(self.expr(x)?.0),
                Rule::K_ELSE => in_else = true,
                Rule::statement_list if in_else => else_branch = self.statement_list(x)?,
                Rule::statement_list => {
                    let body = self.statement_list(x)?;
                    if let Some(cond) = cond.take() {
                        branches.push((cond, body));
                    }
                }
                _ => {}
            }
        }
        Ok((branches, else_branch))
    }

    fn statement(&mut self, p: Pair<Rule>) -> Result<Statement> {
        let span = span_of(&p);
        let mut kind = None;
        let mut description = None;
        for c in p.into_inner() {
            match c.as_rule() {
                Rule::comment => description = self.comment(c)?.0,
                Rule::K_RETURN => kind = Some(StatementKind::Return),
                Rule::K_BREAK => kind = Some(StatementKind::Break),
                Rule::assign_statement => {
                    let mut it = c.into_inner();
                    let (Some(target), Some(rest)) = (it.next(), it.next()) else {
                        continue;
                    };
                    kind = Some(match (target.as_rule(), rest.as_rule()) {
                        (Rule::output_list, _) => StatementKind::TupleAssign {
                            targets: self.output_list(target)?,
                            value: self.expr(rest)?.0,
                        },
                        (_, Rule::call_args) => {
                            let name = self.component_ref(target)?.0;
                            let (args, _, iterators) = self.call_args(rest)?;
                            if iterators.is_some() {
                                return Err(ParseError::new(
                                    "E0105",
                                    "a reduction is not a statement",
                                    span,
                                ));
                            }
                            StatementKind::Call { name, args }
                        }
                        _ => StatementKind::Assign {
                            target: self.component_ref(target)?.0,
                            value: self.expr(rest)?.0,
                        },
                    });
                }
                Rule::if_statement => {
                    self.enter_block(&c)?;
                    let (branches, else_branch) = self.statement_branches(c)?;
                    self.leave_block();
                    kind = Some(StatementKind::If {
                        branches,
                        else_branch,
                    });
                }
                Rule::when_statement => {
                    self.enter_block(&c)?;
                    let (branches, _) = self.statement_branches(c)?;
                    self.leave_block();
                    kind = Some(StatementKind::When { branches });
                }
                Rule::while_statement => {
                    self.enter_block(&c)?;
                    let mut condition = None;
                    let mut body = Vec::new();
                    for x in c.into_inner() {
                        match x.as_rule() {
                            Rule::expression => condition = Some(self.expr(x)?.0),
                            Rule::statement_list => body = self.statement_list(x)?,
                            _ => {}
                        }
                    }
                    self.leave_block();
                    if let Some(condition) = condition {
                        kind = Some(StatementKind::While { condition, body });
                    }
                }
                Rule::for_statement => {
                    let (iterators, body) =
                        self.for_loop(c, Rule::statement_list, Self::statement_list)?;
                    kind = Some(StatementKind::For { iterators, body });
                }
                _ => {}
            }
        }
        let kind = kind.ok_or_else(|| ParseError::new("E0101", "empty statement", span))?;
        Ok(Statement {
            kind,
            description,
            span,
        })
    }

    /// The iterators and the body (of rule `list`) of a `for` equation or statement.
    fn for_loop<T>(
        &mut self,
        c: Pair<Rule>,
        list: Rule,
        parse: fn(&mut Self, Pair<Rule>) -> Result<Vec<T>>,
    ) -> Result<(Vec<ForIterator>, Vec<T>)> {
        self.enter_block(&c)?;
        let mut iterators = Vec::new();
        let mut body = Vec::new();
        for x in c.into_inner() {
            match x.as_rule() {
                Rule::for_index => iterators.push(self.for_index(x)?),
                r if r == list => body = parse(self, x)?,
                _ => {}
            }
        }
        self.leave_block();
        Ok((iterators, body))
    }

    fn for_index(&mut self, x: Pair<Rule>) -> Result<ForIterator> {
        let span = span_of(&x);
        let mut parts = x.into_inner().filter(|y| y.as_rule() != Rule::K_IN);
        match (parts.next(), parts.next()) {
            (Some(n), Some(r)) => Ok(ForIterator {
                name: ident(&n),
                range: self.expr(r)?.0,
            }),
            _ => Err(ParseError::new("E0101", "malformed iterator", span)),
        }
    }

    fn simple_equation(&mut self, p: Pair<Rule>) -> Result<EquationKind> {
        let end = p.as_span().end();
        let mut sides = p.into_inner();
        let lhs = match sides.next() {
            Some(l) => self.expr(l)?.0,
            None => return Err(self.error_at("E0101", "expected an equation".into(), end)),
        };
        match sides.next() {
            Some(r) => Ok(EquationKind::Simple {
                lhs,
                rhs: self.expr(r)?.0,
            }),
            None => match lhs.kind {
                ExprKind::Call { func, args } => Ok(EquationKind::Call { name: func, args }),
                _ => {
                    let pos = skip_trivia(self.text, end);
                    let (kind, tok_end) = token_at(self.text, pos);
                    let found = match kind {
                        Token::Eof => "end of file".to_string(),
                        _ => format!("`{}`", &self.text[pos..tok_end]),
                    };
                    Err(ParseError {
                        code: "E0101",
                        message: format!("expected `=` in equation, found {found}"),
                        span: Span::new(pos, tok_end),
                        expected: vec!["`=`".into()],
                    })
                }
            },
        }
    }

    // -------------------------------------------------------------------------- expressions

    fn depth_check(&self, depth: u32, p: &Pair<Rule>) -> Result<()> {
        check_depth(depth, p.as_span().start())
    }

    /// Converts any expression-level pair (see [`Builder::expr_inner`]).
    /// Pass-through levels (`expression`, a lone operand,
    /// parentheses, ...) are descended in a loop, so nested parentheses cost no recursion;
    /// each real construct is handled by its own small function.
    fn expr(&mut self, p: Pair<Rule>) -> Result<Deep> {
        self.descend(p.as_span().start())?;
        let r = self.expr_inner(p);
        self.nesting -= 1;
        r
    }

    fn expr_inner(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let mut p = p;
        let mut outer_paren: Option<Span> = None;
        let result = loop {
            let rule = p.as_rule();
            let pass_through = matches!(
                rule,
                Rule::expression
                    | Rule::simple_expression
                    | Rule::operation
                    | Rule::operand
                    | Rule::primary
                    | Rule::subscript
                    | Rule::paren
            );
            if pass_through {
                if let Some(only) = only_child(&p) {
                    if rule == Rule::paren && outer_paren.is_none() {
                        outer_paren = Some(span_of(&p));
                    }
                    p = only;
                    continue;
                }
            }
            break match rule {
                Rule::if_expression => self.if_expression(p),
                Rule::simple_expression => self.range(p),
                Rule::operation => self.operation(p),
                Rule::operand => self.single_operand(p),
                Rule::number => number_literal(p.as_str(), span_of(&p)).map(|kind| {
                    (
                        Expr {
                            kind,
                            span: span_of(&p),
                        },
                        1,
                    )
                }),
                Rule::string => {
                    let span = span_of(&p);
                    self.string(p).map(|s| {
                        (
                            Expr {
                                kind: ExprKind::String(s),
                                span,
                            },
                            1,
                        )
                    })
                }
                Rule::K_TRUE => Ok((
                    Expr {
                        kind: ExprKind::Bool(true),
                        span: span_of(&p),
                    },
                    1,
                )),
                Rule::K_FALSE => Ok((
                    Expr {
                        kind: ExprKind::Bool(false),
                        span: span_of(&p),
                    },
                    1,
                )),
                Rule::K_END => Ok((
                    Expr {
                        kind: ExprKind::End,
                        span: span_of(&p),
                    },
                    1,
                )),
                Rule::der_call | Rule::initial_call => self.builtin_call(p),
                Rule::component_primary => self.component_primary(p),
                Rule::array => self.array(p),
                Rule::matrix => self.matrix(p),
                _ => Err(ParseError::new(
                    "E0101",
                    format!("unexpected {rule:?} in expression"),
                    span_of(&p),
                )),
            };
        };
        let (mut e, d) = result?;
        if let Some(span) = outer_paren {
            e.span = span;
        }
        Ok((e, d))
    }

    /// `a:b` or `a:step:b`.
    fn range(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let span = span_of(&p);
        let mut parts = Vec::new();
        for c in p.into_inner() {
            parts.push(self.expr(c)?);
        }
        let depth = parts.iter().map(|x| x.1).max().unwrap_or(0) + 1;
        let mut parts = parts.into_iter().map(|x| Box::new(x.0));
        let (Some(start), Some(second)) = (parts.next(), parts.next()) else {
            return Err(ParseError::new("E0101", "malformed range", span));
        };
        let kind = match parts.next() {
            Some(stop) => ExprKind::Range {
                start,
                step: Some(second),
                stop,
            },
            None => ExprKind::Range {
                start,
                step: None,
                stop: second,
            },
        };
        Ok((Expr { kind, span }, depth))
    }

    /// An operand with a prefix or a power, outside any binary operation.
    fn single_operand(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let malformed = span_of(&p);
        let mut folder = Folder::default();
        self.operand(p, &mut folder)?;
        folder.finish(malformed)
    }

    /// `der(...)` and `initial()`.
    fn builtin_call(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let span = span_of(&p);
        let mut func = None;
        let mut args = (Vec::new(), 0, None);
        for c in p.clone().into_inner() {
            match c.as_rule() {
                Rule::K_DER | Rule::K_INITIAL => {
                    func = Some(ComponentRef {
                        parts: vec![RefPart {
                            ident: ident(&c),
                            subscripts: vec![],
                        }],
                        span: span_of(&c),
                    });
                }
                Rule::call_args => args = self.call_args(c)?,
                _ => {}
            }
        }
        let func = func.ok_or_else(|| ParseError::new("E0101", "malformed call", span))?;
        self.depth_check(args.1 + 1, &p)?;
        Ok((
            Expr {
                kind: call_kind(func, args.0, args.2),
                span,
            },
            args.1 + 1,
        ))
    }

    /// A component reference, or a call when arguments follow.
    fn component_primary(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let span = span_of(&p);
        let mut cref = None;
        let mut args = None;
        for c in p.clone().into_inner() {
            match c.as_rule() {
                Rule::component_ref => cref = Some(self.component_ref(c)?),
                Rule::call_args => args = Some(self.call_args(c)?),
                _ => {}
            }
        }
        let (cref, dr) =
            cref.ok_or_else(|| ParseError::new("E0101", "malformed reference", span))?;
        match args {
            Some((args, da, iterators)) => {
                let d = dr.max(da) + 1;
                self.depth_check(d, &p)?;
                Ok((
                    Expr {
                        kind: call_kind(cref, args, iterators),
                        span,
                    },
                    d,
                ))
            }
            None => Ok((
                Expr {
                    kind: ExprKind::Ref(cref),
                    span,
                },
                dr + 1,
            )),
        }
    }

    /// `{a, b, c}`, or `{e for i in r}`.
    fn array(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let span = span_of(&p);
        let mut iterators = None;
        let items = p.clone().into_inner().filter(|c| {
            if c.as_rule() == Rule::comprehension {
                iterators = Some(c.clone());
                false
            } else {
                true
            }
        });
        let items: Vec<_> = items.collect();
        let (mut items, d) = self.expr_list(items.into_iter())?;
        self.depth_check(d + 1, &p)?;
        let kind = match (iterators, items.pop()) {
            (Some(c), Some(body)) => ExprKind::Reduction {
                func: None,
                body: Box::new(body),
                iterators: self.comprehension(c)?,
            },
            (_, last) => {
                items.extend(last);
                ExprKind::Array(items)
            }
        };
        Ok((Expr { kind, span }, d + 1))
    }

    /// `[a, b; c, d]`.
    fn matrix(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let span = span_of(&p);
        let mut rows = Vec::new();
        let mut depth = 0;
        for row in p.clone().into_inner() {
            let (items, d) = self.expr_list(row.into_inner())?;
            depth = depth.max(d);
            rows.push(items);
        }
        self.depth_check(depth + 1, &p)?;
        Ok((
            Expr {
                kind: ExprKind::Matrix(rows),
                span,
            },
            depth + 1,
        ))
    }

    fn expr_list<'i>(
        &mut self,
        pairs: impl Iterator<Item = Pair<'i, Rule>>,
    ) -> Result<(Vec<Expr>, u32)> {
        let mut items = Vec::new();
        let mut depth = 0;
        for c in pairs {
            let (e, d) = self.expr(c)?;
            depth = depth.max(d);
            items.push(e);
        }
        Ok((items, depth))
    }

    fn if_expression(&mut self, p: Pair<Rule>) -> Result<Deep> {
        self.enter_block(&p)?;
        let span = span_of(&p);
        let mut exprs = Vec::new();
        let mut depth = 0;
        for c in p.clone().into_inner() {
            if c.as_rule() == Rule::expression {
                let (e, d) = self.expr(c)?;
                depth = depth.max(d);
                exprs.push(e);
            }
        }
        self.leave_block();
        self.depth_check(depth + 1, &p)?;
        let Some(else_value) = exprs.pop() else {
            return Err(ParseError::new(
                "E0101",
                "`if` expression without `else`",
                span,
            ));
        };
        let mut branches = Vec::with_capacity(exprs.len() / 2);
        let mut it = exprs.into_iter();
        while let (Some(c), Some(v)) = (it.next(), it.next()) {
            branches.push((c, v));
        }
        let kind = ExprKind::If {
            branches,
            else_value: Box::new(else_value),
        };
        Ok((Expr { kind, span }, depth + 1))
    }

    /// Arranges the flat `operand (op operand)*` sequence of an `operation` by precedence
    /// (see [`Folder`]).
    fn operation(&mut self, p: Pair<Rule>) -> Result<Deep> {
        let malformed = span_of(&p);
        let mut folder = Folder::default();
        for c in p.into_inner() {
            let rule = c.as_rule();
            if rule == Rule::operand {
                self.operand(c, &mut folder)?;
                continue;
            }
            let op = binary_op(rule, c.as_str());
            folder.binary(op, c.as_str(), span_of(&c), malformed)?;
        }
        folder.finish(malformed)
    }

    /// Feeds one operand (with its prefix operators and power) of an `operation` to `folder`.
    fn operand(&mut self, c: Pair<Rule>, folder: &mut Folder) -> Result<()> {
        let operand_span = span_of(&c);
        let mut primaries = Vec::new();
        let mut elementwise = false;
        for x in c.into_inner() {
            match x.as_rule() {
                Rule::K_NOT => folder.not(span_of(&x))?,
                Rule::add_op => folder.sign(x.as_str(), span_of(&x))?,
                Rule::primary => primaries.push(x),
                Rule::pow_op => elementwise = x.as_str() == ".^",
                _ => {}
            }
        }
        let mut it = primaries.into_iter();
        let Some(base) = it.next() else {
            return Err(ParseError::new("E0101", "missing operand", operand_span));
        };
        let base = self.expr(base)?;
        let exponent = match it.next() {
            Some(e) => Some((self.expr(e)?, elementwise)),
            None => None,
        };
        folder.operand(base, exponent)
    }

    /// The arguments, their depth, and the iterators when the only argument is followed by
    /// `for` (a reduction).
    fn call_args(
        &mut self,
        p: Pair<Rule>,
    ) -> Result<(Vec<FunctionArg>, u32, Option<Vec<ForIterator>>)> {
        let mut args = Vec::new();
        let mut depth = 0;
        let mut iterators = None;
        for a in p.into_inner() {
            if a.as_rule() == Rule::comprehension {
                iterators = Some(self.comprehension(a)?);
                continue;
            }
            for c in a.into_inner() {
                match c.as_rule() {
                    Rule::named_arg => {
                        let mut it = c.into_inner();
                        if let (Some(n), Some(v)) = (it.next(), it.next()) {
                            let (value, d) = self.expr(v)?;
                            depth = depth.max(d);
                            args.push(FunctionArg {
                                name: Some(ident(&n)),
                                value,
                            });
                        }
                    }
                    _ => {
                        let (value, d) = self.expr(c)?;
                        depth = depth.max(d);
                        args.push(FunctionArg { name: None, value });
                    }
                }
            }
        }
        Ok((args, depth, iterators))
    }

    fn comprehension(&mut self, p: Pair<Rule>) -> Result<Vec<ForIterator>> {
        p.into_inner()
            .filter(|x| x.as_rule() == Rule::for_index)
            .map(|x| self.for_index(x))
            .collect()
    }

    fn component_ref(&mut self, p: Pair<Rule>) -> Result<(ComponentRef, u32)> {
        let span = span_of(&p);
        let mut parts = Vec::new();
        let mut depth = 0;
        for part in p.into_inner() {
            let mut it = part.into_inner();
            let Some(id) = it.next() else { continue };
            let subscripts = match it.next() {
                Some(s) => {
                    let (subs, d) = self.subscripts(s)?;
                    depth = depth.max(d);
                    subs
                }
                None => vec![],
            };
            parts.push(RefPart {
                ident: ident(&id),
                subscripts,
            });
        }
        Ok((ComponentRef { parts, span }, depth))
    }

    fn subscripts(&mut self, p: Pair<Rule>) -> Result<(Vec<Subscript>, u32)> {
        let mut subs = Vec::new();
        let mut depth = 0;
        for s in p.into_inner() {
            match s.clone().into_inner().next() {
                Some(c) if c.as_rule() == Rule::colon => subs.push(Subscript::Colon(span_of(&c))),
                _ => {
                    let (e, d) = self.expr(s)?;
                    depth = depth.max(d);
                    subs.push(Subscript::Expr(e));
                }
            }
        }
        Ok((subs, depth))
    }
}

fn class_kind(p: &Pair<Rule>) -> ClassKind {
    match p.clone().into_inner().next().map(|k| k.as_rule()) {
        Some(Rule::K_PACKAGE) => ClassKind::Package,
        Some(Rule::K_BLOCK) => ClassKind::Block,
        Some(Rule::K_CONNECTOR) => ClassKind::Connector,
        Some(Rule::K_RECORD) => ClassKind::Record,
        Some(Rule::K_TYPE) => ClassKind::Type,
        Some(Rule::K_FUNCTION) => ClassKind::Function,
        _ => ClassKind::Model,
    }
}

fn type_prefix(p: Pair<Rule>, prefixes: &mut Prefixes) {
    for k in p.into_inner() {
        match k.as_rule() {
            Rule::K_FLOW => prefixes.flow = true,
            Rule::K_DISCRETE => prefixes.variability = Some(Variability::Discrete),
            Rule::K_PARAMETER => prefixes.variability = Some(Variability::Parameter),
            Rule::K_CONSTANT => prefixes.variability = Some(Variability::Constant),
            Rule::K_INPUT => prefixes.causality = Some(Causality::Input),
            Rule::K_OUTPUT => prefixes.causality = Some(Causality::Output),
            _ => {}
        }
    }
}

/// An operator waiting on the shunting-yard stack.
#[derive(Clone, Copy)]
enum PendingOp {
    /// Binary operator with its precedence.
    Binary(BinaryOp, u8),
    /// Prefix operator with its precedence and the byte where it starts.
    Prefix(UnaryOp, u8, usize),
}

impl PendingOp {
    fn prec(&self) -> u8 {
        match self {
            PendingOp::Binary(_, p) | PendingOp::Prefix(_, p, _) => *p,
        }
    }
}

/// Precedence of `not` (binds looser than relations, tighter than `and`).
const NOT_PREC: u8 = 3;
/// Precedence of `+`, `-` (binary and unary).
const ADD_PREC: u8 = 5;

fn binary_prec(op: BinaryOp) -> u8 {
    match op {
        BinaryOp::Or => 1,
        BinaryOp::And => 2,
        BinaryOp::Lt | BinaryOp::Le | BinaryOp::Gt | BinaryOp::Ge | BinaryOp::Eq | BinaryOp::Ne => {
            4
        }
        BinaryOp::Add | BinaryOp::Sub => ADD_PREC,
        BinaryOp::Mul | BinaryOp::Div | BinaryOp::ElemMul | BinaryOp::ElemDiv => 6,
        BinaryOp::Pow | BinaryOp::ElemPow => 7,
    }
}

fn is_relation(op: BinaryOp) -> bool {
    binary_prec(op) == 4
}

fn binary_op(rule: Rule, op: &str) -> BinaryOp {
    match (rule, op) {
        (Rule::K_AND, _) => BinaryOp::And,
        (Rule::K_OR, _) => BinaryOp::Or,
        (_, "+" | ".+") => BinaryOp::Add,
        (_, "-" | ".-") => BinaryOp::Sub,
        (_, "*") => BinaryOp::Mul,
        (_, "/") => BinaryOp::Div,
        (_, ".*") => BinaryOp::ElemMul,
        (_, "./") => BinaryOp::ElemDiv,
        (_, "<") => BinaryOp::Lt,
        (_, "<=") => BinaryOp::Le,
        (_, ">") => BinaryOp::Gt,
        (_, ">=") => BinaryOp::Ge,
        (_, "==") => BinaryOp::Eq,
        _ => BinaryOp::Ne,
    }
}

// ------------------------------------------------------------------------------------------
// Pieces shared by the tree builder above and the fast parser (`crate::fast`), so that both
// apply the same literal, depth and operator rules.

/// An expression together with the depth of its tree.
pub(crate) type Deep = (Expr, u32);

/// The E0102 error for an expression tree deeper than [`MAX_EXPR_DEPTH`], at byte `at`.
fn too_deep(at: usize) -> ParseError {
    ParseError::new(
        "E0102",
        format!(
            "expression too deep (more than {MAX_EXPR_DEPTH} nested operations); split it using intermediate variables"
        ),
        Span::new(at, at + 1),
    )
}

/// Rejects an expression of depth `depth` starting at byte `at` if it exceeds the limit.
pub(crate) fn check_depth(depth: u32, at: usize) -> Result<()> {
    match depth > MAX_EXPR_DEPTH {
        true => Err(too_deep(at)),
        false => Ok(()),
    }
}

/// The value of a number literal `s` (already matched by the grammar) found at `span`.
pub(crate) fn number_literal(s: &str, span: Span) -> Result<ExprKind> {
    if s.bytes().all(|b| b.is_ascii_digit()) {
        return s.parse::<i64>().map(ExprKind::Integer).map_err(|_| {
            ParseError::new(
                "E0103",
                format!("integer literal `{s}` does not fit in 64 bits"),
                span,
            )
        });
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(ExprKind::Real(v)),
        _ => Err(ParseError::new(
            "E0103",
            format!("real literal `{s}` is out of range"),
            span,
        )),
    }
}

/// Decodes the string literal `text[start..end]` (quotes included, already matched by the
/// grammar), resolving escapes.
pub(crate) fn decode_string(text: &str, start: usize, end: usize) -> Result<String> {
    let raw = &text[start..end];
    let inner = raw.get(1..raw.len().saturating_sub(1)).unwrap_or("");
    let mut out = String::with_capacity(inner.len());
    let mut chars = inner.char_indices();
    while let Some((i, ch)) = chars.next() {
        if ch != '\\' {
            out.push(ch);
            continue;
        }
        let decoded = match chars.next() {
            Some((_, c @ ('"' | '\\' | '\'' | '?'))) => c,
            Some((_, 'n')) => '\n',
            Some((_, 't')) => '\t',
            Some((_, 'r')) => '\r',
            Some((_, 'a')) => '\u{07}',
            Some((_, 'b')) => '\u{08}',
            Some((_, 'f')) => '\u{0C}',
            Some((_, 'v')) => '\u{0B}',
            other => {
                let at = start + 1 + i;
                let len = 1 + other.map_or(0, |(_, c)| c.len_utf8());
                let seq = &text[at..at + len];
                return Err(ParseError::new(
                    "E0104",
                    format!("unknown escape sequence `{seq}` in string"),
                    Span::new(at, at + len),
                ));
            }
        };
        out.push(decoded);
    }
    Ok(out)
}

/// Arranges the flat `operand (op operand)*` sequence of an operation by precedence
/// (shunting-yard, no recursion per operand). Feed it, in source order, each operand's
/// prefixes ([`Folder::not`], [`Folder::sign`]) and value ([`Folder::operand`]) and the binary
/// operators between operands ([`Folder::binary`]); [`Folder::finish`] returns the tree. It
/// checks the Modelica rules that the flat grammar leaves open: comparisons do not chain,
/// `not` starts a logical factor and a unary sign starts an arithmetic expression.
#[derive(Default)]
pub(crate) struct Folder {
    /// Operand stack.
    out: Vec<Deep>,
    /// Operator stack.
    ops: Vec<PendingOp>,
    /// The binary operator before the current operand, if any.
    prev: Option<BinaryOp>,
}

impl Folder {
    /// A `not` prefix at `span`.
    pub(crate) fn not(&mut self, span: Span) -> Result<()> {
        if let Some(op) = self
            .prev
            .filter(|op| !matches!(op, BinaryOp::And | BinaryOp::Or))
        {
            return Err(ParseError::new(
                "E0101",
                format!("`not` after `{}` must be put in parentheses", op.text()),
                span,
            ));
        }
        self.ops.push(PendingOp::Prefix(
            UnaryOp::Not,
            NOT_PREC,
            span.start as usize,
        ));
        Ok(())
    }

    /// A sign prefix (`text` is `+`, `-`, `.+` or `.-`) at `span`.
    pub(crate) fn sign(&mut self, text: &str, span: Span) -> Result<()> {
        if let Some(op) = self.prev.filter(|op| binary_prec(*op) >= ADD_PREC) {
            return Err(ParseError::new(
                "E0101",
                format!(
                    "a sign after `{}` must be put in parentheses: write `a {} ({}b)`",
                    op.text(),
                    op.text(),
                    text
                ),
                span,
            ));
        }
        let op = if text.ends_with('-') {
            UnaryOp::Neg
        } else {
            UnaryOp::Plus
        };
        self.ops
            .push(PendingOp::Prefix(op, ADD_PREC, span.start as usize));
        Ok(())
    }

    /// The value of an operand: its primary and, for `a ^ b` (`a .^ b`: `true`), the exponent.
    pub(crate) fn operand(&mut self, base: Deep, exponent: Option<(Deep, bool)>) -> Result<()> {
        let (base, db) = base;
        match exponent {
            None => self.out.push((base, db)),
            Some(((exponent, de), elementwise)) => {
                let span = base.span.to(exponent.span);
                let d = db.max(de) + 1;
                check_depth(d, span.start as usize)?;
                let kind = ExprKind::Binary {
                    op: if elementwise {
                        BinaryOp::ElemPow
                    } else {
                        BinaryOp::Pow
                    },
                    lhs: Box::new(base),
                    rhs: Box::new(exponent),
                };
                self.out.push((Expr { kind, span }, d));
            }
        }
        Ok(())
    }

    /// A binary operator `op` written `text` at `span`; `malformed` locates the whole
    /// operation for internal errors.
    pub(crate) fn binary(
        &mut self,
        op: BinaryOp,
        text: &str,
        span: Span,
        malformed: Span,
    ) -> Result<()> {
        let prec = binary_prec(op);
        while let Some(top) = self.ops.last() {
            let top_prec = top.prec();
            if top_prec == prec && is_relation(op) {
                return Err(ParseError::new(
                    "E0101",
                    format!("comparisons cannot be chained: `{text}` follows another comparison; combine them with `and`"),
                    span,
                ));
            }
            if top_prec < prec {
                break;
            }
            let top = *top;
            self.ops.pop();
            self.apply(top, malformed)?;
        }
        self.ops.push(PendingOp::Binary(op, prec));
        self.prev = Some(op);
        Ok(())
    }

    /// Applies the remaining operators and returns the single resulting tree.
    pub(crate) fn finish(mut self, malformed: Span) -> Result<Deep> {
        while let Some(top) = self.ops.pop() {
            self.apply(top, malformed)?;
        }
        match (self.out.pop(), self.out.is_empty()) {
            (Some(e), true) => Ok(e),
            _ => Err(ParseError::new("E0101", "malformed expression", malformed)),
        }
    }

    /// Applies a pending operator to the operand stack.
    fn apply(&mut self, op: PendingOp, malformed: Span) -> Result<()> {
        let malformed = || ParseError::new("E0101", "malformed expression", malformed);
        let (kind, span, depth) = match op {
            PendingOp::Binary(op, _) => {
                let (rhs, dr) = self.out.pop().ok_or_else(malformed)?;
                let (lhs, dl) = self.out.pop().ok_or_else(malformed)?;
                let span = lhs.span.to(rhs.span);
                (
                    ExprKind::Binary {
                        op,
                        lhs: Box::new(lhs),
                        rhs: Box::new(rhs),
                    },
                    span,
                    dl.max(dr) + 1,
                )
            }
            PendingOp::Prefix(op, _, start) => {
                let (operand, d) = self.out.pop().ok_or_else(malformed)?;
                let span = Span::new(start, operand.span.end as usize);
                (
                    ExprKind::Unary {
                        op,
                        operand: Box::new(operand),
                    },
                    span,
                    d + 1,
                )
            }
        };
        check_depth(depth, span.start as usize)?;
        self.out.push((Expr { kind, span }, depth));
        Ok(())
    }
}
