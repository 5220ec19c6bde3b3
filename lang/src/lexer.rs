//! Byte-level recognisers for the atomic rules of `grammar.pest`, used by the fast parser.
//!
//! Contract: each function mirrors one atomic rule (or pest's implicit `WHITESPACE`/`COMMENT`
//! skipping) exactly: given the input bytes and a position, it returns where the rule's match
//! ends, or `None` where the rule fails. They never panic and are linear in what they read.
//! Non-ASCII bytes only ever occur inside strings and comments, which are scanned byte by
//! byte: the ASCII bytes they look for never occur inside a multi-byte UTF-8 sequence.

/// `ident_char`: ASCII letters, digits and `_`.
#[inline]
pub(crate) fn is_ident_char(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// pest's implicit skip `(WHITESPACE | COMMENT)*` from `i`: blanks, form feeds, byte-order
/// marks, `//` line comments and terminated `/* */` block comments. An unterminated block
/// comment is not trivia (the grammar then fails on its `/`).
#[inline]
pub(crate) fn skip_trivia(b: &[u8], mut i: usize) -> usize {
    loop {
        match b.get(i) {
            Some(b' ' | b'\t' | b'\r' | b'\n' | 0x0c) => i += 1,
            Some(0xEF) if b.get(i + 1) == Some(&0xBB) && b.get(i + 2) == Some(&0xBF) => i += 3,
            Some(b'/') => match b.get(i + 1) {
                Some(b'/') => {
                    i += 2;
                    while i < b.len() && b[i] != b'\n' {
                        i += 1;
                    }
                }
                Some(b'*') => match b[i + 2..].windows(2).position(|w| w == b"*/") {
                    Some(k) => i += 2 + k + 2,
                    None => return i,
                },
                _ => return i,
            },
            _ => return i,
        }
    }
}

/// End of the run of identifier characters starting at `i` (`i` itself if there is none).
#[inline]
pub(crate) fn word_end(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && is_ident_char(b[i]) {
        i += 1;
    }
    i
}

/// Whether `w` is one of the reserved words of the grammar's `keyword` rule.
pub(crate) fn is_keyword(w: &[u8]) -> bool {
    matches!(
        w,
        b"algorithm"
            | b"and"
            | b"annotation"
            | b"block"
            | b"break"
            | b"class"
            | b"connect"
            | b"connector"
            | b"constant"
            | b"constrainedby"
            | b"der"
            | b"discrete"
            | b"each"
            | b"else"
            | b"elseif"
            | b"elsewhen"
            | b"encapsulated"
            | b"end"
            | b"enumeration"
            | b"equation"
            | b"expandable"
            | b"extends"
            | b"external"
            | b"false"
            | b"final"
            | b"flow"
            | b"for"
            | b"function"
            | b"if"
            | b"import"
            | b"impure"
            | b"in"
            | b"initial"
            | b"inner"
            | b"input"
            | b"loop"
            | b"model"
            | b"not"
            | b"operator"
            | b"or"
            | b"outer"
            | b"output"
            | b"package"
            | b"parameter"
            | b"partial"
            | b"protected"
            | b"public"
            | b"pure"
            | b"record"
            | b"redeclare"
            | b"replaceable"
            | b"return"
            | b"stream"
            | b"then"
            | b"true"
            | b"type"
            | b"when"
            | b"while"
            | b"within"
    )
}

/// `IDENT` at `i`: a letter or `_`, then identifier characters, and not a reserved word.
#[inline]
pub(crate) fn ident_end(b: &[u8], i: usize) -> Option<usize> {
    match b.get(i) {
        Some(&c) if c.is_ascii_alphabetic() || c == b'_' => {
            let end = word_end(b, i);
            (!is_keyword(&b[i..end])).then_some(end)
        }
        _ => None,
    }
}

/// Whether the keyword rule `K_*` for `kw` matches at `i`: `kw` not followed by an
/// identifier character.
#[inline]
pub(crate) fn keyword_at(b: &[u8], i: usize, kw: &[u8]) -> bool {
    b.get(i..i + kw.len()) == Some(kw) && !b.get(i + kw.len()).copied().is_some_and(is_ident_char)
}

/// `number` at `i`: digits, an optional fraction, an optional exponent, and then neither an
/// identifier character nor `.` followed by a digit.
pub(crate) fn number_end(b: &[u8], i: usize) -> Option<usize> {
    let digits = |mut j: usize| {
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        j
    };
    let mut j = digits(i);
    if j == i {
        return None;
    }
    if b.get(j) == Some(&b'.') {
        j = digits(j + 1);
    }
    if matches!(b.get(j), Some(b'e' | b'E')) {
        let mut k = j + 1;
        if matches!(b.get(k), Some(b'+' | b'-')) {
            k += 1;
        }
        let end = digits(k);
        if end > k {
            j = end;
        }
    }
    let next_is_ident = b.get(j).copied().is_some_and(is_ident_char);
    let dot_digit = b.get(j) == Some(&b'.') && b.get(j + 1).is_some_and(u8::is_ascii_digit);
    (!next_is_ident && !dot_digit).then_some(j)
}

/// `string` at `i`: `"`, then any characters with `\` escaping the next one, then `"`.
pub(crate) fn string_end(b: &[u8], i: usize) -> Option<usize> {
    if b.get(i) != Some(&b'"') {
        return None;
    }
    let mut j = i + 1;
    loop {
        match b.get(j)? {
            b'"' => return Some(j + 1),
            // `"\\" ~ ANY`; at the very end `\` matches neither alternative and the closing
            // quote is missing.
            b'\\' if j + 1 < b.len() => j += 2,
            b'\\' => return None,
            _ => j += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reserved words as spelled in the grammar's `keyword` rule: each alternative line
    /// is a first letter followed by the quoted rests.
    fn grammar_keywords() -> Vec<String> {
        let grammar = include_str!("grammar.pest");
        let start = grammar.find("keyword = @{").expect("keyword rule");
        let body = &grammar[start..];
        let body = &body[..body.find("\n}").expect("end of keyword rule")];
        let mut words = Vec::new();
        for line in body.lines().map(str::trim) {
            let Some(rest) = line.strip_prefix("( ").or_else(|| line.strip_prefix("| ")) else {
                continue;
            };
            let quoted: Vec<&str> = rest.split('"').skip(1).step_by(2).collect();
            let Some((first, rests)) = quoted.split_first() else {
                continue;
            };
            words.extend(rests.iter().map(|r| format!("{first}{r}")));
        }
        words
    }

    #[test]
    fn keywords_match_the_grammar() {
        let words = grammar_keywords();
        assert_eq!(words.len(), 59, "{words:?}");
        for w in &words {
            assert!(is_keyword(w.as_bytes()), "{w} is reserved in the grammar");
            assert_eq!(ident_end(w.as_bytes(), 0), None, "{w} is not an identifier");
            let longer = format!("{w}x");
            assert!(!is_keyword(longer.as_bytes()));
            assert_eq!(ident_end(longer.as_bytes(), 0), Some(longer.len()));
        }
        for w in ["ends", "End", "x", "_end", "connected", "ifx", "der2"] {
            assert!(!is_keyword(w.as_bytes()), "{w}");
        }
    }

    #[test]
    fn numbers_follow_the_grammar() {
        let end = |s: &str| number_end(s.as_bytes(), 0);
        assert_eq!(end("12"), Some(2));
        assert_eq!(end("1.5e-3 "), Some(6));
        assert_eq!(end("1."), Some(2));
        assert_eq!(end("1.e5"), Some(4));
        assert_eq!(end("1e"), None, "an exponent needs digits");
        assert_eq!(end("1e+"), None);
        assert_eq!(end("1x"), None);
        assert_eq!(end("1..2"), None);
        assert_eq!(end("1.2.3"), None);
        assert_eq!(end("1:2"), Some(1));
        assert_eq!(end("x"), None);
    }

    #[test]
    fn strings_and_trivia() {
        assert_eq!(string_end(br#""a\"b" x"#, 0), Some(6));
        assert_eq!(string_end(br#""abc"#, 0), None);
        assert_eq!(string_end(b"\"a\\", 0), None);
        assert_eq!(skip_trivia(b"  // c\n /* d */x", 0), 15);
        assert_eq!(skip_trivia(b" /* open", 0), 1);
        assert_eq!(skip_trivia("\u{FEFF} x".as_bytes(), 0), 4);
        assert_eq!(skip_trivia(b"/x", 0), 0);
    }
}
