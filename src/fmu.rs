//! `hmcc fmu`: exports a model as an FMI 2.0 FMU (co-simulation, model exchange or both).
//!
//! Contract: the model is flattened, its top-level `input`s become run-time parameters (the
//! values an FMU master sets), and it is lowered and compiled once to check it. The FMU is a
//! zip holding `modelDescription.xml` (written with quick-xml from [`FmuModel::variables`]),
//! `binaries/linux64/<modelIdentifier>.so` (a copy of the prebuilt `libhmcc_fmu.so`, the same
//! for every model) and `resources/model.bin` (the lowered system and the variable table).
//! The archive is written to a temporary file and renamed, so it is complete or absent.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use hmcc_compiler::expr::Expr;
use hmcc_compiler::flat::{Causality, EquationOrigin, FlatModel, ScalarType, VarKind};
use hmcc_compiler::pipeline::lower;
use hmcc_fmu::data::{FmiCausality, FmiVariability, FmuModel, FmuVariable};
use hmcc_runtime::model::CompiledModel;
use quick_xml::events::{BytesDecl, BytesEnd, BytesStart, Event};
use quick_xml::Writer;

use crate::compile::{model_error, Session};
use crate::error::CliError;

/// Which FMI interfaces the FMU provides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmuKind {
    /// Co-simulation only.
    CoSimulation,
    /// Model exchange only.
    ModelExchange,
    /// Both.
    Both,
}

impl FmuKind {
    fn cs(self) -> bool {
        self != FmuKind::ModelExchange
    }
    fn me(self) -> bool {
        self != FmuKind::CoSimulation
    }
}

/// One `hmcc fmu` invocation.
#[derive(Debug, Clone)]
pub struct FmuRequest {
    /// The model file.
    pub file: PathBuf,
    /// The model class.
    pub model: Option<String>,
    /// The interfaces.
    pub kind: FmuKind,
    /// The FMU to write.
    pub output: PathBuf,
}

/// Environment variable naming the FMU binary to ship instead of the one next to `hmcc`.
pub const LIBRARY_ENV: &str = "HMCC_FMU_LIBRARY";

/// Runs `hmcc fmu`.
pub fn command(session: &Session, req: &FmuRequest) -> Result<(), CliError> {
    if req.output.extension().and_then(|e| e.to_str()) != Some("fmu") {
        return Err(CliError::Usage(format!(
            "{}: the output file must end in .fmu",
            req.output.display()
        )));
    }
    let library = find_library()?;
    let mut flattened = session.flatten(&req.file, req.model.as_deref(), &[])?;
    let inputs = inputs_as_parameters(&mut flattened.flat)
        .map_err(|m| CliError::Model(format!("{}: {m}", req.file.display())))?;
    let (dae, _) = lower(&flattened.flat).map_err(|d| model_error(&flattened.sources, &d))?;
    CompiledModel::new(&dae).map_err(|e| CliError::Model(e.to_string()))?;
    let model = FmuModel::new(dae, &flattened.flat, &inputs);
    let xml = model_description(&model, req.kind)
        .map_err(|e| CliError::Model(format!("cannot write modelDescription.xml: {e}")))?;
    let so = std::fs::read(&library).map_err(|e| {
        CliError::Model(format!(
            "cannot read the FMU binary {}: {e}",
            library.display()
        ))
    })?;
    write_zip(&req.output, &model, &xml, &so)
        .map_err(|e| CliError::Model(format!("cannot write {}: {e}", req.output.display())))?;
    eprintln!(
        "wrote {} ({} variables, {} states, {} event indicators; {})",
        req.output.display(),
        model.variables.len(),
        model.states.len(),
        model.event_indicators,
        match req.kind {
            FmuKind::CoSimulation => "co-simulation",
            FmuKind::ModelExchange => "model exchange",
            FmuKind::Both => "co-simulation and model exchange",
        }
    );
    Ok(())
}

/// The prebuilt FMU binary: `$HMCC_FMU_LIBRARY`, else the newer of `libhmcc_fmu.so` next to
/// the running `hmcc` and in its `deps/` directory (cargo builds it there as a dependency of
/// `hmcc` and copies it up only when the `hmcc-fmu` package itself is built).
fn find_library() -> Result<PathBuf, CliError> {
    if let Some(p) = std::env::var_os(LIBRARY_ENV).filter(|p| !p.is_empty()) {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe()
        .map_err(|e| CliError::Model(format!("cannot locate the hmcc binary: {e}")))?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let candidates = [
        dir.join("libhmcc_fmu.so"),
        dir.join("deps").join("libhmcc_fmu.so"),
    ];
    let modified = |p: &PathBuf| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    candidates
        .iter()
        .filter(|p| p.is_file())
        .max_by_key(|p| modified(p))
        .cloned()
        .ok_or_else(|| {
        CliError::Model(format!(
            "the FMU binary libhmcc_fmu.so is not next to {} (build the workspace with `cargo build`, or set {LIBRARY_ENV})",
            exe.display()
        ))
    })
}

/// Turns the top-level inputs of `flat` into parameters (their start or constant binding is
/// the value until a master sets them) and removes their binding equations. Returns their names.
pub fn inputs_as_parameters(flat: &mut FlatModel) -> Result<Vec<String>, String> {
    let mut names = Vec::new();
    for (name, v) in flat.variables.iter_mut() {
        if v.causality != Some(Causality::Input) || v.kind == VarKind::Parameter {
            continue;
        }
        let constant = |e: &Option<Expr>| match e {
            Some(Expr::Const(x)) => Some(Some(*x)),
            None => Some(None),
            Some(_) => None,
        };
        let Some(binding) = constant(&v.binding) else {
            return Err(format!(
                "input `{name}` has a binding that is not a constant; an FMU input is set by the master: give it a constant value or a start value"
            ));
        };
        let start = constant(&v.start).flatten();
        let value = binding.or(start).unwrap_or(0.0);
        v.kind = VarKind::Parameter;
        v.binding = Some(Expr::Const(value));
        v.value = Some(value);
        names.push(name.clone());
    }
    flat.equations
        .retain(|e| !matches!(&e.origin, EquationOrigin::Binding(n) if names.contains(n)));
    Ok(names)
}

fn causality_name(c: FmiCausality) -> &'static str {
    match c {
        FmiCausality::Parameter => "parameter",
        FmiCausality::CalculatedParameter => "calculatedParameter",
        FmiCausality::Input => "input",
        FmiCausality::Output => "output",
        FmiCausality::Local => "local",
    }
}

fn variability_name(v: FmiVariability) -> &'static str {
    match v {
        FmiVariability::Constant => "constant",
        FmiVariability::Fixed => "fixed",
        FmiVariability::Tunable => "tunable",
        FmiVariability::Discrete => "discrete",
        FmiVariability::Continuous => "continuous",
    }
}

/// The `initial` attribute of a variable (`None`: not given, as for inputs).
fn initial(v: &FmuVariable) -> Option<&'static str> {
    match v.causality {
        FmiCausality::Input => None,
        FmiCausality::Parameter => Some("exact"),
        _ if v.variability == FmiVariability::Constant => Some("exact"),
        _ => Some("calculated"),
    }
}

/// A number as XML text that reads back to the same value.
fn number(x: f64, ty: ScalarType) -> String {
    match ty {
        ScalarType::Real => format!("{x:?}"),
        ScalarType::Integer => format!("{}", x.round() as i64),
        ScalarType::Boolean => (if x != 0.0 { "true" } else { "false" }).to_string(),
    }
}

/// One row of `ModelVariables`: a name with its variable (aliases repeat the reference).
struct Row<'a> {
    name: &'a str,
    vr: usize,
    var: &'a FmuVariable,
    alias: bool,
}

fn rows(model: &FmuModel) -> Vec<Row<'_>> {
    let mut rows = Vec::new();
    for (vr, v) in model.variables.iter().enumerate() {
        rows.push(Row {
            name: &v.name,
            vr,
            var: v,
            alias: false,
        });
        for a in &v.aliases {
            rows.push(Row {
                name: a,
                vr,
                var: v,
                alias: true,
            });
        }
    }
    rows
}

type XmlResult = Result<(), Box<dyn std::error::Error>>;

fn empty(w: &mut Writer<Vec<u8>>, name: &str, attrs: &[(&str, String)]) -> XmlResult {
    let mut e = BytesStart::new(name);
    for (k, v) in attrs {
        e.push_attribute((*k, v.as_str()));
    }
    w.write_event(Event::Empty(e))?;
    Ok(())
}

fn start(w: &mut Writer<Vec<u8>>, name: &str, attrs: &[(&str, String)]) -> XmlResult {
    let mut e = BytesStart::new(name);
    for (k, v) in attrs {
        e.push_attribute((*k, v.as_str()));
    }
    w.write_event(Event::Start(e))?;
    Ok(())
}

fn end(w: &mut Writer<Vec<u8>>, name: &str) -> XmlResult {
    w.write_event(Event::End(BytesEnd::new(name)))?;
    Ok(())
}

/// `modelDescription.xml` of `model`.
pub fn model_description(
    model: &FmuModel,
    kind: FmuKind,
) -> Result<Vec<u8>, Box<dyn std::error::Error>> {
    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    let rows = rows(model);
    let attrs = vec![
        ("fmiVersion", "2.0".to_string()),
        ("modelName", model.dae.name.clone()),
        ("guid", model.guid.clone()),
        (
            "generationTool",
            format!("hmcc {}", env!("CARGO_PKG_VERSION")),
        ),
        ("variableNamingConvention", "structured".to_string()),
        (
            "numberOfEventIndicators",
            model.event_indicators.to_string(),
        ),
    ];
    start(&mut w, "fmiModelDescription", &attrs)?;
    let common = [
        ("modelIdentifier", model.identifier.clone()),
        ("canNotUseMemoryManagementFunctions", "true".to_string()),
        ("canGetAndSetFMUstate", "true".to_string()),
        ("canSerializeFMUstate", "false".to_string()),
        ("providesDirectionalDerivative", "false".to_string()),
    ];
    if kind.me() {
        empty(&mut w, "ModelExchange", &common)?;
    }
    if kind.cs() {
        let mut a = common.to_vec();
        a.push(("canHandleVariableCommunicationStepSize", "true".to_string()));
        a.push(("canInterpolateInputs", "false".to_string()));
        a.push(("maxOutputDerivativeOrder", "0".to_string()));
        empty(&mut w, "CoSimulation", &a)?;
    }
    let mut units: Vec<&str> = model
        .variables
        .iter()
        .filter_map(|v| v.unit.as_deref())
        .collect();
    units.sort_unstable();
    units.dedup();
    if !units.is_empty() {
        start(&mut w, "UnitDefinitions", &[])?;
        for u in units {
            empty(&mut w, "Unit", &[("name", u.to_string())])?;
        }
        end(&mut w, "UnitDefinitions")?;
    }
    let e = model.dae.experiment;
    let mut exp = Vec::new();
    if let Some(t) = e.start_time {
        exp.push(("startTime", format!("{t:?}")));
    }
    if let Some(t) = e.stop_time {
        exp.push(("stopTime", format!("{t:?}")));
    }
    if let Some(t) = e.tolerance {
        exp.push(("tolerance", format!("{t:?}")));
    }
    if let Some(t) = e.interval {
        exp.push(("stepSize", format!("{t:?}")));
    }
    if !exp.is_empty() {
        empty(&mut w, "DefaultExperiment", &exp)?;
    }
    start(&mut w, "ModelVariables", &[])?;
    // 1-based row index of each value reference's first name.
    let mut index_of_vr = vec![0usize; model.variables.len()];
    for (i, r) in rows.iter().enumerate() {
        if !r.alias {
            index_of_vr[r.vr] = i + 1;
        }
    }
    for r in &rows {
        let v = r.var;
        let (causality, variability) = if r.alias {
            let variability = match v.variability {
                FmiVariability::Fixed => FmiVariability::Fixed,
                FmiVariability::Tunable => FmiVariability::Tunable,
                FmiVariability::Constant => FmiVariability::Constant,
                _ => continuous_or_discrete(v.ty),
            };
            (FmiCausality::Local, variability)
        } else {
            (v.causality, v.variability)
        };
        let mut a = vec![
            ("name", r.name.to_string()),
            ("valueReference", r.vr.to_string()),
        ];
        let description = if r.alias { None } else { v.description.clone() };
        if let Some(d) = description {
            a.push(("description", d));
        }
        a.push(("causality", causality_name(causality).to_string()));
        a.push(("variability", variability_name(variability).to_string()));
        let shown = FmuVariable {
            causality,
            variability,
            ..v.clone()
        };
        if let Some(i) = initial(&shown) {
            a.push(("initial", i.to_string()));
        }
        start(&mut w, "ScalarVariable", &a)?;
        let mut t = Vec::new();
        if let (Some(u), ScalarType::Real) = (&v.unit, v.ty) {
            t.push(("unit", u.clone()));
        }
        let with_start = !r.alias || v.variability == FmiVariability::Constant;
        if let (Some(s), true) = (v.start, with_start) {
            t.push(("start", number(s, v.ty)));
        }
        if let Some(state) = v.derivative_of {
            t.push(("derivative", index_of_vr[state].to_string()));
        }
        let ty = match v.ty {
            ScalarType::Real => "Real",
            ScalarType::Integer => "Integer",
            ScalarType::Boolean => "Boolean",
        };
        empty(&mut w, ty, &t)?;
        end(&mut w, "ScalarVariable")?;
    }
    end(&mut w, "ModelVariables")?;
    start(&mut w, "ModelStructure", &[])?;
    let outputs: Vec<usize> = (0..model.variables.len())
        .filter(|&k| model.variables[k].causality == FmiCausality::Output)
        .map(|k| index_of_vr[k])
        .collect();
    let derivatives: Vec<usize> = (0..model.variables.len())
        .filter(|&k| model.variables[k].derivative_of.is_some())
        .map(|k| index_of_vr[k])
        .collect();
    let mut initial_unknowns: Vec<usize> = (0..model.variables.len())
        .filter(|&k| {
            let v = &model.variables[k];
            v.causality == FmiCausality::Output
                || v.causality == FmiCausality::CalculatedParameter
                || v.derivative_of.is_some()
                || v.is_state
        })
        .map(|k| index_of_vr[k])
        .collect();
    initial_unknowns.sort_unstable();
    for (section, list) in [
        ("Outputs", &outputs),
        ("Derivatives", &derivatives),
        ("InitialUnknowns", &initial_unknowns),
    ] {
        if list.is_empty() {
            continue;
        }
        start(&mut w, section, &[])?;
        for i in list {
            empty(&mut w, "Unknown", &[("index", i.to_string())])?;
        }
        end(&mut w, section)?;
    }
    end(&mut w, "ModelStructure")?;
    end(&mut w, "fmiModelDescription")?;
    let mut out = w.into_inner();
    out.push(b'\n');
    Ok(out)
}

/// `continuous` for Real, `discrete` for Integer and Boolean.
fn continuous_or_discrete(ty: ScalarType) -> FmiVariability {
    match ty {
        ScalarType::Real => FmiVariability::Continuous,
        _ => FmiVariability::Discrete,
    }
}

fn write_zip(path: &Path, model: &FmuModel, xml: &[u8], so: &[u8]) -> std::io::Result<()> {
    use zip::write::SimpleFileOptions;
    use zip::CompressionMethod;
    let tmp = tempfile_path(path);
    let result = (|| {
        let file = std::fs::File::create(&tmp)?;
        let mut zip = zip::ZipWriter::new(std::io::BufWriter::new(file));
        let deflate = SimpleFileOptions::default().compression_method(CompressionMethod::Deflated);
        // The binary is stored: deflating megabytes of machine code on every export costs
        // more time than the few megabytes it would save.
        let stored = SimpleFileOptions::default()
            .compression_method(CompressionMethod::Stored)
            .unix_permissions(0o755);
        zip.start_file("modelDescription.xml", deflate)?;
        zip.write_all(xml)?;
        zip.start_file(format!("binaries/linux64/{}.so", model.identifier), stored)?;
        zip.write_all(so)?;
        zip.start_file("resources/model.bin", deflate)?;
        zip.write_all(&model.to_bytes())?;
        zip.finish()?
            .into_inner()
            .map_err(|e| e.into_error())?
            .sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn tempfile_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}
