//! Fuzz target: any text is parsed, resolved against the standard library, flattened and
//! lowered without a panic; every failure is a list of diagnostics that renders.
#![no_main]

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use libfuzzer_sys::fuzz_target;

/// The standard library of the repository, read from `stdlib/`.
struct StdlibLoader;

impl SourceLoader for StdlibLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../stdlib");
        let text = std::fs::read_to_string(format!("{dir}/{name}.hmc")).ok()?;
        Some((format!("<stdlib>/{name}.hmc"), text))
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let input = CompileInput {
        file_name: "fuzz.hmc".to_string(),
        text: text.to_string(),
        model: None,
        overrides: vec![],
    };
    match flatten_file(&mut StdlibLoader, &input) {
        Ok(f) => {
            if let Err(d) = lower(&f.flat) {
                let _ = hmcc_lang::render(&f.sources, &d);
            }
        }
        Err(f) => {
            let _ = hmcc_lang::render(&f.sources, &f.diagnostics);
        }
    }
});
