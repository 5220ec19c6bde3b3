//! A linear pre-pass that bounds the nesting of blocks before the grammar runs.
//!
//! Contract: [`block_nesting_check`] refuses a text in which classes, `if`/`for`/`when`/
//! `while` blocks and `if` expressions are nested deeper than [`MAX_BLOCK_DEPTH`] with the
//! error the tree builder gives for them (E0102). It reads tokens only (strings and comments
//! skipped) and keeps one stack entry per open construct, so it is linear in the input. The
//! grammar would reach the same verdict, but only after building the whole deep tree, which
//! takes seconds and hundreds of megabytes for 100,000 levels.
//!
//! How it counts without parsing: an `if`, `for`, `when` or `while` that starts a statement
//! (after `;`, `equation`, `algorithm`, `loop`, or `then`/`else` of a block) opens a block
//! closed by `end if` (…). Any other `if` is an `if` expression: it takes one `then`, any
//! `elseif … then` and one `else`, and ends where its `else` branch can go no further — at
//! `,`, `;`, a closing bracket, or a `then`/`else`/`elseif` of an enclosing construct. A class
//! opens at a class keyword followed by a name that is not followed by `=` or `(` and closes
//! at `end Name`. The count never exceeds the tree builder's, so a text it refuses is one the
//! builder refuses too. (`for` in array comprehensions and reductions is not a block.)

use crate::lexer::{skip_trivia, string_end, word_end};
use crate::parser::{ParseError, MAX_BLOCK_DEPTH};
use crate::source::Span;

/// What an entry of the nesting stack is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    /// A class definition.
    Class,
    /// A statement block (`if`, `for`, `when`, `while` equation or statement), by keyword.
    Block(&'static str),
    /// An `if` expression: which part is being read.
    IfExpr(Part),
}

/// The part of an `if` expression being read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    Condition,
    Branch,
    Else,
}

const CLASS_KEYWORDS: [&str; 9] = [
    "model",
    "class",
    "package",
    "block",
    "connector",
    "record",
    "type",
    "function",
    "operator",
];

/// Refuses nesting deeper than [`MAX_BLOCK_DEPTH`] (see the module documentation).
pub(crate) fn block_nesting_check(text: &str) -> Result<(), ParseError> {
    let b = text.as_bytes();
    // each entry: what is open and the bracket level it was opened at
    let mut stack: Vec<(Open, usize)> = Vec::new();
    let mut brackets = 0usize;
    // the previous significant token, and whether a `then`/`else`/`loop` just read belongs
    // to a block (so that what follows starts a statement)
    let mut prev: &str = ";";
    let mut after_block_branch = false;
    let mut i = skip_trivia(b, 0);
    while i < b.len() {
        let start = i;
        let c = b[i];
        let token: &str = if c.is_ascii_alphabetic() || c == b'_' {
            i = word_end(b, i);
            &text[start..i]
        } else if c == b'"' {
            i = string_end(b, i).unwrap_or(b.len());
            "\""
        } else if c.is_ascii_digit() {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'.') {
                i += 1;
            }
            "0"
        } else if c == b'\'' {
            // quoted identifier
            i += 1;
            while i < b.len() && b[i] != b'\'' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i = (i + 1).min(b.len());
            "x"
        } else {
            i += text[i..].chars().next().map_or(1, char::len_utf8);
            &text[start..i]
        };
        let statement_start = matches!(prev, ";" | "equation" | "algorithm")
            || (matches!(prev, "then" | "else" | "loop") && after_block_branch);
        let mut branch_of_block = None;
        match token {
            "(" | "[" | "{" => brackets += 1,
            ")" | "]" | "}" | "," | ";" => {
                if token != "," && token != ";" {
                    close_expressions(&mut stack, brackets);
                    brackets = brackets.saturating_sub(1);
                }
                close_expressions(&mut stack, brackets);
            }
            "if" if prev == "end" => {
                close_to(&mut stack, Open::Block("if"));
            }
            "for" | "when" | "while" if prev == "end" => {
                let kw = keyword(token);
                close_to(&mut stack, Open::Block(kw));
            }
            "if" if statement_start => stack.push((Open::Block("if"), brackets)),
            "for" | "when" | "while" if statement_start => {
                stack.push((Open::Block(keyword(token)), brackets))
            }
            "if" => stack.push((Open::IfExpr(Part::Condition), brackets)),
            "then" | "elseif" | "else" => {
                // an `if` expression already in its `else` branch is complete
                while let Some((Open::IfExpr(Part::Else), _)) = stack.last() {
                    stack.pop();
                }
                match stack.last_mut() {
                    Some((Open::IfExpr(part), _)) => {
                        *part = match token {
                            "then" => Part::Branch,
                            "elseif" => Part::Condition,
                            _ => Part::Else,
                        };
                        branch_of_block = Some(false);
                    }
                    Some((Open::Block(_), _)) => branch_of_block = Some(token != "elseif"),
                    _ => {}
                }
            }
            "loop" => branch_of_block = Some(true),
            _ if prev == "end" && token != "if" => {
                // `end Name;` closes a class
                close_to(&mut stack, Open::Class);
            }
            _ if CLASS_KEYWORDS.contains(&token) && prev != "end" => {
                let j = skip_trivia(b, i);
                let name_end = word_end(b, j);
                let next = skip_trivia(b, name_end);
                let opens = name_end > j
                    && !matches!(b.get(next), Some(b'=' | b'('))
                    && !CLASS_KEYWORDS.contains(&&text[j..name_end]);
                if opens {
                    stack.push((Open::Class, brackets));
                }
            }
            _ => {}
        }
        if let Some(block) = branch_of_block {
            after_block_branch = block;
        }
        if stack.len() > MAX_BLOCK_DEPTH {
            return Err(ParseError::new(
                "E0102",
                format!(
                    "`if`/`when`/`for` blocks and classes nested too deeply (at most {MAX_BLOCK_DEPTH} levels are supported)"
                ),
                Span::new(start, start + 1),
            ));
        }
        prev = token;
        i = skip_trivia(b, i);
    }
    Ok(())
}

/// The `'static` spelling of a block keyword.
fn keyword(token: &str) -> &'static str {
    match token {
        "for" => "for",
        "when" => "when",
        _ => "while",
    }
}

/// Ends the `if` expressions opened at bracket level `level` or deeper.
fn close_expressions(stack: &mut Vec<(Open, usize)>, level: usize) {
    while let Some(&(Open::IfExpr(_), at)) = stack.last() {
        if at < level {
            break;
        }
        stack.pop();
    }
}

/// Pops up to and including the innermost entry `what` (if there is one).
fn close_to(stack: &mut Vec<(Open, usize)>, what: Open) {
    if let Some(k) = stack.iter().rposition(|(o, _)| *o == what) {
        stack.truncate(k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_ok(text: &str) -> bool {
        block_nesting_check(text).is_ok()
    }

    #[test]
    fn ordinary_models_pass() {
        let model = "package P\n  model M\n    Real x;\n    Real y = if x > 0 then 1 else if x < -1 then 2 else 3;\n  equation\n    for i in 1:3 loop\n      if i > 1 then\n        x = sum(k for k in 1:i);\n      elseif i > 2 then\n        x = 2;\n      else\n        x = (if y > 0 then y else -y);\n      end if;\n    end for;\n    when x > 1 then\n      reinit(x, 0);\n    end when;\n  end M;\n  type T = Real(unit = \"m\");\nend P;\n";
        assert!(depth_ok(model));
    }

    #[test]
    fn many_sequential_blocks_do_not_add_up() {
        let mut text = String::from("model M\n  Real x;\nequation\n");
        for _ in 0..1_000 {
            text.push_str(
                "  if time < 1 then x = 1; else x = if time > 2 then 1 else 2; end if;\n",
            );
        }
        text.push_str("end M;\n");
        for _ in 0..1_000 {
            text.push_str("model A\nend A;\n");
        }
        assert!(depth_ok(&text));
    }

    #[test]
    fn deep_if_equations_are_refused() {
        let n = 100_000;
        let text = format!(
            "model M\n  Real x;\nequation\n{}x = 1;\n{}end M;\n",
            "if time < 1 then\n".repeat(n),
            "else x = 2; end if;\n".repeat(n)
        );
        let e = block_nesting_check(&text).unwrap_err();
        assert_eq!(e.code, "E0102");
    }

    #[test]
    fn deep_if_expressions_and_classes_are_refused() {
        let text = format!(
            "model M\n  Real x = {}1{};\nend M;\n",
            "if time < 1 then ".repeat(300),
            " else 0".repeat(300)
        );
        assert!(!depth_ok(&text));
        let text = format!(
            "model M\n  Real x = {}1;\nend M;\n",
            "if time < 1 then 0 else ".repeat(300)
        );
        assert!(!depth_ok(&text));
        let text = format!("{}{}", "model A\n".repeat(300), "end A;\n".repeat(300));
        assert!(!depth_ok(&text));
    }
}
