//! Orthogonal arrays generated over GF(p) and the assignment of factors and interactions to
//! their columns.
//!
//! Contract: arrays are computed, never typed in. A `p`-level array with `k` basic factors has
//! `p^k` runs; each column is a nonzero coefficient vector `v` over GF(p) normalised so its last
//! nonzero coefficient is 1, and the level in run `r` is `1 + (v · x(r) mod p)`, where `x(r)` are
//! the base-`p` digits of `r` with the first basic factor most significant. Columns are ordered
//! by the position of the last nonzero coefficient, then by the earlier coefficients with the
//! first one varying fastest. For `p = 2` this is the Yates (standard) order: column numbers
//! read as bit patterns and the interaction of columns `a` and `b` is column `a XOR b`. For
//! `p = 3` it gives the standard Taguchi L9(3^4) and L27(3^13), whose interaction of two columns
//! occupies the two columns `u + v` and `u + 2v`. Levels and column numbers are 1-based.
//! [`Design`] places factors (explicitly or on the basic columns 1, 2, 4, 8, 16 / 1, 2, 5) and
//! refuses any assignment in which two effects share a column.

use crate::error::StudyError;
use std::collections::BTreeMap;

/// A generated orthogonal array (all columns have the same number of levels).
#[derive(Debug, Clone, PartialEq)]
pub struct OrthogonalArray {
    name: String,
    levels: u8,
    basics: u32,
    runs: usize,
    vectors: Vec<Vec<u8>>,
    data: Vec<u8>,
}

impl OrthogonalArray {
    /// Generates the `levels`-level array with `basics` basic factors (`levels` is 2 or 3).
    /// Supported: two-level with 2..=5 basic factors (L4..L32), three-level with 2..=3 (L9, L27).
    pub fn generate(levels: u8, basics: u32) -> Result<OrthogonalArray, StudyError> {
        let supported = matches!((levels, basics), (2, 2..=5) | (3, 2..=3));
        if !supported {
            return Err(StudyError::UnknownArray(format!(
                "{levels}-level with {basics} basic factors"
            )));
        }
        let p = levels as usize;
        let k = basics as usize;
        let runs = p.pow(basics);
        let mut vectors = Vec::new();
        for j in 0..k {
            for m in 0..p.pow(j as u32) {
                let mut v = vec![0u8; k];
                let mut rest = m;
                for coeff in v.iter_mut().take(j) {
                    *coeff = (rest % p) as u8;
                    rest /= p;
                }
                v[j] = 1;
                vectors.push(v);
            }
        }
        let cols = vectors.len();
        let mut data = Vec::with_capacity(runs * cols);
        for r in 0..runs {
            let digits: Vec<usize> = (0..k)
                .map(|i| (r / p.pow((k - 1 - i) as u32)) % p)
                .collect();
            for v in &vectors {
                let dot: usize = v.iter().zip(&digits).map(|(&c, &x)| c as usize * x).sum();
                data.push(1 + (dot % p) as u8);
            }
        }
        Ok(OrthogonalArray {
            name: format!("L{runs}"),
            levels,
            basics,
            runs,
            vectors,
            data,
        })
    }

    /// The array called `name`: `L4`, `L8`, `L16`, `L32`, `L9` or `L27`; the long forms
    /// `L16(2^15)` / `L16(215)` and lower case are accepted too.
    pub fn by_name(name: &str) -> Result<OrthogonalArray, StudyError> {
        let trimmed = name.trim();
        let short = trimmed
            .split('(')
            .next()
            .unwrap_or(trimmed)
            .trim()
            .to_ascii_uppercase();
        let (levels, basics) = match short.as_str() {
            "L4" => (2, 2),
            "L8" => (2, 3),
            "L16" => (2, 4),
            "L32" => (2, 5),
            "L9" => (3, 2),
            "L27" => (3, 3),
            _ => return Err(StudyError::UnknownArray(name.to_string())),
        };
        OrthogonalArray::generate(levels, basics)
    }

    /// Short name such as `L16`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Name with the column signature, such as `L16(2^15)`.
    pub fn long_name(&self) -> String {
        format!("{}({}^{})", self.name, self.levels, self.columns())
    }

    /// Number of runs (rows).
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// Number of columns.
    pub fn columns(&self) -> usize {
        self.vectors.len()
    }

    /// Number of levels of every column.
    pub fn levels(&self) -> u8 {
        self.levels
    }

    /// Level (1-based) of 1-based `column` in 0-based `row`; `None` outside the array.
    pub fn level(&self, row: usize, column: usize) -> Option<u8> {
        if row >= self.runs || column == 0 || column > self.columns() {
            return None;
        }
        Some(self.data[row * self.columns() + column - 1])
    }

    /// One row (0-based) as levels of columns 1..=n.
    pub fn row(&self, row: usize) -> &[u8] {
        let n = self.columns();
        let start = row.min(self.runs) * n;
        &self.data[start..(start + n).min(self.data.len())]
    }

    /// The basic (independent) columns, where factors are placed first: 1, 2, 4, 8, 16 for
    /// two-level arrays and 1, 2, 5 for three-level ones.
    pub fn basic_columns(&self) -> Vec<usize> {
        let p = self.levels as usize;
        (0..self.basics)
            .map(|j| (p.pow(j) - 1) / (p - 1) + 1)
            .collect()
    }

    fn column_of(&self, vector: &[u8]) -> Option<usize> {
        let p = self.levels as usize;
        let j = vector.iter().rposition(|&c| c != 0)?;
        let scale = (1..p).find(|&s| (vector[j] as usize * s) % p == 1)?;
        let normalised: Vec<usize> = vector.iter().map(|&c| (c as usize * scale) % p).collect();
        let m: usize = normalised[..j]
            .iter()
            .enumerate()
            .map(|(i, &c)| c * p.pow(i as u32))
            .sum();
        Some((p.pow(j as u32) - 1) / (p - 1) + m + 1)
    }

    /// Columns that carry the interaction of columns `a` and `b`: one column (`a XOR b`) for a
    /// two-level array, two columns (`u + v`, `u + 2v`) for a three-level one, ascending.
    pub fn interaction_columns(&self, a: usize, b: usize) -> Result<Vec<usize>, StudyError> {
        let n = self.columns();
        if a == 0 || b == 0 || a > n || b > n {
            return Err(StudyError::Assignment(format!(
                "columns {a} and {b}: {} has columns 1..={n}",
                self.name
            )));
        }
        if a == b {
            return Err(StudyError::Assignment(format!(
                "column {a} cannot interact with itself"
            )));
        }
        let p = self.levels as usize;
        let (u, v) = (&self.vectors[a - 1], &self.vectors[b - 1]);
        let mut cols = Vec::new();
        for s in 1..p {
            let w: Vec<u8> = u
                .iter()
                .zip(v)
                .map(|(&x, &y)| ((x as usize + s * y as usize) % p) as u8)
                .collect();
            if let Some(c) = self.column_of(&w) {
                cols.push(c);
            }
        }
        cols.sort_unstable();
        Ok(cols)
    }
}

/// What an effect of a design is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum EffectKind {
    /// Main effect of factor `i` (index into the design's factors).
    Factor(usize),
    /// Two-factor interaction of factors `i` and `j` (`i` declared first).
    Interaction(usize, usize),
}

/// A factor or an interaction with the columns it occupies.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Effect {
    /// `A` or `A×B`.
    pub label: String,
    /// Main effect or interaction.
    pub kind: EffectKind,
    /// 1-based columns.
    pub columns: Vec<usize>,
}

/// An array with factors and interactions assigned to its columns, checked for confounding.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    array: OrthogonalArray,
    factor_names: Vec<String>,
    factor_columns: Vec<usize>,
    effects: Vec<Effect>,
}

impl Design {
    /// Places `factors` (name, optional 1-based column) and two-factor `interactions` (pairs of
    /// factor indices) on `array`. Factors with a column keep it; the others go, in order, to
    /// the first basic column and then the first column that causes no confounding with what is
    /// placed. Fails with [`StudyError::Confounded`] when two effects would share a column.
    pub fn new(
        array: OrthogonalArray,
        factors: &[(String, Option<usize>)],
        interactions: &[(usize, usize)],
    ) -> Result<Design, StudyError> {
        let n = array.columns();
        let names: Vec<String> = factors.iter().map(|(name, _)| name.clone()).collect();
        for (i, name) in names.iter().enumerate() {
            if names[..i].contains(name) {
                return Err(StudyError::Assignment(format!(
                    "factor '{name}' is declared twice"
                )));
            }
        }
        for &(a, b) in interactions {
            if a >= names.len() || b >= names.len() || a == b {
                return Err(StudyError::Assignment(format!(
                    "interaction ({a}, {b}) does not name two different factors"
                )));
            }
        }
        let mut placed: Vec<Option<usize>> = vec![None; factors.len()];
        for (i, (name, column)) in factors.iter().enumerate() {
            if let Some(c) = *column {
                if c == 0 || c > n {
                    return Err(StudyError::Assignment(format!(
                        "factor '{name}' is on column {c}, but {} has columns 1..={n}",
                        array.name()
                    )));
                }
                placed[i] = Some(c);
            }
        }
        check(&array, &names, &placed, interactions)?;
        let mut candidates = array.basic_columns();
        candidates.extend(1..=n);
        for i in 0..factors.len() {
            if placed[i].is_some() {
                continue;
            }
            let mut found = false;
            for &c in &candidates {
                if placed.contains(&Some(c)) {
                    continue;
                }
                placed[i] = Some(c);
                if check(&array, &names, &placed, interactions).is_ok() {
                    found = true;
                    break;
                }
                placed[i] = None;
            }
            if !found {
                return Err(StudyError::Assignment(format!(
                    "no column of {} is left for factor '{}' without confounding it with another factor or a requested interaction; use a larger array",
                    array.long_name(),
                    names[i]
                )));
            }
        }
        let factor_columns: Vec<usize> = placed.iter().map(|c| c.unwrap_or(0)).collect();
        let effects = check(&array, &names, &placed, interactions)?;
        Ok(Design {
            array,
            factor_names: names,
            factor_columns,
            effects,
        })
    }

    /// The underlying array.
    pub fn array(&self) -> &OrthogonalArray {
        &self.array
    }

    /// Factor names in declaration order.
    pub fn factor_names(&self) -> &[String] {
        &self.factor_names
    }

    /// 1-based column of every factor, in declaration order.
    pub fn factor_columns(&self) -> &[usize] {
        &self.factor_columns
    }

    /// Factors first (declaration order), then interactions (declaration order).
    pub fn effects(&self) -> &[Effect] {
        &self.effects
    }

    /// The effect, if any, on 1-based `column`.
    pub fn effect_on(&self, column: usize) -> Option<&Effect> {
        self.effects.iter().find(|e| e.columns.contains(&column))
    }

    /// Label of every column: the effect on it, or `e` for an empty column.
    pub fn column_labels(&self) -> Vec<String> {
        (1..=self.array.columns())
            .map(|c| {
                self.effect_on(c)
                    .map(|e| e.label.clone())
                    .unwrap_or_else(|| "e".to_string())
            })
            .collect()
    }

    /// 1-based columns that carry no effect (available as error columns).
    pub fn empty_columns(&self) -> Vec<usize> {
        (1..=self.array.columns())
            .filter(|&c| self.effect_on(c).is_none())
            .collect()
    }

    /// Level (1-based) of factor `factor` in 0-based `row`; `None` outside the design.
    pub fn factor_level(&self, row: usize, factor: usize) -> Option<u8> {
        let column = *self.factor_columns.get(factor)?;
        self.array.level(row, column)
    }

    /// Index of the factor called `name`.
    pub fn factor_index(&self, name: &str) -> Option<usize> {
        self.factor_names.iter().position(|n| n == name)
    }
}

/// Label of the interaction of two factor names.
pub fn interaction_label(a: &str, b: &str) -> String {
    format!("{a}×{b}")
}

/// Checks the placed factors and the interactions among placed factors for shared columns and
/// returns the effects.
fn check(
    array: &OrthogonalArray,
    names: &[String],
    placed: &[Option<usize>],
    interactions: &[(usize, usize)],
) -> Result<Vec<Effect>, StudyError> {
    let mut effects = Vec::new();
    for (i, c) in placed.iter().enumerate() {
        if let Some(c) = *c {
            effects.push(Effect {
                label: names[i].clone(),
                kind: EffectKind::Factor(i),
                columns: vec![c],
            });
        }
    }
    for &(a, b) in interactions {
        if let (Some(ca), Some(cb)) = (placed[a], placed[b]) {
            if ca == cb {
                continue; // reported below as two factors on one column
            }
            effects.push(Effect {
                label: interaction_label(&names[a], &names[b]),
                kind: EffectKind::Interaction(a, b),
                columns: array.interaction_columns(ca, cb)?,
            });
        }
    }
    let mut owner: BTreeMap<usize, &str> = BTreeMap::new();
    for effect in &effects {
        for &c in &effect.columns {
            if let Some(first) = owner.get(&c) {
                return Err(StudyError::Confounded {
                    array: array.long_name(),
                    column: c,
                    first: first.to_string(),
                    second: effect.label.clone(),
                });
            }
            owner.insert(c, &effect.label);
        }
    }
    Ok(effects)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn orthogonal(a: &OrthogonalArray) -> bool {
        let p = a.levels() as usize;
        let per_pair = a.runs() / (p * p);
        for c1 in 1..=a.columns() {
            for c2 in (c1 + 1)..=a.columns() {
                let mut counts = vec![0usize; p * p];
                for r in 0..a.runs() {
                    let l1 = a.level(r, c1).unwrap_or(0) as usize - 1;
                    let l2 = a.level(r, c2).unwrap_or(0) as usize - 1;
                    counts[l1 * p + l2] += 1;
                }
                if counts.iter().any(|&n| n != per_pair) {
                    return false;
                }
            }
        }
        true
    }

    #[test]
    fn every_array_is_balanced_and_pairwise_orthogonal() {
        for (name, runs, cols) in [
            ("L4", 4, 3),
            ("L8", 8, 7),
            ("L16", 16, 15),
            ("L32", 32, 31),
            ("L9", 9, 4),
            ("L27", 27, 13),
        ] {
            let a = OrthogonalArray::by_name(name).expect("known array");
            assert_eq!((a.runs(), a.columns()), (runs, cols), "{name}");
            assert!(orthogonal(&a), "{name} not orthogonal");
        }
    }

    #[test]
    fn two_level_interaction_is_xor_and_holds_the_product_contrast() {
        let a = OrthogonalArray::by_name("L32").expect("L32");
        for c1 in 1..=31 {
            for c2 in 1..=31 {
                if c1 == c2 {
                    continue;
                }
                assert_eq!(a.interaction_columns(c1, c2), Ok(vec![c1 ^ c2]));
                for r in 0..32 {
                    let s = |c| if a.level(r, c) == Some(1) { 1i32 } else { -1 };
                    assert_eq!(s(c1) * s(c2), s(c1 ^ c2));
                }
            }
        }
    }

    #[test]
    fn three_level_interactions_follow_the_standard_l27_table() {
        let a = OrthogonalArray::by_name("L27").expect("L27");
        // Entries of the standard L27 triangular interaction table.
        for (c1, c2, want) in [
            (1, 2, vec![3, 4]),
            (1, 5, vec![6, 7]),
            (2, 5, vec![8, 11]),
            (3, 5, vec![9, 13]),
            (4, 5, vec![10, 12]),
            (1, 8, vec![9, 10]),
        ] {
            assert_eq!(a.interaction_columns(c1, c2), Ok(want), "{c1}x{c2}");
        }
        assert_eq!(a.basic_columns(), vec![1, 2, 5]);
        // Row 10 of the standard table is 2123123123123.
        assert_eq!(a.row(9), &[2, 1, 2, 3, 1, 2, 3, 1, 2, 3, 1, 2, 3]);
        let l9 = OrthogonalArray::by_name("L9").expect("L9");
        let want: [[u8; 4]; 9] = [
            [1, 1, 1, 1],
            [1, 2, 2, 2],
            [1, 3, 3, 3],
            [2, 1, 2, 3],
            [2, 2, 3, 1],
            [2, 3, 1, 2],
            [3, 1, 3, 2],
            [3, 2, 1, 3],
            [3, 3, 2, 1],
        ];
        for (r, row) in want.iter().enumerate() {
            assert_eq!(l9.row(r), row);
        }
        assert_eq!(l9.interaction_columns(1, 2), Ok(vec![3, 4]));
    }

    #[test]
    fn confounding_is_reported_with_both_effects() {
        let a = OrthogonalArray::by_name("L8").expect("L8");
        let f = |n: &str, c: Option<usize>| (n.to_string(), c);
        let err = Design::new(
            a.clone(),
            &[f("A", Some(1)), f("B", Some(2)), f("C", Some(3))],
            &[(0, 1)],
        )
        .expect_err("A×B lands on C");
        assert!(
            matches!(err, StudyError::Confounded { column: 3, .. }),
            "{err}"
        );
        let err = Design::new(a.clone(), &[f("A", Some(1)), f("B", Some(1))], &[])
            .expect_err("same column");
        assert!(
            matches!(err, StudyError::Confounded { column: 1, .. }),
            "{err}"
        );
        // Four factors with AB, AC, BC, AD need 8 columns: L8 has 7.
        let err = Design::new(
            a.clone(),
            &[f("A", None), f("B", None), f("C", None), f("D", None)],
            &[(0, 1), (0, 2), (1, 2), (0, 3)],
        )
        .expect_err("does not fit");
        assert!(err.to_string().contains("confounded") || err.to_string().contains("no column"));
        let d = Design::new(
            a,
            &[f("A", None), f("B", None), f("C", None), f("D", None)],
            &[(0, 1), (0, 2), (1, 2)],
        )
        .expect("fits");
        assert_eq!(d.factor_columns(), &[1, 2, 4, 7]);
    }
}
