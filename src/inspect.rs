//! `hmcc check` and `hmcc flatten`: compile a model and print what the compiler made of it.
//!
//! Contract: `check` runs the whole compiler (flatten and lower) and prints one line,
//! `FILE: ok — N variables, M equations, S states`, where N counts the flat model's unknowns
//! (continuous and discrete variables), M its equations (a variable assigned in `when`
//! clauses counts as one equation) and S the states IDA integrates;
//! `--stats` adds the structural report's counts. `flatten` prints the canonical flat model
//! (`--stage flat`, text or JSON) or the reduced system (`--stage reduced`, which needs the
//! whole compiler). Everything goes to stdout; errors are returned to `main`.

use crate::compile::Session;
use crate::error::CliError;
use hmcc_compiler::flat::{FlatModel, VarKind, WhenStatement};
use hmcc_compiler::pretty::{flat_json, flat_text};
use std::collections::BTreeSet;
use std::path::Path;

/// Number of unknowns of a flat model: its continuous and discrete variables.
pub fn unknown_count(flat: &FlatModel) -> usize {
    flat.variables
        .values()
        .filter(|v| matches!(v.kind, VarKind::Continuous | VarKind::Discrete))
        .count()
}

/// Number of equations of a flat model: its equations plus one per variable assigned in
/// `when` clauses (each such variable is defined by its clause).
pub fn equation_count(flat: &FlatModel) -> usize {
    let assigned: BTreeSet<usize> = flat
        .when_clauses
        .iter()
        .flat_map(|w| &w.branches)
        .flat_map(|b| &b.statements)
        .filter_map(|s| match s {
            WhenStatement::Assign { var, .. } => Some(*var),
            _ => None,
        })
        .collect();
    flat.equations.len() + assigned.len()
}

/// `hmcc check FILE [--model NAME] [--stats]`.
pub fn check(
    session: &Session,
    file: &Path,
    model: Option<&str>,
    stats: bool,
) -> Result<(), CliError> {
    let c = session.compile(file, model, &[])?;
    c.print_warnings();
    // the placeholder state of a model without states is not one of its states
    let states = c
        .dae
        .unknowns
        .iter()
        .filter(|u| {
            u.differential && c.dae.variables[u.var].name != hmcc_compiler::dae::DUMMY_STATE
        })
        .count();
    println!(
        "{}: ok — {} variables, {} equations, {} states",
        file.display(),
        unknown_count(&c.flattened.flat),
        equation_count(&c.flattened.flat),
        states
    );
    if stats {
        print!("{}", with_newline(c.report.stats()));
    }
    Ok(())
}

/// `hmcc flatten FILE [--model NAME] [--format text|json] [--stage flat|reduced]`.
pub fn flatten(
    session: &Session,
    file: &Path,
    model: Option<&str>,
    json: bool,
    reduced: bool,
) -> Result<(), CliError> {
    let text = if reduced {
        let c = session.compile(file, model, &[])?;
        if json {
            pretty_json(&c.report.json(&c.dae))?
        } else {
            c.report.text(&c.dae)
        }
    } else {
        let f = session.flatten(file, model, &[])?;
        if json {
            pretty_json(&flat_json(&f.flat, &f.sources))?
        } else {
            flat_text(&f.flat)
        }
    };
    print!("{}", with_newline(text));
    Ok(())
}

fn pretty_json(v: &serde_json::Value) -> Result<String, CliError> {
    serde_json::to_string_pretty(v).map_err(|e| CliError::Model(format!("cannot print JSON: {e}")))
}

fn with_newline(mut s: String) -> String {
    if !s.ends_with('\n') {
        s.push('\n');
    }
    s
}
