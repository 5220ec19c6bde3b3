//! Hand-written parser for `.hmc` text that builds the same [`ast::File`](crate::ast::File)
//! as the pest grammar (`grammar.pest`) plus the tree builder of `parser.rs`, several times
//! faster.
//!
//! Contract: [`parse`] returns `Some(file)` only if the pest path would return `Ok(file)`
//! with the very same tree (spans included); otherwise it returns `None` and the caller runs
//! the pest path, which produces the error. Algorithm sections, `(a, b) = f(x)` equations,
//! reductions and comprehensions (`sum(e for i in r)`, `{e for i in r}`), `replaceable`,
//! `redeclare`, `constrainedby`, `inner` and `outer` are not mirrored here: a file that uses them is read by
//! the pest path. It never panics and its recursion is bounded by
//! [`MAX_NESTING`].
//!
//! How it stays identical: it is a scannerless recursive-descent mirror of the grammar. Each
//! rule is one function that tries the rule's alternatives in pest's order, backtracks the
//! same way (restoring the position when an alternative, optional or repetition item fails)
//! and calls [`Fast::skip`] exactly where pest inserts its implicit `WHITESPACE`/`COMMENT`
//! skipping: between the elements of a sequence and between the items of a repetition, but
//! not inside atomic rules. Spans are therefore the byte ranges pest's pairs would have,
//! including the trailing blanks pest leaves in rules that end in an absent optional. The AST
//! is built with the builder's conversions (pass-through of single-child rules, outermost
//! parentheses giving the span, shunting-yard [`Folder`], depth counting) and the shared
//! literal decoders. A check that the builder would reject (bad number or escape, chained
//! comparison, expression too deep, equation without `=`) does not change the parse: it
//! marks the tentative tree as bad, and the mark is dropped with the tree when the
//! alternative that built it is backtracked. Inputs nested deeper than [`MAX_NESTING`] or met
//! with a thread low on stack are left to pest, whose stack checks decide E0102.

use crate::ast::*;
use crate::lexer::{ident_end, keyword_at, number_end, skip_trivia, string_end, word_end};
use crate::parser::{
    check_depth, decode_string, number_literal, stack_available, Deep, Folder, ParseError,
};
use crate::source::Span;

/// Deepest nesting of brackets, classes, `if`/`for`/`when` blocks and `if` expressions
/// (together) that the fast parser handles; deeper inputs go to the pest path so that its
/// stack checks decide whether they fit (pest needs about 160 KiB of stack for this depth in
/// a release build, 450 KiB unoptimised).
const MAX_NESTING: u32 = 24;

/// Stack the parser may use below the place of its last stack check before it checks again.
/// A check ([`stack_available`]) guarantees 64 KiB; one nesting level takes a few KiB (about
/// 8 KiB unoptimised), so at least 64 - 16 - 8 KiB remain at every point.
const STACK_STEP: usize = 16 << 10;

/// The address of a local variable: where the native stack currently is.
#[inline(always)]
fn stack_position() -> usize {
    let marker = 0u8;
    std::hint::black_box(&marker) as *const u8 as usize
}

/// Parses `text`, or returns `None` if the pest path must decide (see the module docs).
pub(crate) fn parse(text: &str) -> Option<File> {
    if !stack_available() {
        return None;
    }
    let mut p = Fast {
        text,
        b: text.as_bytes(),
        pos: 0,
        nesting: 0,
        stack_mark: stack_position(),
        bad: false,
        gave_up: false,
    };
    let file = p.file();
    match p.bad || p.gave_up {
        true => None,
        false => file,
    }
}

/// A grammar match: `None` when the rule fails at the current position.
type R<T> = Option<T>;

/// Parser state: the input and a cursor.
struct Fast<'t> {
    text: &'t str,
    b: &'t [u8],
    /// Current byte position.
    pos: usize,
    /// Current depth of nested constructs (see [`MAX_NESTING`]).
    nesting: u32,
    /// [`stack_position`] at the last stack check that passed.
    stack_mark: usize,
    /// The tentative tree contains a node the tree builder would reject.
    bad: bool,
    /// The input is beyond what the fast parser handles; the pest path decides.
    gave_up: bool,
}

/// What the tree builder derives from a `comment` rule.
type Comment = (Option<StringLit>, Option<Annotation>);

/// An `operand` of an operation before folding: prefixes, primary and exponent.
struct Operand<'t> {
    /// Span of `not`, if present.
    not: Option<Span>,
    /// Text and span of the sign, if present.
    sign: Option<(&'t str, Span)>,
    /// The primary.
    base: Deep,
    /// The exponent of `^` (or of `.^`, with `true`), if present.
    exponent: Option<(Deep, bool)>,
}

impl<'t> Fast<'t> {
    // ------------------------------------------------------------------ machinery

    /// pest's implicit skip between sequence elements. Most calls stand on a token already,
    /// which one comparison settles.
    #[inline(always)]
    fn skip(&mut self) {
        match self.b.get(self.pos) {
            Some(&c) if c > b' ' && c != b'/' && c != 0xEF => {}
            None => {}
            _ => self.pos = skip_trivia(self.b, self.pos),
        }
    }

    /// Runs `f`; if it fails, restores the position and the bad mark (PEG backtracking).
    #[inline]
    fn attempt<T>(&mut self, f: impl FnOnce(&mut Self) -> R<T>) -> R<T> {
        let (pos, bad) = (self.pos, self.bad);
        let r = f(self);
        if r.is_none() {
            self.pos = pos;
            self.bad = bad;
        }
        r
    }

    /// Runs `f` one nesting level deeper, giving up beyond [`MAX_NESTING`] or when the
    /// thread's stack runs low (checked whenever the stack has grown by [`STACK_STEP`] since
    /// the last check).
    #[inline]
    fn nested<T>(&mut self, f: impl FnOnce(&mut Self) -> R<T>) -> R<T> {
        if self.nesting >= MAX_NESTING {
            self.gave_up = true;
            return None;
        }
        let here = stack_position();
        if here.abs_diff(self.stack_mark) > STACK_STEP {
            if !stack_available() {
                self.gave_up = true;
                return None;
            }
            self.stack_mark = here;
        }
        self.nesting += 1;
        let r = f(self);
        self.nesting -= 1;
        r
    }

    /// Records the outcome of a builder check: the value, or a placeholder and the bad mark.
    fn checked<T>(&mut self, r: Result<T, ParseError>, placeholder: T) -> T {
        r.unwrap_or_else(|_| {
            self.bad = true;
            placeholder
        })
    }

    /// A literal byte.
    #[inline]
    fn lit(&mut self, c: u8) -> R<()> {
        match self.b.get(self.pos) == Some(&c) {
            true => {
                self.pos += 1;
                Some(())
            }
            false => None,
        }
    }

    /// Whether the next byte is `c` (without consuming it): a quick test before a rule that
    /// must start with `c`.
    #[inline]
    fn peek_is(&self, c: u8) -> R<()> {
        (self.b.get(self.pos) == Some(&c)).then_some(())
    }

    /// A literal byte string.
    #[inline]
    fn lit_str(&mut self, s: &[u8]) -> bool {
        let ok = self.b[self.pos..].starts_with(s);
        if ok {
            self.pos += s.len();
        }
        ok
    }

    /// The keyword rule `K_*` for `kw`.
    #[inline]
    fn kw(&mut self, kw: &[u8]) -> bool {
        let ok = keyword_at(self.b, self.pos, kw);
        if ok {
            self.pos += kw.len();
        }
        ok
    }

    /// The run of identifier characters at the cursor (empty if there is none).
    #[inline]
    fn word(&self) -> &'t [u8] {
        let b: &'t [u8] = self.b;
        &b[self.pos..word_end(b, self.pos)]
    }

    /// A vector holding `first`, with room for a few more if a `.` follows (dotted names
    /// and references rarely have more than four parts).
    #[inline]
    fn parts_vec<T>(&self, first: T) -> Vec<T> {
        let mut parts = match self.b.get(self.pos) {
            Some(b'.') => Vec::with_capacity(4),
            _ => Vec::with_capacity(1),
        };
        parts.push(first);
        parts
    }

    fn span_from(&self, start: usize) -> Span {
        Span::new(start, self.pos)
    }

    /// `IDENT`.
    fn ident(&mut self) -> R<Ident> {
        let start = self.pos;
        let end = ident_end(self.b, start)?;
        self.pos = end;
        Some(Ident {
            name: self.text[start..end].to_string(),
            span: Span::new(start, end),
        })
    }

    // ------------------------------------------------------------------ files and classes

    /// `file = SOI ~ within_clause? ~ (K_FINAL? ~ class_definition ~ ";")* ~ EOI`.
    fn file(&mut self) -> R<File> {
        self.skip();
        let within = self.attempt(Self::within_clause).flatten();
        self.skip();
        let mut classes = Vec::new();
        while let Some(c) = self.attempt(|p| {
            p.skip();
            p.kw(b"final");
            p.skip();
            let c = p.class_definition()?;
            p.skip();
            p.lit(b';')?;
            Some(c)
        }) {
            classes.push(c);
        }
        self.skip();
        if self.pos != self.b.len() {
            return None;
        }
        Some(File {
            within,
            classes,
            span: Span::new(0, self.b.len()),
        })
    }

    /// `within_clause = K_WITHIN ~ name? ~ ";"`.
    fn within_clause(&mut self) -> R<Option<Name>> {
        if !self.kw(b"within") {
            return None;
        }
        self.skip();
        let name = self.attempt(Self::name);
        self.skip();
        self.lit(b';')?;
        Some(name)
    }

    /// `class_definition = K_ENCAPSULATED? ~ K_PARTIAL? ~ class_kind ~ (enumeration_class |
    /// short_class | long_class)`.
    fn class_definition(&mut self) -> R<ClassDef> {
        // Only these words can start one (`K_ENCAPSULATED? ~ K_PARTIAL? ~ class_kind`).
        let starts = matches!(
            self.word(),
            b"encapsulated"
                | b"partial"
                | b"package"
                | b"model"
                | b"block"
                | b"connector"
                | b"record"
                | b"type"
                | b"function"
        );
        starts.then_some(())?;
        self.nested(|p| {
            let start = p.pos;
            let encapsulated = p.kw(b"encapsulated");
            p.skip();
            let partial = p.kw(b"partial");
            p.skip();
            let kind = p.class_kind()?;
            p.skip();
            let (name, description, body) = match p.attempt(Self::enumeration_class) {
                Some(enumeration) => enumeration,
                None => match p.attempt(Self::short_class) {
                    Some(short) => short,
                    None => p.long_class()?,
                },
            };
            Some(ClassDef {
                kind,
                partial,
                encapsulated,
                name,
                description,
                body,
                constraint: None,
                replaceable: false,
                span: p.span_from(start),
            })
        })
    }

    /// `class_kind`.
    fn class_kind(&mut self) -> R<ClassKind> {
        let word = self.word();
        let kind = match word {
            b"package" => ClassKind::Package,
            b"model" => ClassKind::Model,
            b"block" => ClassKind::Block,
            b"connector" => ClassKind::Connector,
            b"record" => ClassKind::Record,
            b"type" => ClassKind::Type,
            b"function" => ClassKind::Function,
            _ => return None,
        };
        self.pos += word.len();
        Some(kind)
    }

    /// `enumeration_class = IDENT ~ "=" ~ K_ENUMERATION ~ "(" ~ (enumeration_literal ~ ("," ~
    /// enumeration_literal)*)? ~ ")" ~ comment`.
    fn enumeration_class(&mut self) -> R<(Ident, Option<StringLit>, ClassBody)> {
        let name = self.ident()?;
        self.skip();
        self.lit(b'=')?;
        self.skip();
        self.kw(b"enumeration").then_some(())?;
        self.skip();
        self.lit(b'(')?;
        self.skip();
        let mut literals = Vec::new();
        if let Some(first) = self.attempt(Self::enumeration_literal) {
            literals.push(first);
            self.skip();
            while let Some(l) = self.attempt(|p| {
                p.skip();
                p.lit(b',')?;
                p.skip();
                p.enumeration_literal()
            }) {
                literals.push(l);
            }
        }
        self.skip();
        self.lit(b')')?;
        self.skip();
        let (description, annotation) = self.comment();
        let body = ClassBody::Enumeration {
            literals,
            annotation,
        };
        Some((name, description, body))
    }

    /// `enumeration_literal = IDENT ~ comment` (the annotation is dropped, as by the builder).
    fn enumeration_literal(&mut self) -> R<(Ident, Option<StringLit>)> {
        let name = self.ident()?;
        self.skip();
        let (description, _) = self.comment();
        Some((name, description))
    }

    /// `short_class = IDENT ~ "=" ~ type_prefix ~ name ~ array_subscripts? ~ class_modification? ~ comment`.
    fn short_class(&mut self) -> R<(Ident, Option<StringLit>, ClassBody)> {
        let name = self.ident()?;
        self.skip();
        self.lit(b'=')?;
        self.skip();
        let prefixes = self.type_prefix(false);
        self.skip();
        let base = self.name()?;
        self.skip();
        let subscripts = self.attempt(Self::array_subscripts).map(|s| s.0);
        self.skip();
        let modification = self.attempt(Self::bare_class_modification);
        self.skip();
        let (description, annotation) = self.comment();
        let body = ClassBody::Short {
            prefixes,
            base,
            subscripts: subscripts.unwrap_or_default(),
            modification,
            annotation,
        };
        Some((name, description, body))
    }

    /// `long_class = IDENT ~ string_comment ~ composition ~ K_END ~ IDENT`.
    fn long_class(&mut self) -> R<(Ident, Option<StringLit>, ClassBody)> {
        let name = self.ident()?;
        self.skip();
        let description = self.string_comment();
        self.skip();
        let mut body = Composition::default();
        self.composition(&mut body);
        self.skip();
        if !self.kw(b"end") {
            return None;
        }
        self.skip();
        let end_name = self.ident()?;
        let body = ClassBody::Parts {
            elements: body.elements,
            equations: body.equations,
            algorithms: Vec::new(),
            annotation: body.annotation,
            end_name,
        };
        Some((name, description, body))
    }

    /// `composition = class_items ~ (visibility ~ class_items | equation_section | annotation_item)*`.
    fn composition(&mut self, c: &mut Composition) {
        let mut visibility = Visibility::Public;
        self.class_items(visibility, c);
        self.skip();
        loop {
            let save = self.pos;
            self.skip();
            let v = match self.word() {
                b"public" => Some((Visibility::Public, 6)),
                b"protected" => Some((Visibility::Protected, 9)),
                _ => None,
            };
            if let Some((v, len)) = v {
                self.pos += len;
                visibility = v;
                self.skip();
                self.class_items(visibility, c);
                continue;
            }
            if let Some(s) = self.attempt(Self::equation_section) {
                c.equations.push(s);
                continue;
            }
            if let Some(a) = self.attempt(Self::annotation_item) {
                c.annotation = Some(a);
                continue;
            }
            self.pos = save;
            return;
        }
    }

    /// `class_items = _{ (annotation_item | element ~ ";")* }`.
    fn class_items(&mut self, visibility: Visibility, c: &mut Composition) {
        loop {
            let save = (self.pos, self.bad);
            self.skip();
            if let Some(a) = self.attempt(Self::annotation_item) {
                c.annotation = Some(a);
                continue;
            }
            let n = c.elements.len();
            let item = self.element(visibility, &mut c.elements).and_then(|()| {
                self.skip();
                self.lit(b';')
            });
            if item.is_none() {
                c.elements.truncate(n);
                (self.pos, self.bad) = save;
                return;
            }
        }
    }

    /// `annotation_item = annotation ~ ";"`.
    fn annotation_item(&mut self) -> R<Annotation> {
        let a = self.annotation()?;
        self.skip();
        self.lit(b';')?;
        Some(a)
    }

    /// `element = import_clause | extends_clause | K_FINAL? ~ (class_definition | component_clause)`,
    /// pushing one element per declared component. On failure, `out` may hold partial
    /// results that the caller drops.
    fn element(&mut self, visibility: Visibility, out: &mut Vec<Element>) -> R<()> {
        let start = self.pos;
        let kind = match self.word() {
            b"import" => self.attempt(Self::import_clause).map(ElementKind::Import),
            b"extends" => self.attempt(Self::extends_clause).map(ElementKind::Extends),
            _ => None,
        };
        if let Some(kind) = kind {
            out.push(Element {
                visibility,
                kind,
                span: self.span_from(start),
            });
            return Some(());
        }
        let final_ = self.kw(b"final");
        self.skip();
        if let Some(c) = self.attempt(Self::class_definition) {
            out.push(Element {
                visibility,
                kind: ElementKind::Class(Box::new(c)),
                span: self.span_from(start),
            });
            return Some(());
        }
        self.component_clause(final_, visibility, out)
    }

    /// `import_clause = K_IMPORT ~ (import_renamed | import_unqualified | import_qualified) ~ comment`.
    fn import_clause(&mut self) -> R<Import> {
        if !self.kw(b"import") {
            return None;
        }
        self.skip();
        let renamed = self.attempt(|p| {
            let alias = p.ident()?;
            p.skip();
            p.lit(b'=')?;
            p.skip();
            Some(Import::Renamed(alias, p.name()?))
        });
        let import = match renamed {
            Some(i) => i,
            None => match self.attempt(|p| {
                let n = p.name()?;
                p.skip();
                p.lit(b'.')?;
                p.skip();
                p.lit(b'*')?;
                Some(Import::Unqualified(n))
            }) {
                Some(i) => i,
                None => Import::Qualified(self.name()?),
            },
        };
        self.skip();
        // The tree builder never looks at an import's comment: what it would reject there
        // does not count.
        let bad = self.bad;
        self.comment();
        self.bad = bad;
        Some(import)
    }

    /// `extends_clause = K_EXTENDS ~ name ~ class_modification? ~ annotation?`.
    fn extends_clause(&mut self) -> R<Extends> {
        if !self.kw(b"extends") {
            return None;
        }
        self.skip();
        let base = self.name()?;
        self.skip();
        let modification = self.attempt(Self::bare_class_modification);
        self.skip();
        let annotation = self.attempt(Self::annotation);
        Some(Extends {
            base,
            modification,
            annotation,
        })
    }

    /// `type_prefix = K_FLOW? ~ (K_DISCRETE | K_PARAMETER | K_CONSTANT)? ~ (K_INPUT | K_OUTPUT)?`.
    fn type_prefix(&mut self, final_: bool) -> Prefixes {
        let flow = self.kw(b"flow");
        self.skip();
        let variability = if self.kw(b"discrete") {
            Some(Variability::Discrete)
        } else if self.kw(b"parameter") {
            Some(Variability::Parameter)
        } else if self.kw(b"constant") {
            Some(Variability::Constant)
        } else {
            None
        };
        self.skip();
        let causality = if self.kw(b"input") {
            Some(Causality::Input)
        } else if self.kw(b"output") {
            Some(Causality::Output)
        } else {
            None
        };
        Prefixes {
            final_,
            flow,
            variability,
            causality,
            ..Prefixes::default()
        }
    }

    /// `component_clause = type_prefix ~ name ~ array_subscripts? ~ component_decl ~ ("," ~ component_decl)*`.
    /// Every component but the last gets a copy of the type; the last one takes it.
    fn component_clause(
        &mut self,
        final_: bool,
        visibility: Visibility,
        out: &mut Vec<Element>,
    ) -> R<()> {
        let start = self.pos;
        let prefixes = self.type_prefix(final_);
        self.skip();
        let type_name = self.name()?;
        self.skip();
        let type_subscripts = self
            .attempt(Self::array_subscripts)
            .map(|s| s.0)
            .unwrap_or_default();
        self.skip();
        let element = |(mut c, end): (Box<Component>, usize), type_name, type_subscripts| {
            c.type_name = type_name;
            c.type_subscripts = type_subscripts;
            Element {
                visibility,
                kind: ElementKind::Component(c),
                span: Span::new(start, end),
            }
        };
        let mut pending = self.component_decl(prefixes)?;
        while let Some(next) = self.attempt(|p| {
            p.skip();
            p.lit(b',')?;
            p.skip();
            p.component_decl(prefixes)
        }) {
            let done = std::mem::replace(&mut pending, next);
            out.push(element(done, type_name.clone(), type_subscripts.clone()));
        }
        out.push(element(pending, type_name, type_subscripts));
        Some(())
    }

    /// `component_decl = IDENT ~ array_subscripts? ~ modification? ~ condition? ~ comment`:
    /// the component (its type left empty for the clause to fill in) and where it ends.
    fn component_decl(&mut self, prefixes: Prefixes) -> R<(Box<Component>, usize)> {
        let name = self.ident()?;
        self.skip();
        let subscripts = self
            .attempt(Self::array_subscripts)
            .map(|s| s.0)
            .unwrap_or_default();
        self.skip();
        let modification = self.attempt(Self::modification);
        self.skip();
        let condition = self.attempt(|p| {
            if !p.kw(b"if") {
                return None;
            }
            p.skip();
            p.expression().map(|e| e.0)
        });
        self.skip();
        let (description, annotation) = self.comment();
        let component = Component {
            prefixes,
            type_name: Name {
                global: false,
                parts: Vec::new(),
                span: Span::new(0, 0),
            },
            type_subscripts: Vec::new(),
            name,
            subscripts,
            modification,
            condition,
            description,
            annotation,
            constraint: None,
            constraint_modification: None,
        };
        Some((Box::new(component), self.pos))
    }

    /// `modification = class_modification ~ ("=" ~ expression)? | "=" ~ expression`.
    fn modification(&mut self) -> R<Modification> {
        let start = self.pos;
        if let Some(args) = self.attempt(Self::class_modification) {
            self.skip();
            let binding = self.attempt(|p| {
                p.lit(b'=')?;
                p.skip();
                p.expression().map(|e| e.0)
            });
            return Some(Modification {
                args,
                binding,
                span: self.span_from(start),
            });
        }
        self.lit(b'=')?;
        self.skip();
        let binding = self.expression()?.0;
        Some(Modification {
            args: Vec::new(),
            binding: Some(binding),
            span: self.span_from(start),
        })
    }

    /// A `class_modification` standing alone as a [`Modification`] without binding.
    fn bare_class_modification(&mut self) -> R<Modification> {
        let start = self.pos;
        let args = self.class_modification()?;
        Some(Modification {
            args,
            binding: None,
            span: self.span_from(start),
        })
    }

    /// `class_modification = "(" ~ (argument ~ ("," ~ argument)*)? ~ ")"`.
    fn class_modification(&mut self) -> R<Vec<ModArg>> {
        self.peek_is(b'(')?;
        self.nested(|p| {
            p.lit(b'(')?;
            p.skip();
            let mut args = Vec::new();
            if let Some(first) = p.attempt(Self::argument) {
                args.push(first);
                p.skip();
                while let Some(a) = p.attempt(|p| {
                    p.skip();
                    p.lit(b',')?;
                    p.skip();
                    p.argument()
                }) {
                    args.push(a);
                }
            }
            p.skip();
            p.lit(b')')?;
            Some(args)
        })
    }

    /// `argument = K_EACH? ~ K_FINAL? ~ name ~ modification? ~ string_comment`.
    fn argument(&mut self) -> R<ModArg> {
        let start = self.pos;
        let each = self.kw(b"each");
        self.skip();
        let final_ = self.kw(b"final");
        self.skip();
        let name = self.name()?;
        if name.global {
            return None; // an error on the pest path
        }
        self.skip();
        let modification = self.attempt(Self::modification);
        self.skip();
        let description = self.string_comment();
        Some(ModArg {
            each,
            final_,
            name,
            modification,
            redeclare: None,
            description,
            span: self.span_from(start),
        })
    }

    /// `comment = string_comment ~ annotation?`.
    fn comment(&mut self) -> Comment {
        let description = self.string_comment();
        self.skip();
        let annotation = self.attempt(Self::annotation);
        (description, annotation)
    }

    /// `string_comment = (string ~ ("+" ~ string)*)?`: the concatenated text, if any.
    fn string_comment(&mut self) -> Option<StringLit> {
        let start = self.pos;
        let mut value = self.string()?;
        self.skip();
        while let Some(part) = self.attempt(|p| {
            p.skip();
            p.lit(b'+')?;
            p.skip();
            p.string()
        }) {
            value.push_str(&part);
        }
        Some(StringLit {
            value,
            span: self.span_from(start),
        })
    }

    /// `string`, decoded.
    fn string(&mut self) -> R<String> {
        let start = self.pos;
        let end = string_end(self.b, start)?;
        self.pos = end;
        let decoded = decode_string(self.text, start, end);
        Some(self.checked(decoded, String::new()))
    }

    /// `annotation = K_ANNOTATION ~ class_modification`.
    fn annotation(&mut self) -> R<Annotation> {
        let start = self.pos;
        if !self.kw(b"annotation") {
            return None;
        }
        self.skip();
        let modification = self.bare_class_modification()?;
        Some(Annotation {
            modification,
            span: self.span_from(start),
        })
    }

    /// `name = global_dot? ~ IDENT ~ ("." ~ IDENT)*`.
    fn name(&mut self) -> R<Name> {
        let start = self.pos;
        let global = self.lit(b'.').is_some();
        if global {
            self.skip();
        }
        let Some(first) = self.ident() else {
            self.pos = start;
            return None;
        };
        self.skip();
        let mut parts = self.parts_vec(first);
        while let Some(id) = self.attempt(|p| {
            p.skip();
            p.lit(b'.')?;
            p.skip();
            p.ident()
        }) {
            parts.push(id);
        }
        Some(Name {
            global,
            parts,
            span: self.span_from(start),
        })
    }

    // ------------------------------------------------------------------ equations

    /// `equation_section = K_INITIAL? ~ K_EQUATION ~ (equation ~ ";")*`.
    fn equation_section(&mut self) -> R<EquationSection> {
        let start = self.pos;
        let initial = self.kw(b"initial");
        self.skip();
        if !self.kw(b"equation") {
            return None;
        }
        self.skip();
        let equations = self.equation_list();
        Some(EquationSection {
            initial,
            equations,
            span: self.span_from(start),
        })
    }

    /// `equation_list = (equation ~ ";")*` (also the tail of `equation_section`).
    fn equation_list(&mut self) -> Vec<Equation> {
        let mut equations = Vec::new();
        while let Some(e) = self.attempt(|p| {
            p.skip();
            let e = p.equation()?;
            p.skip();
            p.lit(b';')?;
            Some(e)
        }) {
            equations.push(e);
        }
        equations
    }

    /// `equation = !K_END ~ (if_equation | for_equation | when_equation | connect_clause | simple_equation) ~ comment`.
    fn equation(&mut self) -> R<Equation> {
        let start = self.pos;
        let kind = match self.word() {
            b"end" => return None,
            b"if" => self.attempt(|p| p.branches(b"if", b"elseif", true)),
            b"for" => self.attempt(Self::for_equation),
            b"when" => self.attempt(|p| p.branches(b"when", b"elsewhen", false)),
            b"connect" => self.attempt(Self::connect_clause),
            _ => None,
        };
        let kind = match kind {
            Some(k) => k,
            None => self.simple_equation()?,
        };
        self.skip();
        let (description, _) = self.comment();
        Some(Equation {
            kind,
            description,
            span: self.span_from(start),
        })
    }

    /// `if_equation` (`with_else`) or `when_equation`: `head` condition `then` equations,
    /// `(middle` condition `then` equations`)*`, `else` equations (if allowed), `end head`.
    fn branches(&mut self, head: &[u8], middle: &[u8], with_else: bool) -> R<EquationKind> {
        self.nested(|p| {
            let mut branches = Vec::new();
            p.kw(head).then_some(())?;
            p.skip();
            let cond = p.expression()?.0;
            p.skip();
            p.kw(b"then").then_some(())?;
            p.skip();
            branches.push((cond, p.equation_list()));
            p.skip();
            while let Some(branch) = p.attempt(|p| {
                p.skip();
                p.kw(middle).then_some(())?;
                p.skip();
                let cond = p.expression()?.0;
                p.skip();
                p.kw(b"then").then_some(())?;
                p.skip();
                Some((cond, p.equation_list()))
            }) {
                branches.push(branch);
            }
            p.skip();
            let mut else_branch = Vec::new();
            if with_else && p.kw(b"else") {
                p.skip();
                else_branch = p.equation_list();
            }
            p.skip();
            p.kw(b"end").then_some(())?;
            p.skip();
            p.kw(head).then_some(())?;
            Some(match with_else {
                true => EquationKind::If {
                    branches,
                    else_branch,
                },
                false => EquationKind::When { branches },
            })
        })
    }

    /// `for_equation = K_FOR ~ for_index ~ ("," ~ for_index)* ~ K_LOOP ~ equation_list ~ K_END ~ K_FOR`.
    fn for_equation(&mut self) -> R<EquationKind> {
        self.nested(|p| {
            p.kw(b"for").then_some(())?;
            p.skip();
            let mut iterators = vec![p.for_index()?];
            p.skip();
            while let Some(it) = p.attempt(|p| {
                p.skip();
                p.lit(b',')?;
                p.skip();
                p.for_index()
            }) {
                iterators.push(it);
            }
            p.skip();
            p.kw(b"loop").then_some(())?;
            p.skip();
            let body = p.equation_list();
            p.skip();
            p.kw(b"end").then_some(())?;
            p.skip();
            p.kw(b"for").then_some(())?;
            Some(EquationKind::For { iterators, body })
        })
    }

    /// `for_index = IDENT ~ K_IN ~ expression`.
    fn for_index(&mut self) -> R<ForIterator> {
        let name = self.ident()?;
        self.skip();
        self.kw(b"in").then_some(())?;
        self.skip();
        let range = self.expression()?.0;
        Some(ForIterator { name, range })
    }

    /// `connect_clause = K_CONNECT ~ "(" ~ component_ref ~ "," ~ component_ref ~ ")"`.
    fn connect_clause(&mut self) -> R<EquationKind> {
        self.kw(b"connect").then_some(())?;
        self.skip();
        self.lit(b'(')?;
        self.skip();
        let a = self.component_ref()?.0;
        self.skip();
        self.lit(b',')?;
        self.skip();
        let b = self.component_ref()?.0;
        self.skip();
        self.lit(b')')?;
        Some(EquationKind::Connect { a, b })
    }

    /// `simple_equation = simple_expression ~ ("=" ~ expression)?`; without `=` only a call.
    fn simple_equation(&mut self) -> R<EquationKind> {
        let lhs = self.simple_expression()?.0;
        self.skip();
        let rhs = self.attempt(|p| {
            p.lit(b'=')?;
            p.skip();
            p.expression().map(|e| e.0)
        });
        Some(match (rhs, lhs.kind) {
            (Some(rhs), kind) => EquationKind::Simple {
                lhs: Expr {
                    kind,
                    span: lhs.span,
                },
                rhs,
            },
            (None, ExprKind::Call { func, args }) => EquationKind::Call { name: func, args },
            (None, _) => {
                // "expected `=` in equation": the builder rejects it.
                self.bad = true;
                EquationKind::When { branches: vec![] }
            }
        })
    }

    // ------------------------------------------------------------------ expressions

    /// `expression = if_expression | simple_expression`, converted.
    fn expression(&mut self) -> R<Deep> {
        if self.word() == b"if" {
            if let Some(e) = self.attempt(Self::if_expression) {
                return Some(e);
            }
        }
        self.simple_expression()
    }

    /// `if_expression = K_IF ~ expression ~ K_THEN ~ expression ~ (K_ELSEIF ~ expression ~ K_THEN ~ expression)* ~ K_ELSE ~ expression`.
    fn if_expression(&mut self) -> R<Deep> {
        self.nested(|p| {
            let start = p.pos;
            p.kw(b"if").then_some(())?;
            p.skip();
            let (cond, dc) = p.expression()?;
            p.skip();
            p.kw(b"then").then_some(())?;
            p.skip();
            let (value, dv) = p.expression()?;
            let mut depth = dc.max(dv);
            let mut branches = vec![(cond, value)];
            p.skip();
            while let Some(((c, dc), (v, dv))) = p.attempt(|p| {
                p.skip();
                p.kw(b"elseif").then_some(())?;
                p.skip();
                let c = p.expression()?;
                p.skip();
                p.kw(b"then").then_some(())?;
                p.skip();
                Some((c, p.expression()?))
            }) {
                depth = depth.max(dc).max(dv);
                branches.push((c, v));
            }
            p.skip();
            p.kw(b"else").then_some(())?;
            p.skip();
            let (else_value, de) = p.expression()?;
            let depth = depth.max(de) + 1;
            let ok = check_depth(depth, start);
            p.checked(ok, ());
            let kind = ExprKind::If {
                branches,
                else_value: Box::new(else_value),
            };
            let span = p.span_from(start);
            Some((Expr { kind, span }, depth))
        })
    }

    /// `simple_expression = operation ~ (":" ~ operation ~ (":" ~ operation)?)?`, converted:
    /// the operation itself, or a range.
    fn simple_expression(&mut self) -> R<Deep> {
        let start = self.pos;
        let first = self.operation()?;
        self.skip();
        let rest = self.attempt(|p| {
            p.lit(b':')?;
            p.skip();
            let second = p.operation()?;
            p.skip();
            let third = p.attempt(|p| {
                p.lit(b':')?;
                p.skip();
                p.operation()
            });
            Some((second, third))
        });
        let Some((second, third)) = rest else {
            return Some(first);
        };
        let depth = first.1.max(second.1).max(third.as_ref().map_or(0, |t| t.1)) + 1;
        let start_e = Box::new(first.0);
        let kind = match third {
            Some((stop, _)) => ExprKind::Range {
                start: start_e,
                step: Some(Box::new(second.0)),
                stop: Box::new(stop),
            },
            None => ExprKind::Range {
                start: start_e,
                step: None,
                stop: Box::new(second.0),
            },
        };
        let span = self.span_from(start);
        Some((Expr { kind, span }, depth))
    }

    /// `operation = operand ~ ((K_OR | K_AND | rel_op | add_op | mul_op) ~ operand)*`, folded
    /// by precedence.
    fn operation(&mut self) -> R<Deep> {
        let start = self.pos;
        let first = self.operand()?;
        self.skip();
        let next = self.attempt(Self::operator_and_operand);
        let Some(mut next) = next else {
            if first.not.is_none() && first.sign.is_none() && first.exponent.is_none() {
                return Some(first.base);
            }
            let mut folder = Folder::default();
            let fed = self.feed(&mut folder, first);
            let malformed = self.span_from(start);
            return Some(self.fold_result(fed.and_then(|()| folder.finish(malformed))));
        };
        let mut folder = Folder::default();
        let mut fed = self.feed(&mut folder, first);
        loop {
            let (op, op_span, operand) = next;
            let malformed = Span::new(start, start);
            let text = &self.text[op_span.start as usize..op_span.end as usize];
            fed = fed.and_then(|()| folder.binary(op, text, op_span, malformed));
            if fed.is_ok() {
                fed = self.feed(&mut folder, operand);
            }
            match self.attempt(|p| {
                p.skip();
                p.operator_and_operand()
            }) {
                Some(n) => next = n,
                None => break,
            }
        }
        let malformed = self.span_from(start);
        Some(self.fold_result(fed.and_then(|()| folder.finish(malformed))))
    }

    /// One `(K_OR | K_AND | rel_op | add_op | mul_op) ~ operand` item of an operation.
    fn operator_and_operand(&mut self) -> R<(BinaryOp, Span, Operand<'t>)> {
        let start = self.pos;
        let op = self.binary_operator()?;
        let op_span = self.span_from(start);
        self.skip();
        let operand = self.operand()?;
        Some((op, op_span, operand))
    }

    /// The operator of an operation item, in the grammar's order of alternatives.
    fn binary_operator(&mut self) -> R<BinaryOp> {
        if self.kw(b"or") {
            return Some(BinaryOp::Or);
        }
        if self.kw(b"and") {
            return Some(BinaryOp::And);
        }
        const SYMBOLS: [(&[u8], BinaryOp); 14] = [
            // rel_op
            (b"<=", BinaryOp::Le),
            (b">=", BinaryOp::Ge),
            (b"==", BinaryOp::Eq),
            (b"<>", BinaryOp::Ne),
            (b"<", BinaryOp::Lt),
            (b">", BinaryOp::Gt),
            // add_op
            (b".+", BinaryOp::Add),
            (b".-", BinaryOp::Sub),
            (b"+", BinaryOp::Add),
            (b"-", BinaryOp::Sub),
            // mul_op
            (b".*", BinaryOp::ElemMul),
            (b"./", BinaryOp::ElemDiv),
            (b"*", BinaryOp::Mul),
            (b"/", BinaryOp::Div),
        ];
        SYMBOLS
            .iter()
            .find(|(s, _)| self.lit_str(s))
            .map(|&(_, op)| op)
    }

    /// Feeds an operand to `folder`.
    fn feed(&self, folder: &mut Folder, o: Operand) -> Result<(), ParseError> {
        if let Some(span) = o.not {
            folder.not(span)?;
        }
        if let Some((text, span)) = o.sign {
            folder.sign(text, span)?;
        }
        folder.operand(o.base, o.exponent)
    }

    /// The folded tree, or a placeholder marked bad.
    fn fold_result(&mut self, r: Result<Deep, ParseError>) -> Deep {
        let placeholder = (
            Expr {
                kind: ExprKind::End,
                span: Span::new(0, 0),
            },
            1,
        );
        self.checked(r, placeholder)
    }

    /// `operand = K_NOT? ~ add_op? ~ primary ~ (pow_op ~ primary)?`.
    fn operand(&mut self) -> R<Operand<'t>> {
        let start = self.pos;
        let not = self.kw(b"not").then(|| self.span_from(start));
        self.skip();
        let sign_start = self.pos;
        let sign = [&b".+"[..], b".-", b"+", b"-"]
            .iter()
            .find(|s| self.lit_str(s))
            .map(|_| {
                let text: &'t str = self.text;
                (&text[sign_start..self.pos], self.span_from(sign_start))
            });
        self.skip();
        let base = self.primary()?;
        self.skip();
        let exponent = self.attempt(|p| {
            let elementwise = p.lit_str(b".^");
            if !(elementwise || p.lit_str(b"^")) {
                return None;
            }
            p.skip();
            Some((p.primary()?, elementwise))
        });
        Some(Operand {
            not,
            sign,
            base,
            exponent,
        })
    }

    /// `primary = number | string | K_TRUE | K_FALSE | der_call | initial_call | component_primary | paren | array | matrix | K_END`, converted.
    /// The first byte rules out every alternative but one or two.
    fn primary(&mut self) -> R<Deep> {
        let start = self.pos;
        let c = *self.b.get(start)?;
        let leaf = |p: &mut Self, kind| {
            Some((
                Expr {
                    kind,
                    span: p.span_from(start),
                },
                1,
            ))
        };
        match c {
            b'0'..=b'9' => {
                self.pos = number_end(self.b, start)?;
                let span = self.span_from(start);
                let kind = number_literal(&self.text[start..self.pos], span);
                let kind = self.checked(kind, ExprKind::Integer(0));
                leaf(self, kind)
            }
            b'"' => {
                let s = self.string()?;
                leaf(self, ExprKind::String(s))
            }
            b'(' => self.nested(|p| {
                p.pos += 1;
                p.skip();
                let (mut e, d) = p.expression()?;
                p.skip();
                p.lit(b')')?;
                e.span = p.span_from(start);
                Some((e, d))
            }),
            b'{' => self.nested(|p| {
                p.pos += 1;
                p.skip();
                let (items, d) = p.expression_list();
                p.skip();
                p.lit(b'}')?;
                p.bracket_result(ExprKind::Array(items), d, start)
            }),
            b'[' => self.nested(|p| {
                p.pos += 1;
                p.skip();
                let (first, mut depth) = p.matrix_row()?;
                let mut rows = vec![first];
                p.skip();
                while let Some((row, d)) = p.attempt(|p| {
                    p.skip();
                    p.lit(b';')?;
                    p.skip();
                    p.matrix_row()
                }) {
                    depth = depth.max(d);
                    rows.push(row);
                }
                p.skip();
                p.lit(b']')?;
                p.bracket_result(ExprKind::Matrix(rows), depth, start)
            }),
            _ if c.is_ascii_alphabetic() || c == b'_' => match self.word() {
                b"true" => {
                    self.pos += 4;
                    leaf(self, ExprKind::Bool(true))
                }
                b"false" => {
                    self.pos += 5;
                    leaf(self, ExprKind::Bool(false))
                }
                b"end" => {
                    self.pos += 3;
                    leaf(self, ExprKind::End)
                }
                b"der" => self.builtin_call(b"der"),
                b"initial" => self.builtin_call(b"initial"),
                _ => self.component_primary(),
            },
            _ => None,
        }
    }

    /// An array or matrix of depth `d` inside, spanning from `start`.
    fn bracket_result(&mut self, kind: ExprKind, d: u32, start: usize) -> R<Deep> {
        let ok = check_depth(d + 1, start);
        self.checked(ok, ());
        Some((
            Expr {
                kind,
                span: self.span_from(start),
            },
            d + 1,
        ))
    }

    /// `(expression ~ ("," ~ expression)*)?` inside an array constructor.
    fn expression_list(&mut self) -> (Vec<Expr>, u32) {
        let mut items = Vec::new();
        let mut depth = 0;
        if let Some((e, d)) = self.attempt(Self::expression) {
            items.push(e);
            depth = d;
            self.skip();
            while let Some((e, d)) = self.attempt(|p| {
                p.skip();
                p.lit(b',')?;
                p.skip();
                p.expression()
            }) {
                depth = depth.max(d);
                items.push(e);
            }
        }
        (items, depth)
    }

    /// `matrix_row = expression ~ ("," ~ expression)*`.
    fn matrix_row(&mut self) -> R<(Vec<Expr>, u32)> {
        let (first, mut depth) = self.expression()?;
        let mut items = vec![first];
        self.skip();
        while let Some((e, d)) = self.attempt(|p| {
            p.skip();
            p.lit(b',')?;
            p.skip();
            p.expression()
        }) {
            depth = depth.max(d);
            items.push(e);
        }
        Some((items, depth))
    }

    /// `der_call = K_DER ~ call_args` or `initial_call = K_INITIAL ~ "(" ~ ")"`.
    fn builtin_call(&mut self, name: &'static [u8]) -> R<Deep> {
        let start = self.pos;
        self.pos += name.len();
        let ident_span = self.span_from(start);
        self.skip();
        let (args, d) = if name == b"der" {
            self.call_args()?
        } else {
            self.lit(b'(')?;
            self.skip();
            self.lit(b')')?;
            (Vec::new(), 0)
        };
        let func = ComponentRef {
            parts: vec![RefPart {
                ident: Ident {
                    name: self.text[start..start + name.len()].to_string(),
                    span: ident_span,
                },
                subscripts: Vec::new(),
            }],
            span: ident_span,
        };
        let ok = check_depth(d + 1, start);
        self.checked(ok, ());
        Some((
            Expr {
                kind: ExprKind::Call { func, args },
                span: self.span_from(start),
            },
            d + 1,
        ))
    }

    /// `component_primary = component_ref ~ call_args?`, converted: a reference or a call.
    fn component_primary(&mut self) -> R<Deep> {
        let start = self.pos;
        let (cref, dr) = self.component_ref()?;
        self.skip();
        match self.attempt(Self::call_args) {
            Some((args, da)) => {
                let d = dr.max(da) + 1;
                let ok = check_depth(d, start);
                self.checked(ok, ());
                let kind = ExprKind::Call { func: cref, args };
                Some((
                    Expr {
                        kind,
                        span: self.span_from(start),
                    },
                    d,
                ))
            }
            None => Some((
                Expr {
                    kind: ExprKind::Ref(cref),
                    span: self.span_from(start),
                },
                dr + 1,
            )),
        }
    }

    /// `call_args = "(" ~ (function_arg ~ ("," ~ function_arg)*)? ~ ")"`.
    fn call_args(&mut self) -> R<(Vec<FunctionArg>, u32)> {
        self.peek_is(b'(')?;
        self.nested(|p| {
            p.lit(b'(')?;
            p.skip();
            let mut args = Vec::new();
            let mut depth = 0;
            if let Some((a, d)) = p.attempt(Self::function_arg) {
                args.push(a);
                depth = d;
                p.skip();
                while let Some((a, d)) = p.attempt(|p| {
                    p.skip();
                    p.lit(b',')?;
                    p.skip();
                    p.function_arg()
                }) {
                    depth = depth.max(d);
                    args.push(a);
                }
            }
            p.skip();
            p.lit(b')')?;
            Some((args, depth))
        })
    }

    /// `function_arg = named_arg | expression` with `named_arg = IDENT ~ "=" ~ !"=" ~ expression`.
    fn function_arg(&mut self) -> R<(FunctionArg, u32)> {
        let named = self.attempt(|p| {
            let name = p.ident()?;
            p.skip();
            p.lit(b'=')?;
            p.skip();
            if p.b.get(p.pos) == Some(&b'=') {
                return None;
            }
            let (value, d) = p.expression()?;
            Some((
                FunctionArg {
                    name: Some(name),
                    value,
                },
                d,
            ))
        });
        if named.is_some() {
            return named;
        }
        let (value, d) = self.expression()?;
        Some((FunctionArg { name: None, value }, d))
    }

    /// `component_ref = ref_part ~ ("." ~ ref_part)*` with its depth.
    fn component_ref(&mut self) -> R<(ComponentRef, u32)> {
        let start = self.pos;
        let (first, mut depth) = self.ref_part()?;
        self.skip();
        let mut parts = self.parts_vec(first);
        while let Some((part, d)) = self.attempt(|p| {
            p.skip();
            p.lit(b'.')?;
            p.skip();
            p.ref_part()
        }) {
            depth = depth.max(d);
            parts.push(part);
        }
        Some((
            ComponentRef {
                parts,
                span: self.span_from(start),
            },
            depth,
        ))
    }

    /// `ref_part = IDENT ~ array_subscripts?`.
    fn ref_part(&mut self) -> R<(RefPart, u32)> {
        let ident = self.ident()?;
        self.skip();
        let (subscripts, d) = self.attempt(Self::array_subscripts).unwrap_or_default();
        Some((RefPart { ident, subscripts }, d))
    }

    /// `array_subscripts = "[" ~ subscript ~ ("," ~ subscript)* ~ "]"` with its depth.
    fn array_subscripts(&mut self) -> R<(Vec<Subscript>, u32)> {
        self.peek_is(b'[')?;
        self.nested(|p| {
            p.lit(b'[')?;
            p.skip();
            let (first, mut depth) = p.subscript()?;
            let mut subs = vec![first];
            p.skip();
            while let Some((s, d)) = p.attempt(|p| {
                p.skip();
                p.lit(b',')?;
                p.skip();
                p.subscript()
            }) {
                depth = depth.max(d);
                subs.push(s);
            }
            p.skip();
            p.lit(b']')?;
            Some((subs, depth))
        })
    }

    /// `subscript = colon | expression`.
    fn subscript(&mut self) -> R<(Subscript, u32)> {
        let start = self.pos;
        if self.lit(b':').is_some() {
            return Some((Subscript::Colon(self.span_from(start)), 0));
        }
        let (e, d) = self.expression()?;
        Some((Subscript::Expr(e), d))
    }
}

/// The parts of a long class body, collected across its sections.
#[derive(Default)]
struct Composition {
    elements: Vec<Element>,
    equations: Vec<EquationSection>,
    annotation: Option<Annotation>,
}
