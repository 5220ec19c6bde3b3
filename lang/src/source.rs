//! Source files, byte spans and line/column lookup.

/// Index of a source text in a [`SourceMap`].
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Default,
    serde::Serialize,
    serde::Deserialize,
)]
pub struct SourceId(pub u32);

/// A half-open byte range `start..end` into one source text.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub struct Span {
    /// First byte.
    pub start: u32,
    /// One past the last byte.
    pub end: u32,
}

impl Span {
    /// The span `start..end`.
    pub fn new(start: usize, end: usize) -> Self {
        Span {
            start: start as u32,
            end: end as u32,
        }
    }

    /// The smallest span covering both.
    pub fn to(self, other: Span) -> Span {
        Span {
            start: self.start.min(other.start),
            end: self.end.max(other.end),
        }
    }
}

/// A span in a particular source: what diagnostics and equation origins point at.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
pub struct Loc {
    /// The source text.
    pub source: SourceId,
    /// The byte range in it.
    pub span: Span,
}

impl Loc {
    /// A location in `source` covering `span`.
    pub fn new(source: SourceId, span: Span) -> Self {
        Loc { source, span }
    }
}

/// One source text with its display name.
#[derive(Debug, Clone)]
pub struct SourceFile {
    /// Name shown in diagnostics (a path, or `<stdlib>/...` for built-in files).
    pub name: String,
    /// The full text.
    pub text: String,
    line_starts: Vec<u32>,
}

/// All source texts of one compilation.
#[derive(Debug, Clone, Default)]
pub struct SourceMap {
    files: Vec<SourceFile>,
}

impl SourceMap {
    /// An empty map.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a text and returns its id.
    pub fn add(&mut self, name: impl Into<String>, text: impl Into<String>) -> SourceId {
        let text = text.into();
        let mut line_starts = vec![0u32];
        for (i, b) in text.bytes().enumerate() {
            if b == b'\n' {
                line_starts.push(i as u32 + 1);
            }
        }
        self.files.push(SourceFile {
            name: name.into(),
            text,
            line_starts,
        });
        SourceId(self.files.len() as u32 - 1)
    }

    /// The file with this id.
    pub fn get(&self, id: SourceId) -> &SourceFile {
        &self.files[id.0 as usize]
    }

    /// Display name of a source.
    pub fn name(&self, id: SourceId) -> &str {
        &self.get(id).name
    }

    /// Text of a source.
    pub fn text(&self, id: SourceId) -> &str {
        &self.get(id).text
    }

    /// All sources with their ids.
    pub fn iter(&self) -> impl Iterator<Item = (SourceId, &SourceFile)> {
        self.files
            .iter()
            .enumerate()
            .map(|(i, f)| (SourceId(i as u32), f))
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_col(&self, id: SourceId, offset: u32) -> (usize, usize) {
        let f = self.get(id);
        let offset = offset.min(f.text.len() as u32);
        let line = match f.line_starts.binary_search(&offset) {
            Ok(i) => i,
            Err(i) => i - 1,
        };
        let start = f.line_starts[line] as usize;
        let end = (offset as usize).max(start);
        let col = f
            .text
            .get(start..end)
            .map(|s| s.chars().count())
            .unwrap_or(end - start);
        (line + 1, col + 1)
    }

    /// `FILE:LINE:COL` of a location.
    pub fn describe(&self, loc: Loc) -> String {
        let (l, c) = self.line_col(loc.source, loc.span.start);
        format!("{}:{}:{}", self.name(loc.source), l, c)
    }

    /// The source text covered by a location.
    pub fn snippet(&self, loc: Loc) -> &str {
        let t = self.text(loc.source);
        t.get(loc.span.start as usize..loc.span.end as usize)
            .unwrap_or("")
    }
}
