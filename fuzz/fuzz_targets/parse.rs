//! Fuzz target: any text either parses or gives one located parse error, and rendering that
//! error never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut sources = hmcc_lang::SourceMap::new();
    let sid = sources.add("fuzz.hmc", text);
    if let Err(e) = hmcc_lang::parse(sid, text) {
        let rendered = hmcc_lang::render(&sources, &[e.to_diagnostic(sid)]);
        assert!(rendered.starts_with("fuzz.hmc:"));
    }
});
