//! Finite ranges of data, with the degenerate cases (no finite value, a constant) resolved.

/// Extremes of the finite values of some data, and how many values were not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Finite {
    /// Smallest finite value (`+inf` when there is none).
    pub min: f64,
    /// Largest finite value (`-inf` when there is none).
    pub max: f64,
    /// Number of NaN or infinite values.
    pub non_finite: usize,
}

impl Finite {
    pub fn of(values: impl IntoIterator<Item = f64>) -> Self {
        let mut f = Self {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            non_finite: 0,
        };
        for v in values {
            f.add(v);
        }
        f
    }

    pub fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.min = self.min.min(v);
            self.max = self.max.max(v);
        } else {
            self.non_finite += 1;
        }
    }

    pub fn merge(self, o: Self) -> Self {
        Self {
            min: self.min.min(o.min),
            max: self.max.max(o.max),
            non_finite: self.non_finite + o.non_finite,
        }
    }

    pub fn any(&self) -> bool {
        self.min <= self.max
    }

    /// `[min, max]`, or a range around the value of constant data, or `[0, 1]` with no data; the
    /// second element says which degenerate case applied.
    pub fn span(&self) -> ((f64, f64), Option<Degenerate>) {
        if !self.any() {
            ((0.0, 1.0), Some(Degenerate::NoFiniteValue))
        } else if self.max > self.min {
            ((self.min, self.max), None)
        } else {
            (around(self.min), Some(Degenerate::Constant(self.min)))
        }
    }

    /// `[-m, m]` with `m` the largest finite magnitude (`[-1, 1]` when that is 0).
    pub fn symmetric(&self) -> ((f64, f64), Option<Degenerate>) {
        if !self.any() {
            return ((-1.0, 1.0), Some(Degenerate::NoFiniteValue));
        }
        let m = self.min.abs().max(self.max.abs());
        if m > 0.0 {
            ((-m, m), None)
        } else {
            ((-1.0, 1.0), Some(Degenerate::Constant(0.0)))
        }
    }
}

/// Why a range is not simply `[min, max]` of the data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Degenerate {
    NoFiniteValue,
    Constant(f64),
}

/// A range around a single value `c`: ±5 % of it, or ±1 around 0.
fn around(c: f64) -> (f64, f64) {
    let d = if c == 0.0 { 1.0 } else { 0.05 * c.abs() };
    (c - d, c + d)
}

/// `[lo, hi]` widened by `frac` of its length on each side.
pub(crate) fn pad((lo, hi): (f64, f64), frac: f64) -> (f64, f64) {
    let d = (hi - lo) * frac;
    (lo - d, hi + d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degenerate_data_get_a_usable_range() {
        let nan = Finite::of([f64::NAN, f64::INFINITY]);
        assert_eq!(nan.non_finite, 2);
        assert_eq!(nan.span(), ((0.0, 1.0), Some(Degenerate::NoFiniteValue)));
        let c = Finite::of([2.0, 2.0, f64::NAN]);
        let ((lo, hi), why) = c.span();
        assert!(lo < 2.0 && hi > 2.0 && why == Some(Degenerate::Constant(2.0)));
        assert_eq!(Finite::of([0.0]).symmetric().0, (-1.0, 1.0));
        assert_eq!(Finite::of([-3.0, 1.0]).symmetric(), ((-3.0, 3.0), None));
        assert_eq!(Finite::of([-3.0, 1.0]).span(), ((-3.0, 1.0), None));
    }
}
