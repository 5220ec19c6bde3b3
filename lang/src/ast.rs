//! The abstract syntax tree of a `.hmc` file. Pure data: every node has a [`Span`].

use crate::source::Span;

/// An identifier with its span.
#[derive(Debug, Clone, PartialEq)]
pub struct Ident {
    /// The identifier text.
    pub name: String,
    /// Where it is.
    pub span: Span,
}

/// A dotted class name such as `Rotational.Components.Inertia`.
#[derive(Debug, Clone, PartialEq)]
pub struct Name {
    /// Written with a leading `.`: looked up in the global scope only.
    pub global: bool,
    /// The parts, left to right.
    pub parts: Vec<Ident>,
    /// Whole name.
    pub span: Span,
}

/// A string literal (escapes resolved).
#[derive(Debug, Clone, PartialEq)]
pub struct StringLit {
    /// The decoded text.
    pub value: String,
    /// Span including the quotes.
    pub span: Span,
}

/// One parsed file.
#[derive(Debug, Clone, PartialEq)]
pub struct File {
    /// `within P.Q;` if present.
    pub within: Option<Name>,
    /// The top-level classes.
    pub classes: Vec<ClassDef>,
    /// Whole file.
    pub span: Span,
}

/// The restriction of a class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClassKind {
    /// `package`
    Package,
    /// `model`
    Model,
    /// `block`
    Block,
    /// `connector`
    Connector,
    /// `record`
    Record,
    /// `type`
    Type,
    /// `function`
    Function,
}

/// A class definition.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassDef {
    /// Restriction.
    pub kind: ClassKind,
    /// `partial` prefix.
    pub partial: bool,
    /// `encapsulated` prefix (accepted; lookup stops at such a class).
    pub encapsulated: bool,
    /// Class name.
    pub name: Ident,
    /// Description string after the name.
    pub description: Option<StringLit>,
    /// Contents.
    pub body: ClassBody,
    /// `constrainedby Name` after a replaceable class definition.
    pub constraint: Option<Name>,
    /// `replaceable` prefix of a local class: it may be redeclared.
    pub replaceable: bool,
    /// The whole definition.
    pub span: Span,
}

/// What a class consists of.
#[derive(Debug, Clone, PartialEq)]
pub enum ClassBody {
    /// `model M ... end M;`
    Parts {
        /// Declarations, extends, imports and nested classes, in order.
        elements: Vec<Element>,
        /// Equation sections, in order.
        equations: Vec<EquationSection>,
        /// Algorithm sections, in order.
        algorithms: Vec<AlgorithmSection>,
        /// Class annotation (the last `annotation(...);` of the class).
        annotation: Option<Annotation>,
        /// The identifier after `end` (checked against the class name by the resolver).
        end_name: Ident,
    },
    /// `type E = enumeration(a "first", b);`: the literals in order, each with its
    /// description.
    Enumeration {
        /// The literals.
        literals: Vec<(Ident, Option<StringLit>)>,
        /// Annotation at the end.
        annotation: Option<Annotation>,
    },
    /// `type T = Real(unit = "N.m");` or `connector RealInput = input Real;`
    Short {
        /// Prefixes before the base name (`input`, `output`, ...).
        prefixes: Prefixes,
        /// The base class.
        base: Name,
        /// Array dimensions after the base name.
        subscripts: Vec<Subscript>,
        /// Modifiers of the base.
        modification: Option<Modification>,
        /// Annotation at the end.
        annotation: Option<Annotation>,
    },
}

/// `public` or `protected`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Visibility {
    /// Visible from outside.
    Public,
    /// Only inside the class.
    Protected,
}

/// One element of a class.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// The section it appears in.
    pub visibility: Visibility,
    /// What it is.
    pub kind: ElementKind,
    /// Whole element.
    pub span: Span,
}

/// The kinds of class elements.
#[derive(Debug, Clone, PartialEq)]
pub enum ElementKind {
    /// A nested class.
    Class(Box<ClassDef>),
    /// `extends Base(mods);`
    Extends(Extends),
    /// `import ...;`
    Import(Import),
    /// A component declaration. `Real a, b;` gives one element per component.
    Component(Box<Component>),
}

/// `extends Base(modification) annotation(...);`
#[derive(Debug, Clone, PartialEq)]
pub struct Extends {
    /// The base class.
    pub base: Name,
    /// Modifiers applied to the inherited elements.
    pub modification: Option<Modification>,
    /// Annotation, if any.
    pub annotation: Option<Annotation>,
}

/// The three import forms.
#[derive(Debug, Clone, PartialEq)]
pub enum Import {
    /// `import P.Q;` — `Q` refers to `P.Q`.
    Qualified(Name),
    /// `import P.Q.*;` — every element of `P.Q`.
    Unqualified(Name),
    /// `import X = P.Q;`
    Renamed(Ident, Name),
}

/// Variability prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variability {
    /// `constant`
    Constant,
    /// `parameter`
    Parameter,
    /// `discrete`
    Discrete,
}

/// Causality prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    /// `input`
    Input,
    /// `output`
    Output,
}

/// Type prefixes of a declaration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Prefixes {
    /// `final` (accepted, otherwise ignored).
    pub final_: bool,
    /// `flow`.
    pub flow: bool,
    /// `stream` is not supported; parsed as an error.
    pub variability: Option<Variability>,
    /// `input`/`output`.
    pub causality: Option<Causality>,
    /// `replaceable`: the component may be redeclared.
    pub replaceable: bool,
    /// `redeclare`: the component replaces an inherited one of the same name.
    pub redeclare: bool,
    /// `inner`: the component is the one that `outer` components below it refer to.
    pub inner: bool,
    /// `outer`: the component is the `inner` one of an enclosing instance.
    pub outer: bool,
}

/// A component declaration.
#[derive(Debug, Clone, PartialEq)]
pub struct Component {
    /// Prefixes.
    pub prefixes: Prefixes,
    /// The type.
    pub type_name: Name,
    /// Dimensions written after the type: `Real[3] x`.
    pub type_subscripts: Vec<Subscript>,
    /// Component name.
    pub name: Ident,
    /// Dimensions written after the name: `Real x[3]`.
    pub subscripts: Vec<Subscript>,
    /// Modification: `(J = 1, w(start = 0)) = expr`.
    pub modification: Option<Modification>,
    /// `if cond` conditional component.
    pub condition: Option<Expr>,
    /// Description string.
    pub description: Option<StringLit>,
    /// Annotation.
    pub annotation: Option<Annotation>,
    /// `constrainedby Name` after a replaceable declaration.
    pub constraint: Option<Name>,
    /// The modifier of the `constrainedby` clause: `constrainedby Base(mu = 0.3)`.
    pub constraint_modification: Option<Modification>,
}

/// An array subscript or dimension.
#[derive(Debug, Clone, PartialEq)]
pub enum Subscript {
    /// `:`
    Colon(Span),
    /// An expression.
    Expr(Expr),
}

/// A modification `(args) = binding`; either part may be absent.
#[derive(Debug, Clone, PartialEq)]
pub struct Modification {
    /// Argument list in parentheses.
    pub args: Vec<ModArg>,
    /// `= expr` binding.
    pub binding: Option<Expr>,
    /// Whole modification.
    pub span: Span,
}

/// One argument of a modification: `each final w(start = 1) = 2 "descr"`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModArg {
    /// `each` prefix.
    pub each: bool,
    /// `final` prefix.
    pub final_: bool,
    /// The modified element, possibly dotted (`w.start`).
    pub name: Name,
    /// Nested modification and/or binding.
    pub modification: Option<Modification>,
    /// `redeclare ...`: the new declaration of the element called `name`.
    pub redeclare: Option<Box<Redeclaration>>,
    /// Description string.
    pub description: Option<StringLit>,
    /// Whole argument.
    pub span: Span,
}

/// The new declaration of a `redeclare` modifier.
#[derive(Debug, Clone, PartialEq)]
pub enum Redeclaration {
    /// `redeclare WetClutch clutch(mu = 0.2)`
    Component(Component),
    /// `redeclare model Gear = PlanetaryGear`
    Class(ClassDef),
}

/// `annotation(...)`: kept as a modification tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Annotation {
    /// The arguments.
    pub modification: Modification,
    /// Whole annotation.
    pub span: Span,
}

/// `equation` or `initial equation` section.
#[derive(Debug, Clone, PartialEq)]
pub struct EquationSection {
    /// `initial equation`.
    pub initial: bool,
    /// The equations.
    pub equations: Vec<Equation>,
    /// Whole section.
    pub span: Span,
}

/// One equation with its description and annotation.
#[derive(Debug, Clone, PartialEq)]
pub struct Equation {
    /// What kind.
    pub kind: EquationKind,
    /// Description string.
    pub description: Option<StringLit>,
    /// Whole equation.
    pub span: Span,
}

/// The forms of equations.
#[derive(Debug, Clone, PartialEq)]
pub enum EquationKind {
    /// `lhs = rhs;`
    Simple {
        /// Left side.
        lhs: Expr,
        /// Right side.
        rhs: Expr,
    },
    /// `connect(a, b);`
    Connect {
        /// First connector.
        a: ComponentRef,
        /// Second connector.
        b: ComponentRef,
    },
    /// `if c then ... elseif d then ... else ... end if;`
    If {
        /// Conditions with their equations.
        branches: Vec<(Expr, Vec<Equation>)>,
        /// The `else` equations (empty if absent).
        else_branch: Vec<Equation>,
    },
    /// `when c then ... elsewhen d then ... end when;`
    When {
        /// Conditions with their equations.
        branches: Vec<(Expr, Vec<Equation>)>,
    },
    /// `for i in 1:n loop ... end for;`
    For {
        /// Iterators (`for i in 1:n, j in 1:m`).
        iterators: Vec<ForIterator>,
        /// Body.
        body: Vec<Equation>,
    },
    /// A call used as an equation: `reinit(x, e)`, `assert(c, "m")`, `terminate("m")`.
    Call {
        /// The function name.
        name: ComponentRef,
        /// Arguments.
        args: Vec<FunctionArg>,
    },
    /// `(a, b) = f(x);`: the outputs of a call with several outputs (`None`: dropped).
    Tuple {
        /// The targets, one per output in order.
        targets: Vec<Option<ComponentRef>>,
        /// The right side (a call).
        rhs: Expr,
    },
}

/// `algorithm` or `initial algorithm` section.
#[derive(Debug, Clone, PartialEq)]
pub struct AlgorithmSection {
    /// `initial algorithm`.
    pub initial: bool,
    /// The statements, in order.
    pub statements: Vec<Statement>,
    /// Whole section.
    pub span: Span,
}

/// One statement of an algorithm with its description.
#[derive(Debug, Clone, PartialEq)]
pub struct Statement {
    /// What kind.
    pub kind: StatementKind,
    /// Description string.
    pub description: Option<StringLit>,
    /// Whole statement.
    pub span: Span,
}

/// The forms of statements.
#[derive(Debug, Clone, PartialEq)]
pub enum StatementKind {
    /// `x := e;`
    Assign {
        /// The assigned variable.
        target: ComponentRef,
        /// The value.
        value: Expr,
    },
    /// `(a, b) := f(x);`
    TupleAssign {
        /// The targets, one per output in order (`None`: dropped).
        targets: Vec<Option<ComponentRef>>,
        /// The right side (a call).
        value: Expr,
    },
    /// A call as a statement: `assert(c, "m");`.
    Call {
        /// The function name.
        name: ComponentRef,
        /// Arguments.
        args: Vec<FunctionArg>,
    },
    /// `if c then ... elseif d then ... else ... end if;`
    If {
        /// Conditions with their statements.
        branches: Vec<(Expr, Vec<Statement>)>,
        /// The `else` statements (empty if absent).
        else_branch: Vec<Statement>,
    },
    /// `for i in 1:n loop ... end for;`
    For {
        /// Iterators.
        iterators: Vec<ForIterator>,
        /// Body.
        body: Vec<Statement>,
    },
    /// `while c loop ... end while;`
    While {
        /// Loop condition.
        condition: Expr,
        /// Body.
        body: Vec<Statement>,
    },
    /// `when c then ... elsewhen d then ... end when;`
    When {
        /// Conditions with their statements.
        branches: Vec<(Expr, Vec<Statement>)>,
    },
    /// `return;`
    Return,
    /// `break;`
    Break,
}

/// `i in range` of a `for` loop.
#[derive(Debug, Clone, PartialEq)]
pub struct ForIterator {
    /// Loop variable.
    pub name: Ident,
    /// The range expression (usually `a:b` or `a:s:b`).
    pub range: Expr,
}

/// A reference such as `J1.flange_a.phi` or `table[i, 2]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ComponentRef {
    /// Parts with their subscripts.
    pub parts: Vec<RefPart>,
    /// Whole reference.
    pub span: Span,
}

/// One part of a component reference.
#[derive(Debug, Clone, PartialEq)]
pub struct RefPart {
    /// The identifier.
    pub ident: Ident,
    /// Subscripts `[i, j]`.
    pub subscripts: Vec<Subscript>,
}

/// A function argument, positional or named.
#[derive(Debug, Clone, PartialEq)]
pub struct FunctionArg {
    /// `name =` for named arguments.
    pub name: Option<Ident>,
    /// The value.
    pub value: Expr,
}

/// An expression with its span.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    /// What it is.
    pub kind: ExprKind,
    /// Where.
    pub span: Span,
}

/// Unary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnaryOp {
    /// `-x`
    Neg,
    /// `+x`
    Plus,
    /// `not x`
    Not,
}

/// Binary operators (including element-wise forms `.+` etc., which act like the plain ones on scalars).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinaryOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `.*`: element-wise product (the same as `*` on scalars)
    ElemMul,
    /// `./`: element-wise quotient (the same as `/` on scalars)
    ElemDiv,
    /// `.^`: element-wise power (the same as `^` on scalars)
    ElemPow,
    /// `^`
    Pow,
    /// `and`
    And,
    /// `or`
    Or,
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// `==`
    Eq,
    /// `<>`
    Ne,
}

impl BinaryOp {
    /// The operator as written in `.hmc`.
    pub fn text(self) -> &'static str {
        match self {
            BinaryOp::Add => "+",
            BinaryOp::Sub => "-",
            BinaryOp::Mul => "*",
            BinaryOp::Div => "/",
            BinaryOp::ElemMul => ".*",
            BinaryOp::ElemDiv => "./",
            BinaryOp::ElemPow => ".^",
            BinaryOp::Pow => "^",
            BinaryOp::And => "and",
            BinaryOp::Or => "or",
            BinaryOp::Lt => "<",
            BinaryOp::Le => "<=",
            BinaryOp::Gt => ">",
            BinaryOp::Ge => ">=",
            BinaryOp::Eq => "==",
            BinaryOp::Ne => "<>",
        }
    }
}

/// The forms of expressions.
#[derive(Debug, Clone, PartialEq)]
pub enum ExprKind {
    /// Integer literal.
    Integer(i64),
    /// Real literal.
    Real(f64),
    /// String literal.
    String(String),
    /// `true`/`false`.
    Bool(bool),
    /// A component reference (also `time`).
    Ref(ComponentRef),
    /// A function call `f(a, b, name = c)`, including `der`, `pre`, `size`, ...
    Call {
        /// Function name.
        func: ComponentRef,
        /// Arguments in order.
        args: Vec<FunctionArg>,
    },
    /// Unary operation.
    Unary {
        /// Operator.
        op: UnaryOp,
        /// Operand.
        operand: Box<Expr>,
    },
    /// Binary operation.
    Binary {
        /// Operator.
        op: BinaryOp,
        /// Left operand.
        lhs: Box<Expr>,
        /// Right operand.
        rhs: Box<Expr>,
    },
    /// `if c then a elseif d then b else e`.
    If {
        /// Conditions with values.
        branches: Vec<(Expr, Expr)>,
        /// The `else` value.
        else_value: Box<Expr>,
    },
    /// Array constructor `{a, b, c}`.
    Array(Vec<Expr>),
    /// Matrix literal `[a, b; c, d]`: rows of elements.
    Matrix(Vec<Vec<Expr>>),
    /// Range `a:b` or `a:step:b`.
    Range {
        /// First value.
        start: Box<Expr>,
        /// Step, if given.
        step: Option<Box<Expr>>,
        /// Last value.
        stop: Box<Expr>,
    },
    /// `end` inside a subscript.
    End,
    /// A reduction or array comprehension with iterators: `sum(x[i] for i in 1:n)`
    /// (`func` is `sum`) or `{f(i) for i in 1:n}` (`func` is `None`).
    Reduction {
        /// The reduction function, `None` for an array constructor.
        func: Option<ComponentRef>,
        /// The expression evaluated for each combination of the iterators.
        body: Box<Expr>,
        /// The iterators, outermost first.
        iterators: Vec<ForIterator>,
    },
}
