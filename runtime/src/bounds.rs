//! The `min`/`max` attributes watched during a run, as Modelica tools do: a value outside
//! its bounds after a step is a warning (the run goes on), reported once per variable with
//! the first time and value seen. An Integer without bounds is held to the Integer range, so
//! Integer arithmetic that overflows it (done in f64) is reported too.

use crate::model::Evaluator;
use crate::result::BoundViolation;

/// The variables reported so far in one run, and their reports.
#[derive(Debug, Default)]
pub(crate) struct BoundWatch {
    reported: Vec<bool>,
    left: usize,
    /// The reports, in the order found.
    pub(crate) violations: Vec<BoundViolation>,
}

impl BoundWatch {
    /// A watch over the bounds of `ev`'s model.
    pub(crate) fn new(ev: &Evaluator) -> BoundWatch {
        let n = ev.m.bound_out.len();
        BoundWatch {
            reported: vec![false; n],
            left: n,
            violations: vec![],
        }
    }

    /// Checks every bound not yet reported at time `t`, on the values of `ev` (the main
    /// program's registers that the bounds read must be up to date).
    pub(crate) fn check(&mut self, ev: &mut Evaluator, t: f64) {
        if self.left == 0 {
            return;
        }
        let m = ev.m;
        ev.run(&m.bounds);
        for (i, &[value, lo, hi]) in m.bound_out.iter().enumerate() {
            if self.reported[i] {
                continue;
            }
            let (x, lo, hi) = (ev.reg(value), ev.reg(lo), ev.reg(hi));
            let below = x < lo;
            if below || x > hi {
                let b = &m.dae().bounds[i];
                self.reported[i] = true;
                self.left -= 1;
                self.violations.push(BoundViolation {
                    name: b.name.clone(),
                    time: t,
                    value: x,
                    below,
                    limit: if below { lo } else { hi },
                    loc: b.loc,
                });
            }
        }
    }
}
