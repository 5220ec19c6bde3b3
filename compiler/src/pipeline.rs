//! The compiler's entry points, used by the CLI: parse and flatten a file, then lower it.

use crate::dae::DaeSystem;
use crate::flat::FlatModel;
use crate::flatten::{flatten, Override};
use crate::lower::{lower_model, StructuralReport};
use crate::resolve::{codes, ClassTable, SourceLoader};
use hmcc_lang::ast::{ClassBody, ClassKind, ElementKind};
use hmcc_lang::{Diagnostic, SourceMap};

/// What to compile.
#[derive(Debug, Clone)]
pub struct CompileInput {
    /// Display name of the file (a path).
    pub file_name: String,
    /// Its text.
    pub text: String,
    /// `--model Pkg.Model`; `None`: the file's single model.
    pub model: Option<String>,
    /// `--set` values for parameters.
    pub overrides: Vec<Override>,
}

/// A compilation failure: the diagnostics and the sources they point into.
#[derive(Debug)]
pub struct Failure {
    /// Errors (and warnings).
    pub diagnostics: Vec<Diagnostic>,
    /// Sources for rendering.
    pub sources: SourceMap,
}

/// A flattened model with its sources.
#[derive(Debug)]
pub struct Flattened {
    /// The flat model.
    pub flat: FlatModel,
    /// Every source loaded.
    pub sources: SourceMap,
}

/// Parses `input`, finds the model, and flattens it. Library classes come from `loader`.
pub fn flatten_file(
    loader: &mut dyn SourceLoader,
    input: &CompileInput,
) -> Result<Flattened, Failure> {
    let mut sources = SourceMap::new();
    let sid = sources.add(input.file_name.clone(), input.text.clone());
    let file = match hmcc_lang::parse(sid, &input.text) {
        Ok(f) => f,
        Err(e) => {
            return Err(Failure {
                diagnostics: vec![e.to_diagnostic(sid)],
                sources,
            })
        }
    };
    let mut table = ClassTable::new(loader, sources);
    let tops = table.add_file(sid, file);
    let model = match &input.model {
        Some(name) => {
            let parts: Vec<hmcc_lang::ast::Ident> = name
                .split('.')
                .map(|p| hmcc_lang::ast::Ident {
                    name: p.to_string(),
                    span: Default::default(),
                })
                .collect();
            let n = hmcc_lang::ast::Name {
                global: false,
                parts,
                span: Default::default(),
            };
            match table.absolute(&n) {
                Some(id) => Some(id),
                None => {
                    table.diagnostics.push(
                        Diagnostic::error(
                            codes::NO_MODEL,
                            format!(
                                "model `{name}` not found in {} or the library",
                                input.file_name
                            ),
                        )
                        .with_hint(
                            "give the dotted name of a model class, e.g. `--model Pkg.Model`",
                        ),
                    );
                    None
                }
            }
        }
        None => {
            // the single top-level model, or the single model inside a top-level package
            let mut candidates = vec![];
            for &t in &tops {
                let def = table.get(t).def.clone();
                if matches!(def.kind, ClassKind::Model | ClassKind::Block) {
                    candidates.push(t);
                } else if let ClassBody::Parts { elements, .. } = &def.body {
                    for e in elements {
                        if let ElementKind::Class(c) = &e.kind {
                            if matches!(c.kind, ClassKind::Model) && !c.partial {
                                if let Some(id) = table.get(t).children.get(&c.name.name) {
                                    candidates.push(*id);
                                }
                            }
                        }
                    }
                }
            }
            if candidates.len() == 1 {
                Some(candidates[0])
            } else {
                let names: Vec<String> = candidates
                    .iter()
                    .map(|c| table.get(*c).full_name.clone())
                    .collect();
                let msg = if names.is_empty() {
                    format!("{} contains no model to compile", input.file_name)
                } else {
                    format!(
                        "{} contains several models: {}",
                        input.file_name,
                        names.join(", ")
                    )
                };
                table.diagnostics.push(
                    Diagnostic::error(codes::NO_MODEL, msg)
                        .with_hint("choose one with `--model NAME`"),
                );
                None
            }
        }
    };
    let Some(model) = model else {
        let d = std::mem::take(&mut table.diagnostics);
        return Err(Failure {
            diagnostics: d,
            sources: table.sources,
        });
    };
    let result = flatten(&mut table, model, &input.overrides);
    let sources = std::mem::take(&mut table.sources);
    match result {
        Ok(flat) => Ok(Flattened { flat, sources }),
        Err(diagnostics) => Err(Failure {
            diagnostics,
            sources,
        }),
    }
}

/// Reduces the index and lowers a flat model to the runtime's form.
pub fn lower(flat: &FlatModel) -> Result<(DaeSystem, StructuralReport), Vec<Diagnostic>> {
    lower_model(flat)
}
