//! Reading a model file and running the compiler on it, for every subcommand.
//!
//! Contract: [`Session::flatten`] reads the file (an unreadable file is a usage error, exit
//! 2), builds a [`LibraryLoader`] for it (the `--lib` roots, `HMC_PATH`, the file's directory,
//! the embedded standard library) and flattens the chosen model; [`Session::compile`] also
//! lowers it to a [`DaeSystem`]. Failures come back as [`CliError::Model`] holding the
//! diagnostics rendered by [`hmcc_lang::render`], followed by any library file that existed
//! but could not be read.

use crate::error::CliError;
use crate::loader::LibraryLoader;
use hmcc_compiler::dae::DaeSystem;
use hmcc_compiler::flatten::Override;
use hmcc_compiler::lower::StructuralReport;
use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput, Failure, Flattened};
use hmcc_lang::{Diagnostic, SourceMap};
use std::path::{Path, PathBuf};

/// What every compilation of one CLI invocation shares: the library roots.
#[derive(Debug, Clone, Default)]
pub struct Session {
    /// `--lib` directories, in the order given.
    pub libs: Vec<PathBuf>,
}

/// A model compiled down to the runtime's form.
#[derive(Debug)]
pub struct Compiled {
    /// The flat model and the sources it was built from.
    pub flattened: Flattened,
    /// The index-1 system.
    pub dae: DaeSystem,
    /// What the structural stages did.
    pub report: StructuralReport,
}

impl Compiled {
    /// Prints the warnings about the initial system (defaulted start values, surplus initial
    /// conditions) to stderr.
    pub fn print_warnings(&self) {
        let w = self.report.initial_warnings();
        if !w.is_empty() {
            eprint!("{}", hmcc_lang::render(&self.flattened.sources, &w));
        }
    }
}

/// Reads a file given on the command line; failure is a usage error.
pub fn read_input(path: &Path) -> Result<String, CliError> {
    std::fs::read_to_string(path)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))
}

/// Reads a model file. A file that cannot be read is a usage error; a file that is not text
/// (invalid UTF-8, random bytes, a NUL byte) is an error in the model file (exit 1), reported
/// as `FILE:LINE:COL: error[E0101]` at the first offending byte.
pub fn read_model_text(path: &Path) -> Result<String, CliError> {
    let bytes = std::fs::read(path)
        .map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))?;
    let at = |offset: usize, what: String| {
        let before = &bytes[..offset];
        let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
        let line_start = before
            .iter()
            .rposition(|&b| b == b'\n')
            .map_or(0, |k| k + 1);
        let col = String::from_utf8_lossy(&before[line_start..])
            .chars()
            .count()
            + 1;
        CliError::Model(format!(
            "{}:{line}:{col}: error[E0101]: {what}\n  = help: a model file is UTF-8 text\n",
            path.display()
        ))
    };
    let text = String::from_utf8(bytes.clone()).map_err(|e| {
        let k = e.utf8_error().valid_up_to();
        at(
            k,
            format!("the file is not valid UTF-8 (byte 0x{:02x})", bytes[k]),
        )
    })?;
    if let Some(k) = text.find('\0') {
        return Err(at(k, "the file contains a NUL byte".to_string()));
    }
    Ok(text)
}

/// Renders diagnostics as a model error.
pub fn model_error(sources: &SourceMap, diagnostics: &[Diagnostic]) -> CliError {
    CliError::Model(hmcc_lang::render(sources, diagnostics))
}

impl Session {
    /// The loader used for the model file `file`.
    pub fn loader(&self, file: &Path) -> LibraryLoader {
        let hmc_path = std::env::var("HMC_PATH").ok();
        LibraryLoader::new(&self.libs, hmc_path.as_deref(), file.parent())
    }

    /// Reads `file` and flattens its model `model` (or its single model) with `overrides`.
    pub fn flatten(
        &self,
        file: &Path,
        model: Option<&str>,
        overrides: &[Override],
    ) -> Result<Flattened, CliError> {
        let text = read_model_text(file)?;
        let input = CompileInput {
            file_name: file.display().to_string(),
            text,
            model: model.map(str::to_string),
            overrides: overrides.to_vec(),
        };
        let mut loader = self.loader(file);
        flatten_file(&mut loader, &input).map_err(
            |Failure {
                 diagnostics,
                 sources,
             }| {
                let mut text = hmcc_lang::render(&sources, &diagnostics);
                for p in loader.problems() {
                    text.push_str(&format!("note: {p}\n"));
                }
                CliError::Model(text)
            },
        )
    }

    /// Flattens and lowers: the whole compiler.
    pub fn compile(
        &self,
        file: &Path,
        model: Option<&str>,
        overrides: &[Override],
    ) -> Result<Compiled, CliError> {
        let flattened = self.flatten(file, model, overrides)?;
        let (dae, report) =
            lower(&flattened.flat).map_err(|d| model_error(&flattened.sources, &d))?;
        Ok(Compiled {
            flattened,
            dae,
            report,
        })
    }
}
