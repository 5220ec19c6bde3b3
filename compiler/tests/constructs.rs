//! Every construct of the language page flattens: one snapshot of the flat text per fixture
//! in `tests/data/constructs/` (the last model of each file is flattened).

use hmcc_compiler::pipeline::{flatten_file, CompileInput};
use hmcc_compiler::resolve::SourceLoader;

struct NoLibrary;

impl SourceLoader for NoLibrary {
    fn load(&mut self, _: &str) -> Option<(String, String)> {
        None
    }
}

fn last_model(text: &str) -> Option<String> {
    // `package P ... model M` → P.M for the last model declared at depth one
    let pkg = text.lines().find_map(|l| {
        l.strip_prefix("package ")
            .map(|r| r.split_whitespace().next().unwrap_or("").to_string())
    })?;
    let model = text.lines().rev().find_map(|l| {
        l.trim()
            .strip_prefix("model ")
            .map(|r| r.split_whitespace().next().unwrap_or("").to_string())
    })?;
    Some(format!("{pkg}.{model}"))
}

#[test]
fn every_construct_flattens() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/constructs");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    assert!(files.len() >= 5);
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        let input = CompileInput {
            file_name: format!("{name}.hmc"),
            text: text.clone(),
            model: last_model(&text),
            overrides: vec![],
        };
        let out = match flatten_file(&mut NoLibrary, &input) {
            Ok(fl) => {
                let (u, e) = fl.flat.balance();
                assert_eq!(u, e, "{name} is not balanced");
                hmcc_compiler::pretty::flat_text(&fl.flat)
            }
            Err(fail) => panic!(
                "{name}: {}",
                hmcc_lang::render(&fail.sources, &fail.diagnostics)
            ),
        };
        insta::assert_snapshot!(format!("construct@{name}"), out);
    }
}
