//! Class table and name lookup.
//!
//! `ClassTable` holds every class of the loaded files (user files and library roots, loaded on
//! demand through a [`SourceLoader`]) and resolves dotted class names as Modelica does: the
//! enclosing scopes from the inside out (their own and inherited classes, then their imports),
//! then the top-level classes and the library roots.

use hmcc_lang::ast::{self, ClassBody, ClassDef, ElementKind, Import};
use hmcc_lang::{Diagnostic, Loc, SourceId, SourceMap};
use std::collections::HashMap;
use std::rc::Rc;

/// Supplies the text of top-level library classes by name (`Rotational` → its file).
pub trait SourceLoader {
    /// Returns `(display name, text)` of the file holding top-level class `name`, if any root has it.
    fn load(&mut self, name: &str) -> Option<(String, String)>;
}

/// Index of a class in a [`ClassTable`].
pub type ClassId = usize;

/// One class of the table.
#[derive(Debug, Clone)]
pub struct ClassEntry {
    /// The definition.
    pub def: Rc<ClassDef>,
    /// Full dotted name.
    pub full_name: String,
    /// The enclosing class.
    pub parent: Option<ClassId>,
    /// Nested classes by name.
    pub children: HashMap<String, ClassId>,
    /// The file it is in.
    pub source: SourceId,
    /// Its `extends` clauses, in order (kept apart so lookups need not scan every element).
    pub extends: Vec<ast::Extends>,
    /// Its imports, in order.
    pub imports: Vec<Import>,
}

impl ClassEntry {
    /// Location of a span inside this class's file.
    pub fn loc(&self, span: hmcc_lang::Span) -> Loc {
        Loc::new(self.source, span)
    }
}

/// Codes of resolution errors.
pub mod codes {
    /// Syntax error (from the parser).
    pub const SYNTAX: &str = "E0101";
    /// Unknown class name.
    pub const UNKNOWN_CLASS: &str = "E0201";
    /// `end` name does not match.
    pub const END_NAME: &str = "E0202";
    /// Recursive `extends`.
    pub const RECURSIVE_EXTENDS: &str = "E0203";
    /// Unknown variable.
    pub const UNKNOWN_VARIABLE: &str = "E0204";
    /// Unknown modifier.
    pub const UNKNOWN_MODIFIER: &str = "E0205";
    /// Incompatible connectors.
    pub const CONNECT: &str = "E0206";
    /// Cyclic parameter bindings.
    pub const CYCLIC_PARAMETER: &str = "E0207";
    /// A value that must be known at compile time is not.
    pub const NOT_CONSTANT: &str = "E0208";
    /// Unknown function.
    pub const UNKNOWN_FUNCTION: &str = "E0209";
    /// Wrong use of a construct (arity, type, kind).
    pub const INVALID: &str = "E0210";
    /// The model to simulate was not found or is ambiguous.
    pub const NO_MODEL: &str = "E0211";
    /// Unsupported construct.
    pub const UNSUPPORTED: &str = "E0212";
}

/// All classes known to one compilation.
pub struct ClassTable<'l> {
    /// The classes.
    pub classes: Vec<ClassEntry>,
    top: HashMap<String, ClassId>,
    loader: &'l mut dyn SourceLoader,
    tried: rustc_hash::FxHashMap<String, bool>,
    /// Source texts of every loaded file.
    pub sources: SourceMap,
    /// Errors met while loading library files.
    pub diagnostics: Vec<Diagnostic>,
    lookup_cache: rustc_hash::FxHashMap<(Option<ClassId>, bool, String), ClassId>,
    /// Classes whose bases are being searched for a member right now. A base name is never
    /// looked up among the inherited members of the class that names it, so a class met again
    /// here (`model M extends M.X; end M;`) has no inherited member to offer: the lookup ends
    /// with "no class named" instead of recursing forever.
    searching_bases: rustc_hash::FxHashSet<ClassId>,
}

/// How many base-class searches may be nested (through `extends`, imports and dotted names)
/// before a lookup gives up.
const MAX_BASE_SEARCH_DEPTH: usize = 64;

impl<'l> ClassTable<'l> {
    /// An empty table loading library classes through `loader`.
    pub fn new(loader: &'l mut dyn SourceLoader, sources: SourceMap) -> Self {
        ClassTable {
            classes: vec![],
            top: HashMap::new(),
            loader,
            tried: Default::default(),
            sources,
            diagnostics: vec![],
            lookup_cache: Default::default(),
            searching_bases: Default::default(),
        }
    }

    /// Registers a parsed file; its top-level classes shadow library classes of the same name.
    /// The file's classes are moved into the table, not copied.
    pub fn add_file(&mut self, source: SourceId, file: ast::File) -> Vec<ClassId> {
        let mut ids = vec![];
        let prefix = file.within.as_ref().map(name_text);
        for c in file.classes {
            let name = c.name.name.clone();
            let id = self.register(Rc::new(c), None, source, prefix.clone());
            self.top.insert(name, id);
            ids.push(id);
        }
        ids
    }

    fn register(
        &mut self,
        def: Rc<ClassDef>,
        parent: Option<ClassId>,
        source: SourceId,
        prefix: Option<String>,
    ) -> ClassId {
        let full_name = match (parent, prefix) {
            (Some(p), _) => format!("{}.{}", self.classes[p].full_name, def.name.name),
            (None, Some(w)) if !w.is_empty() => format!("{w}.{}", def.name.name),
            _ => def.name.name.clone(),
        };
        let id = self.classes.len();
        let (mut extends, mut imports) = (vec![], vec![]);
        if let ClassBody::Parts { elements, .. } = &def.body {
            for e in elements {
                match &e.kind {
                    ElementKind::Extends(x) => extends.push(x.clone()),
                    ElementKind::Import(i) => imports.push(i.clone()),
                    _ => {}
                }
            }
        }
        self.classes.push(ClassEntry {
            def: def.clone(),
            full_name,
            parent,
            children: HashMap::new(),
            source,
            extends,
            imports,
        });
        if let ClassBody::Parts {
            elements, end_name, ..
        } = &def.body
        {
            if end_name.name != def.name.name {
                self.diagnostics.push(
                    Diagnostic::error(
                        codes::END_NAME,
                        format!(
                            "class `{}` is closed by `end {};`",
                            def.name.name, end_name.name
                        ),
                    )
                    .with_primary(
                        Loc::new(source, end_name.span),
                        "this name must match the class name",
                    )
                    .with_secondary(Loc::new(source, def.name.span), "class opened here")
                    .with_hint(format!("write `end {};`", def.name.name)),
                );
            }
            for e in elements {
                if let ElementKind::Class(c) = &e.kind {
                    let cid = self.register(Rc::new((**c).clone()), Some(id), source, None);
                    self.classes[id].children.insert(c.name.name.clone(), cid);
                }
            }
        }
        id
    }

    /// Registers `def`, a short class written inside a modifier
    /// (`redeclare model L = A(k = 2)`), as an unnamed member of `parent`: names in it are
    /// looked up from `parent`, but no lookup in `parent` finds it.
    pub fn add_local(&mut self, def: Rc<ClassDef>, parent: ClassId) -> ClassId {
        let source = self.classes[parent].source;
        self.register(def, Some(parent), source, None)
    }

    /// A top-level class, loading it from the library roots if needed.
    pub fn top_level(&mut self, name: &str) -> Option<ClassId> {
        if let Some(id) = self.top.get(name) {
            return Some(*id);
        }
        if self.tried.contains_key(name) {
            return None;
        }
        self.tried.insert(name.to_string(), true);
        let (display, text) = self.loader.load(name)?;
        let sid = self.sources.add(display, text);
        let text = self.sources.text(sid).to_string();
        match hmcc_lang::parse(sid, &text) {
            Ok(file) => {
                self.add_file(sid, file);
                self.top.get(name).copied()
            }
            Err(e) => {
                self.diagnostics.push(e.to_diagnostic(sid));
                None
            }
        }
    }

    /// The entry of a class.
    pub fn get(&self, id: ClassId) -> &ClassEntry {
        &self.classes[id]
    }

    /// Base classes named by `extends` in `id`, resolved in `id`'s enclosing scope.
    pub fn extends_of(&mut self, id: ClassId) -> Vec<(ast::Extends, Result<ClassId, Diagnostic>)> {
        let extends = self.classes[id].extends.clone();
        let mut out = vec![];
        for x in extends {
            let r = self.lookup_name(&x.base, Some(id), true);
            out.push((x, r));
        }
        out
    }

    /// Looks up a nested class `name` as an element of `id`, including inherited classes.
    pub fn member_class(&mut self, id: ClassId, name: &str, depth: usize) -> Option<ClassId> {
        if let Some(c) = self.classes[id].children.get(name) {
            return Some(*c);
        }
        if depth > 32
            || self.searching_bases.len() >= MAX_BASE_SEARCH_DEPTH
            || !self.searching_bases.insert(id)
        {
            return None;
        }
        let mut found = None;
        for (_, base) in self.extends_of(id) {
            if let Ok(b) = base {
                if b != id {
                    if let Some(c) = self.member_class(b, name, depth + 1) {
                        found = Some(c);
                        break;
                    }
                }
            }
        }
        self.searching_bases.remove(&id);
        found
    }

    /// Resolves a dotted class name written inside class `scope` (or at top level with `None`).
    /// `from` is the class whose own body contains the reference (for imports and members).
    pub fn lookup_name(
        &mut self,
        name: &ast::Name,
        from: Option<ClassId>,
        skip_from_members: bool,
    ) -> Result<ClassId, Diagnostic> {
        let key = (from, skip_from_members, name_text(name));
        if let Some(id) = self.lookup_cache.get(&key) {
            return Ok(*id);
        }
        let r = self.lookup_uncached(name, from, skip_from_members);
        // a lookup made while some base search is cut short may differ from the full one
        if let (Ok(id), true) = (&r, self.searching_bases.is_empty()) {
            self.lookup_cache.insert(key, *id);
        }
        r
    }

    fn lookup_uncached(
        &mut self,
        name: &ast::Name,
        from: Option<ClassId>,
        skip_from_members: bool,
    ) -> Result<ClassId, Diagnostic> {
        let first = &name.parts[0].name;
        let mut found = None;
        // the class itself and its enclosing scopes (none for a name written `.A.B`)
        let mut cur = if name.global { None } else { from };
        let mut first_scope = true;
        while let Some(c) = cur {
            if !(first_scope && skip_from_members) {
                if let Some(x) = self.member_class(c, first, 0) {
                    found = Some(x);
                    break;
                }
                if self.classes[c].def.name.name == *first && self.classes[c].parent.is_none() {
                    found = Some(c);
                    break;
                }
            }
            if let Some(x) = self.import_lookup(c, first) {
                found = Some(x);
                break;
            }
            first_scope = false;
            cur = self.classes[c].parent;
        }
        if found.is_none() {
            found = self.top_level(first);
        }
        let source = from.map(|f| self.classes[f].source).unwrap_or_default();
        if found.is_none() && !name.global {
            if let Some(d) = self.broken_import(from, first) {
                return Err(d);
            }
        }
        let mut id = found.ok_or_else(|| self.unknown_class(source, name, 0, from))?;
        for (i, part) in name.parts.iter().enumerate().skip(1) {
            id = match self.member_class(id, &part.name, 0) {
                Some(x) => x,
                None => return Err(self.unknown_class(source, name, i, Some(id))),
            };
        }
        Ok(id)
    }

    /// The error of an import in `from` or its enclosing scopes that would define `first` (or,
    /// for `import P.*`, might) but names no class (`import Rotational.Componentz;` and then
    /// `Componentz.Inertia`).
    fn broken_import(&mut self, from: Option<ClassId>, first: &str) -> Option<Diagnostic> {
        let mut cur = from;
        while let Some(c) = cur {
            let imports = self.classes[c].imports.clone();
            for imp in &imports {
                let n = match imp {
                    Import::Qualified(n)
                        if n.parts.last().map(|p| p.name.as_str()) == Some(first) =>
                    {
                        n
                    }
                    Import::Renamed(alias, n) if alias.name == first => n,
                    // `first` may be meant to come from an `import P.*` whose P is missing
                    Import::Unqualified(n) => n,
                    _ => continue,
                };
                // the walk of `absolute`, stopping with an error where a part is missing
                let source = self.classes[c].source;
                let mut id = None;
                for (i, part) in n.parts.iter().enumerate() {
                    let next = match id {
                        None => self.top_level(&part.name),
                        Some(p) => self.member_class(p, &part.name, 0),
                    };
                    match next {
                        Some(x) => id = Some(x),
                        None => {
                            let d = self.unknown_class(source, n, i, id);
                            let hint = match imp {
                                Import::Unqualified(_) => format!(
                                    "`{first}` is not found, and this import, which may be meant to provide it, names no class; correct the import"
                                ),
                                _ => format!(
                                    "`{first}` comes from this import, which names no class; correct the import"
                                ),
                            };
                            return Some(d.with_hint(hint));
                        }
                    }
                }
            }
            cur = self.classes[c].parent;
        }
        None
    }

    fn import_lookup(&mut self, c: ClassId, first: &str) -> Option<ClassId> {
        let imports = self.classes[c].imports.clone();
        for imp in &imports {
            match imp {
                Import::Qualified(n) if n.parts.last().map(|p| p.name.as_str()) == Some(first) => {
                    return self.absolute(n);
                }
                Import::Renamed(alias, n) if alias.name == first => return self.absolute(n),
                Import::Unqualified(n) => {
                    if let Some(p) = self.absolute(n) {
                        if let Some(x) = self.member_class(p, first, 0) {
                            return Some(x);
                        }
                    }
                }
                _ => {}
            }
        }
        None
    }

    /// Resolves a fully qualified name from the top level.
    pub fn absolute(&mut self, n: &ast::Name) -> Option<ClassId> {
        let mut id = self.top_level(&n.parts[0].name)?;
        for p in &n.parts[1..] {
            id = self.member_class(id, &p.name, 0)?;
        }
        Some(id)
    }

    fn unknown_class(
        &mut self,
        source: SourceId,
        name: &ast::Name,
        at: usize,
        within: Option<ClassId>,
    ) -> Diagnostic {
        let part = &name.parts[at];
        let mut candidates: Vec<String> = match within {
            Some(w) if at > 0 => self.classes[w].children.keys().cloned().collect(),
            _ => {
                let mut v: Vec<String> = self.top.keys().cloned().collect();
                let mut cur = within;
                while let Some(c) = cur {
                    v.extend(self.classes[c].children.keys().cloned());
                    cur = self.classes[c].parent;
                }
                v
            }
        };
        candidates.sort();
        let shown = name_text(name);
        let msg = if at == 0 {
            format!("unknown class `{shown}`")
        } else {
            let owner: Vec<&str> = name.parts[..at].iter().map(|p| p.name.as_str()).collect();
            format!(
                "class `{}` has no class named `{}`",
                owner.join("."),
                part.name
            )
        };
        let mut d = Diagnostic::error(codes::UNKNOWN_CLASS, msg)
            .with_primary(Loc::new(source, part.span), "not found");
        if let Some(s) = closest(&part.name, candidates.iter().map(String::as_str)) {
            d = d.with_hint(format!("did you mean `{s}`?"));
        }
        if let Some(w) = within.filter(|_| at > 0) {
            if let Some(base) = self.self_extends(w) {
                d = d.with_hint(format!(
                    "`{}` extends `{base}`, which is the class itself or a class around it; \
                     write `extends .{base}` to extend the top-level class of that name",
                    self.classes[w].def.name.name
                ));
            }
        }
        d
    }

    /// The base name of an `extends` of `id` that resolves to `id` itself or to a class
    /// enclosing it (and so adds nothing).
    fn self_extends(&mut self, id: ClassId) -> Option<String> {
        // resolving the bases may fail again inside `id` and ask for this hint again
        if !self.searching_bases.insert(id) {
            return None;
        }
        let mut found = None;
        'bases: for (x, base) in self.extends_of(id) {
            let Ok(b) = base else { continue };
            let mut cur = Some(id);
            while let Some(c) = cur {
                if c == b {
                    found = Some(name_text(&x.base));
                    break 'bases;
                }
                cur = self.classes[c].parent;
            }
        }
        self.searching_bases.remove(&id);
        found
    }
}

/// The dotted text of a name (with its leading `.` when it is global).
pub fn name_text(n: &ast::Name) -> String {
    let parts = n
        .parts
        .iter()
        .map(|p| p.name.as_str())
        .collect::<Vec<_>>()
        .join(".");
    if n.global {
        format!(".{parts}")
    } else {
        parts
    }
}

/// Names longer than this (in characters) get no "did you mean" hint: a typo hint is for
/// names a person typed, and the edit distance costs the product of the two lengths.
const MAX_SUGGESTED_NAME_CHARS: usize = 64;

/// The candidate closest to `name` by edit distance, if close enough to be a likely typo.
/// Candidates whose length alone differs by more than the allowed distance are skipped
/// before any distance is computed, so the cost is bounded by the length cap.
pub fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    let name_chars = name.chars().count();
    if name_chars > MAX_SUGGESTED_NAME_CHARS {
        return None;
    }
    let lower: Vec<char> = name.to_lowercase().chars().collect();
    let mut best: Option<(usize, &str)> = None;
    for c in candidates {
        let c_chars = c.chars().count();
        if c_chars > MAX_SUGGESTED_NAME_CHARS {
            continue;
        }
        let limit = (name.len().max(c.len()) / 3).max(1);
        if name_chars.abs_diff(c_chars) > limit {
            continue;
        }
        let other: Vec<char> = c.to_lowercase().chars().collect();
        let d = edit_distance(&lower, &other);
        if d <= limit && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, c));
        }
    }
    best.map(|(_, c)| c)
}

fn edit_distance(a: &[char], b: &[char]) -> usize {
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for i in 1..=a.len() {
        cur[0] = i;
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            cur[j] = (prev[j] + 1).min(cur[j - 1] + 1).min(prev[j - 1] + cost);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

#[cfg(test)]
mod tests {
    use super::closest;

    #[test]
    fn a_typo_is_suggested() {
        let names = ["flange_a", "flange_b", "phi"];
        assert_eq!(closest("flange_c", names.into_iter()), Some("flange_a"));
        assert_eq!(closest("zzz", names.into_iter()), None);
    }

    #[test]
    fn huge_names_cost_nothing() {
        let long = "x".repeat(200_000);
        let other = "y".repeat(200_000);
        let started = std::time::Instant::now();
        assert_eq!(closest(&long, [other.as_str(), "x"].into_iter()), None);
        let near = format!("{}z", "x".repeat(60));
        assert_eq!(
            closest(&near[..61], [&near[..], &long[..]].into_iter()),
            Some(&near[..])
        );
        // a full 200k × 200k distance takes minutes; the bounded one is immediate
        assert!(started.elapsed().as_secs() < 5);
    }
}
