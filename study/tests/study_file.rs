//! Study files and flags: parsing, validation messages, run plans.

use hmcc_study::study::{
    parse_factor_flag, parse_response_flag, AnalysisSpec, FactorSpec, PoolSpec, ResponseSpec,
};
use hmcc_study::{Metric, Study, StudySpec};
use std::path::Path;

fn shipped() -> Study {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/hm1_switch_l16.toml");
    Study::from_file(&path).expect("the shipped study is valid")
}

#[test]
fn shipped_study_is_the_paper_design() {
    let s = shipped();
    assert_eq!(s.name, "hm1_switch_l16");
    assert!(s.model.ends_with("models/hm1_switch.hmc"));
    assert!(s.model.starts_with(env!("CARGO_MANIFEST_DIR")));
    let cols: Vec<usize> = s.factors.iter().map(|f| f.column).collect();
    assert_eq!(cols, vec![1, 2, 4, 8]);
    assert_eq!(s.design.empty_columns(), vec![7, 11, 13, 14, 15]);
    let metrics: Vec<Metric> = s.responses.iter().map(|r| r.metric.clone()).collect();
    assert_eq!(
        metrics,
        vec![
            Metric::VelocityDrop,
            Metric::DynamicLoadCoefficient,
            Metric::ImpactStrength,
            Metric::SwitchingTime
        ]
    );
    assert_eq!(s.simulation.stop_time, Some(25.0));
    let runs = s.runs();
    assert_eq!(runs.len(), 16);
    let p = |i: usize| -> Vec<f64> { runs[i].params.iter().map(|(_, v)| *v).collect() };
    assert_eq!(runs[15].params[0].0, "tC1");
    assert_eq!(p(15), vec![20.0; 4]);
    assert_eq!(p(4), vec![19.5, 20.0, 19.5, 19.5]); // run 5 = A1 B2 C1 D1
    assert_eq!(p(0), vec![19.5; 4]);
}

fn base() -> StudySpec {
    StudySpec::from_toml(
        r#"
model = "m.hmc"
array = "L8"
[[factor]]
name = "A"
parameter = "a"
levels = [1, 2]
[[factor]]
name = "B"
parameter = "b"
levels = [1, 2]
[[response]]
name = "y"
metric = "max(w)"
"#,
    )
    .expect("parses")
}

fn err(spec: &StudySpec) -> String {
    Study::from_spec(spec)
        .expect_err("must be rejected")
        .to_string()
}

#[test]
fn validation_errors_name_the_problem() {
    let mut s = base();
    s.factors[0].levels = vec![1.0, 2.0, 3.0];
    assert!(
        err(&s).contains("factor 'A' has 3 level values"),
        "{}",
        err(&s)
    );

    let mut s = base();
    s.array = "L12".into();
    assert!(err(&s).contains("unknown orthogonal array 'L12'"));

    let mut s = base();
    s.factors[0].column = Some(1);
    s.factors[1].column = Some(2);
    s.factors.push(FactorSpec {
        name: "C".into(),
        parameter: "c".into(),
        levels: vec![1.0, 2.0],
        column: Some(3),
        unit: None,
    });
    s.interactions = vec!["AxB".into()];
    let e = err(&s);
    assert!(
        e.contains("A×B") && e.contains("column 3") && e.contains("confounded"),
        "{e}"
    );
    // Without fixed columns the automatic assignment avoids the clash (B moves to column 4).
    s.factors[1].column = None;
    let ok = Study::from_spec(&s).expect("automatic assignment fits");
    assert_eq!(ok.design.factor_columns(), &[1, 4, 3]);

    let mut s = base();
    s.interactions = vec!["A×Q".into()];
    assert!(err(&s).contains("interaction 'A×Q'"));

    let mut s = base();
    s.responses[0].metric = "peak(w)".into();
    assert!(err(&s).contains("response 'y'") && err(&s).contains("unknown function"));

    let mut s = base();
    s.responses[0].goal = Some("lower".into());
    assert!(err(&s).contains("goal 'lower'"));

    let mut s = base();
    s.repeats = Some(0);
    assert!(err(&s).contains("repeats"));

    let mut s = base();
    s.simulation.parameters.insert("a".into(), 3.0);
    assert!(err(&s).contains("both a factor and fixed"));

    let mut s = base();
    s.factors[1].parameter = "a".into();
    assert!(err(&s).contains("set by two factors"));

    let unknown =
        StudySpec::from_toml("model = 'm'\narray = 'L4'\nrepeat = 2\n").expect_err("unknown key");
    assert!(unknown.to_string().contains("repeat"), "{unknown}");
}

#[test]
fn flags_build_the_same_study_as_the_file() {
    let file = shipped();
    let spec = StudySpec {
        name: Some("hm1_switch_l16".into()),
        model: file.model.display().to_string(),
        array: "L16".into(),
        factors: [
            "A=tC1:19.5,20",
            "B=tC2:19.5,20",
            "C=tC4:19.5,20",
            "D=tC5:19.5,20",
        ]
        .iter()
        .map(|f| {
            let mut f = parse_factor_flag(f).expect("factor flag");
            f.unit = Some("s".into());
            f
        })
        .collect(),
        interactions: ["A*B", "AxC", "B×C", "A×D", "B x D", "C*D"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        responses: [
            "delta=velocity_drop:smaller",
            "gamma=dynamic_load_coefficient",
            "J=impact_strength",
            "t=switching_time:smaller",
        ]
        .iter()
        .map(|r| parse_response_flag(r).expect("response flag"))
        .collect::<Vec<ResponseSpec>>(),
        repeats: None,
        // the sections without a flag form, as the shipped file writes them
        simulation: file.simulation.clone(),
        analysis: AnalysisSpec {
            error: Some("all".into()),
            pool: Some(PoolSpec::List(
                ["A*B", "AxC", "B×C", "A×D", "B x D", "C*D"]
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
            )),
        },
        shift_quality: file.shift_quality.clone(),
        ..StudySpec::default()
    };
    let mut flags = Study::from_spec(&spec).expect("valid");
    for (r, f) in flags.responses.iter_mut().zip(&file.responses) {
        r.unit = f.unit.clone();
    }
    assert_eq!(flags, file);
}

#[test]
fn pooling_and_error_options_parse() {
    let mut s = base();
    s.interactions = vec!["A×B".into()];
    s.analysis.error = Some("pure".into());
    s.analysis.pool = Some(hmcc_study::study::PoolSpec::List(vec!["B*A".into()]));
    let st = Study::from_spec(&s).expect("valid");
    assert_eq!(st.pooling, hmcc_study::Pooling::List(vec!["A×B".into()]));
    assert_eq!(st.error_term, hmcc_study::ErrorTerm::Pure);
    s.analysis.pool = Some(hmcc_study::study::PoolSpec::Keyword("some".into()));
    assert!(err(&s).contains("analysis.pool"));
}

#[test]
fn spec_round_trips_through_toml() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/hm1_switch_l16.toml");
    let spec = StudySpec::from_toml(&std::fs::read_to_string(path).expect("file")).expect("spec");
    let text = spec.to_toml().expect("serialises");
    assert_eq!(StudySpec::from_toml(&text).expect("parses back"), spec);
}
