//! Flattens and lowers one `.hmc` file with `stdlib/` as the library root, printing the flat
//! text, the reduced system and the stage counts (a debugging aid for compiler developers:
//! `cargo run -p hmcc-compiler --example lower_file -- FILE [MODEL]`).

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;

struct DirLoader(std::path::PathBuf);

impl SourceLoader for DirLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = self.0.join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (p.display().to_string(), t))
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: lower_file FILE [MODEL]");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../stdlib");
    let mut loader = DirLoader(root);
    let input = CompileInput {
        file_name: path.clone(),
        text,
        model: args.get(2).cloned(),
        overrides: vec![],
    };
    let t0 = std::time::Instant::now();
    let flat = flatten_file(&mut loader, &input);
    eprintln!("flatten: {:.3} s", t0.elapsed().as_secs_f64());
    match flat {
        Err(f) => {
            eprint!("{}", hmcc_lang::render(&f.sources, &f.diagnostics));
            std::process::exit(1);
        }
        Ok(fl) => {
            println!("{}", hmcc_compiler::pretty::flat_text(&fl.flat));
            let t1 = std::time::Instant::now();
            let lowered = lower(&fl.flat);
            eprintln!("lower: {:.3} s", t1.elapsed().as_secs_f64());
            match lowered {
                Ok((dae, rep)) => {
                    println!("{}", rep.text(&dae));
                    println!("{}", rep.stats());
                }
                Err(d) => {
                    eprint!("{}", hmcc_lang::render(&fl.sources, &d));
                    std::process::exit(1);
                }
            }
        }
    }
}
