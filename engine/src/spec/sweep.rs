//! Sweeps: parameter points declared in a pipeline file and expanded when planning.
//!
//! A sweep table may hold any of these components; when several are present their point sets are
//! combined as a cartesian product, in the order `points`, `zip`, `grid`, `random`, `lhs`:
//!
//! ```toml
//! [stages.params]
//! kind = "sweep"
//! [stages.params.sweep]
//! grid.atwood = [0.1, 0.5, 0.9]                  # a list
//! grid.g = { linspace = [0.5, 2.0, 4] }          # start, stop, count (stop included)
//! grid.seed = { range = [0, 3] }                 # start, stop[, step] (stop excluded)
//! grid.a = { geomspace = [0.01, 1.0, 3] }        # geometric spacing, stop included
//! zip = { nr = [32, 64], nz = [96, 192] }        # equal lengths, taken together
//! points = [ { mode = "a" }, { mode = "b" } ]    # explicit rows
//! random = { n = 4, seed = 1, k = { uniform = [0.0, 1.0] } }   # seeded samples
//! lhs = { n = 4, seed = 2, h = [0.0, 1.0] }      # Latin hypercube in [low, high]
//! ```
//!
//! Grid columns vary slowest first (the first column written is the outermost loop). Column
//! names may be dotted (`noise.i0`) to set a nested parameter.

use serde_json::Value as Json;

use super::error::{Source, SpecError};
use super::value::{Span, Spanned, Table, Value};

/// The largest number of points one sweep may expand to.
pub const MAX_POINTS: usize = 10_000_000;

/// A parsed sweep declaration.
#[derive(Debug, Clone)]
pub struct SweepSpec {
    /// Where the sweep table is written.
    pub span: Span,
    components: Vec<Component>,
}

#[derive(Debug, Clone)]
enum Component {
    Points(Vec<Column>),
    Zip(Vec<Column>),
    Grid(Vec<Column>),
    Random(Vec<Column>),
    Lhs(Vec<Column>),
}

/// One column of values with the span that declared it.
#[derive(Debug, Clone)]
struct Column {
    name: Spanned<String>,
    values: Vec<Json>,
}

/// An expanded sweep: named columns and rows of values.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    /// Column names, in declaration order.
    pub columns: Vec<String>,
    /// Where each column was declared (for error messages).
    pub column_spans: Vec<Span>,
    /// Rows; `rows[i][j]` is column `j` of point `i`.
    pub rows: Vec<Vec<Json>>,
}

impl Points {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    /// Point `i` as a JSON object (column → value).
    pub fn row_object(&self, i: usize) -> serde_json::Map<String, Json> {
        self.columns
            .iter()
            .cloned()
            .zip(self.rows[i].iter().cloned())
            .collect()
    }
    /// The span that declared `column`.
    pub fn column_span(&self, column: &str) -> Option<Span> {
        self.columns
            .iter()
            .position(|c| c == column)
            .map(|i| self.column_spans[i].clone())
    }
    /// The table as JSON: `{"columns": [...], "rows": [[...], ...]}`.
    pub fn to_json(&self) -> Json {
        serde_json::json!({ "columns": self.columns, "rows": self.rows })
    }
}

impl SweepSpec {
    /// Parses a sweep table.
    pub fn parse(
        src: &Source,
        table: &Table,
        span: Span,
        pipeline_seed: u64,
    ) -> Result<Self, SpecError> {
        const KEYS: [&str; 5] = ["points", "zip", "grid", "random", "lhs"];
        let mut components = Vec::new();
        for key in KEYS {
            let Some(v) = table.get(key) else { continue };
            let c = match key {
                "points" => Component::Points(parse_points(src, v)?),
                "zip" => {
                    let cols = parse_columns(src, v, "zip")?;
                    if let Some(first) = cols.first() {
                        for c in &cols[1..] {
                            if c.values.len() != first.values.len() {
                                return Err(SpecError::new(
                                    src,
                                    Some(c.name.span.clone()),
                                    format!(
                                        "zip column `{}` has {} values but `{}` has {}",
                                        c.name.value,
                                        c.values.len(),
                                        first.name.value,
                                        first.values.len()
                                    ),
                                )
                                .help("every column of a zip must have the same length"));
                            }
                        }
                    }
                    Component::Zip(cols)
                }
                "grid" => Component::Grid(parse_columns(src, v, "grid")?),
                "random" => Component::Random(parse_sampled(src, v, pipeline_seed, false)?),
                "lhs" => Component::Lhs(parse_sampled(src, v, pipeline_seed, true)?),
                _ => unreachable!("KEYS is exhaustive"),
            };
            components.push(c);
        }
        for (k, v) in table.iter() {
            if !KEYS.contains(&k.value.as_str()) {
                return Err(SpecError::new(
                    src,
                    Some(k.span.clone()),
                    format!("unknown sweep component `{}`", k.value),
                )
                .help(super::error::allowed_help(&k.value, &KEYS)));
            }
            let _ = v;
        }
        if components.is_empty() {
            return Err(
                SpecError::new(src, Some(span.clone()), "this sweep declares no points")
                    .help("give at least one of `grid`, `zip`, `points`, `random`, `lhs`"),
            );
        }
        let spec = Self { span, components };
        // Column names must be unique across components.
        let mut cols: Vec<&Column> = spec.columns().collect();
        cols.sort_by_key(|c| c.name.span.start);
        let mut seen: Vec<&Spanned<String>> = Vec::new();
        for c in cols {
            if let Some(prev) = seen.iter().find(|p| p.value == c.name.value) {
                let (l, _) = src.line_col(prev.span.start);
                return Err(SpecError::new(
                    src,
                    Some(c.name.span.clone()),
                    format!("sweep column `{}` is declared twice", c.name.value),
                )
                .help(format!("it is first declared on line {l}")));
            }
            seen.push(&c.name);
        }
        let n = spec.count();
        if n > MAX_POINTS as u128 {
            return Err(SpecError::new(
                src,
                Some(spec.span.clone()),
                format!("this sweep expands to {n} points"),
            )
            .help(format!("at most {MAX_POINTS} points per sweep")));
        }
        if n == 0 {
            return Err(SpecError::new(
                src,
                Some(spec.span.clone()),
                "this sweep expands to no points",
            )
            .help("a column with an empty list of values makes the whole product empty"));
        }
        Ok(spec)
    }

    fn columns(&self) -> impl Iterator<Item = &Column> {
        self.components.iter().flat_map(|c| match c {
            Component::Points(c)
            | Component::Zip(c)
            | Component::Grid(c)
            | Component::Random(c)
            | Component::Lhs(c) => c.iter(),
        })
    }

    /// Number of points (without expanding).
    pub fn count(&self) -> u128 {
        self.components
            .iter()
            .map(|c| component_len(c) as u128)
            .product()
    }

    /// Expands the sweep into its points.
    pub fn expand(&self) -> Points {
        let columns: Vec<String> = self.columns().map(|c| c.name.value.clone()).collect();
        let column_spans: Vec<Span> = self.columns().map(|c| c.name.span.clone()).collect();
        let lens: Vec<usize> = self.components.iter().map(component_len).collect();
        let total: usize = lens.iter().product();
        let mut rows = Vec::with_capacity(total);
        for i in 0..total {
            let mut row = Vec::with_capacity(columns.len());
            // Row-major over components: the first component varies slowest.
            let mut rem = i;
            let mut idx = vec![0usize; lens.len()];
            for (c, len) in lens.iter().enumerate().rev() {
                idx[c] = rem % len;
                rem /= len;
            }
            for (c, comp) in self.components.iter().enumerate() {
                component_row(comp, idx[c], &mut row);
            }
            rows.push(row);
        }
        Points {
            columns,
            column_spans,
            rows,
        }
    }
}

fn component_len(c: &Component) -> usize {
    match c {
        Component::Points(cols)
        | Component::Zip(cols)
        | Component::Random(cols)
        | Component::Lhs(cols) => cols.first().map_or(1, |c| c.values.len()),
        Component::Grid(cols) => cols.iter().map(|c| c.values.len()).product(),
    }
}

fn component_row(c: &Component, i: usize, row: &mut Vec<Json>) {
    match c {
        Component::Points(cols)
        | Component::Zip(cols)
        | Component::Random(cols)
        | Component::Lhs(cols) => {
            row.extend(cols.iter().map(|c| c.values[i].clone()));
        }
        Component::Grid(cols) => {
            let mut rem = i;
            let mut vals = vec![Json::Null; cols.len()];
            for (j, col) in cols.iter().enumerate().rev() {
                vals[j] = col.values[rem % col.values.len()].clone();
                rem /= col.values.len();
            }
            row.extend(vals);
        }
    }
}

fn scalar_json(src: &Source, v: &Spanned<Value>) -> Result<Json, SpecError> {
    match &v.value {
        Value::Table(_) => Err(SpecError::new(src, Some(v.span.clone()), "a sweep value must be a number, string or boolean")
            .help("a table here is only allowed as `{ linspace = [...] }`, `{ range = [...] }` or `{ geomspace = [...] }`")),
        other => Ok(other.to_json()),
    }
}

fn number(src: &Source, v: &Spanned<Value>, what: &str) -> Result<f64, SpecError> {
    match v.value {
        Value::Integer(i) => Ok(i as f64),
        Value::Float(f) => Ok(f),
        ref other => Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!("{what} must be a number, found {}", other.type_name()),
        )),
    }
}

fn table<'a>(src: &Source, v: &'a Spanned<Value>, what: &str) -> Result<&'a Table, SpecError> {
    match &v.value {
        Value::Table(t) => Ok(t),
        other => Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!("{what} must be a table, found {}", other.type_name()),
        )),
    }
}

fn parse_columns(src: &Source, v: &Spanned<Value>, what: &str) -> Result<Vec<Column>, SpecError> {
    let t = table(src, v, &format!("`{what}`"))?;
    let mut cols = Vec::new();
    for (k, val) in t.iter() {
        let values = column_values(src, k, val)?;
        cols.push(Column {
            name: k.clone(),
            values,
        });
    }
    Ok(cols)
}

fn column_values(
    src: &Source,
    key: &Spanned<String>,
    v: &Spanned<Value>,
) -> Result<Vec<Json>, SpecError> {
    match &v.value {
        Value::Array(a) => a.iter().map(|x| scalar_json(src, x)).collect(),
        Value::Table(t) => {
            let [(generator, args)] = t.entries.as_slice() else {
                return Err(SpecError::new(src, Some(v.span.clone()), format!("values of `{}` must be a list or one generator", key.value))
                    .help("generators: `{ linspace = [start, stop, n] }`, `{ geomspace = [start, stop, n] }`, `{ range = [start, stop] }` or `{ range = [start, stop, step] }`"));
            };
            let Value::Array(a) = &args.value else {
                return Err(SpecError::new(
                    src,
                    Some(args.span.clone()),
                    format!("`{}` takes an array of numbers", generator.value),
                ));
            };
            let nums = a
                .iter()
                .map(|x| number(src, x, "a generator argument"))
                .collect::<Result<Vec<_>, _>>()?;
            let ints = a.iter().all(|x| matches!(x.value, Value::Integer(_)));
            generate(src, generator, args.span.clone(), &nums, ints)
        }
        _ => Ok(vec![scalar_json(src, v)?]),
    }
}

fn generate(
    src: &Source,
    generator: &Spanned<String>,
    span: Span,
    a: &[f64],
    ints: bool,
) -> Result<Vec<Json>, SpecError> {
    let bad = |msg: &str| Err(SpecError::new(src, Some(span.clone()), msg.to_string()));
    let count = |n: f64| -> Result<usize, SpecError> {
        if n.fract() != 0.0 || !(1.0..=MAX_POINTS as f64).contains(&n) {
            Err(SpecError::new(
                src,
                Some(span.clone()),
                format!("the count must be a whole number in 1..={MAX_POINTS}, found {n}"),
            ))
        } else {
            Ok(n as usize)
        }
    };
    match generator.value.as_str() {
        "linspace" | "geomspace" => {
            let [start, stop, n] = a else {
                return bad("expected [start, stop, count]");
            };
            let n = count(*n)?;
            let geom = generator.value == "geomspace";
            if geom && (*start <= 0.0 || *stop <= 0.0) {
                return bad("geomspace needs start and stop > 0");
            }
            Ok((0..n)
                .map(|i| {
                    let f = if n == 1 {
                        0.0
                    } else {
                        i as f64 / (n - 1) as f64
                    };
                    let x = if i + 1 == n && n > 1 {
                        *stop
                    } else if geom {
                        start * (stop / start).powf(f)
                    } else {
                        start + (stop - start) * f
                    };
                    Json::from(x)
                })
                .collect())
        }
        "range" => {
            let (start, stop, step) = match a {
                [start, stop] => (*start, *stop, 1.0),
                [start, stop, step] => (*start, *stop, *step),
                _ => return bad("expected [start, stop] or [start, stop, step]"),
            };
            if step == 0.0 || (stop - start) / step < 0.0 {
                return bad("the step must be non-zero and point from start towards stop");
            }
            let n = ((stop - start) / step).ceil();
            if n > MAX_POINTS as f64 {
                return bad("this range has too many values");
            }
            Ok((0..n as usize)
                .map(|i| {
                    let x = start + step * i as f64;
                    if ints {
                        Json::from(x as i64)
                    } else {
                        Json::from(x)
                    }
                })
                .collect())
        }
        other => Err(SpecError::new(
            src,
            Some(generator.span.clone()),
            format!("unknown value generator `{other}`"),
        )
        .help(super::error::allowed_help(
            other,
            &["linspace", "geomspace", "range"],
        ))),
    }
}

fn parse_points(src: &Source, v: &Spanned<Value>) -> Result<Vec<Column>, SpecError> {
    let Value::Array(rows) = &v.value else {
        return Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!(
                "`points` must be an array of tables, found {}",
                v.value.type_name()
            ),
        ));
    };
    let mut cols: Vec<Column> = Vec::new();
    for (i, row) in rows.iter().enumerate() {
        let t = table(src, row, "each point")?;
        if i == 0 {
            for (k, x) in t.iter() {
                cols.push(Column {
                    name: k.clone(),
                    values: vec![scalar_json(src, x)?],
                });
            }
            continue;
        }
        let names: Vec<&str> = t.iter().map(|(k, _)| k.value.as_str()).collect();
        for c in &cols {
            if !names.contains(&c.name.value.as_str()) {
                return Err(SpecError::new(
                    src,
                    Some(row.span.clone()),
                    format!("point {i} does not set `{}`", c.name.value),
                )
                .help("every point must set the same keys as the first one"));
            }
        }
        for (k, x) in t.iter() {
            let Some(c) = cols.iter_mut().find(|c| c.name.value == k.value) else {
                return Err(SpecError::new(
                    src,
                    Some(k.span.clone()),
                    format!(
                        "point {i} sets `{}`, which the first point does not",
                        k.value
                    ),
                )
                .help("every point must set the same keys as the first one"));
            };
            c.values.push(scalar_json(src, x)?);
        }
    }
    if cols.is_empty() {
        return Err(SpecError::new(
            src,
            Some(v.span.clone()),
            "`points` is empty",
        ));
    }
    Ok(cols)
}

/// A tiny deterministic generator (SplitMix64): sweep sampling must not depend on any crate's
/// choice of algorithm, so that a seed means the same points forever.
struct SplitMix(u64);
impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    /// Uniform integer in [0, n).
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next()) * n as u128) >> 64) as usize
    }
}

#[derive(Debug, Clone)]
enum Dist {
    Uniform(f64, f64),
    LogUniform(f64, f64),
    Integers(i64, i64),
    Choice(Vec<Json>),
}

fn parse_sampled(
    src: &Source,
    v: &Spanned<Value>,
    pipeline_seed: u64,
    lhs: bool,
) -> Result<Vec<Column>, SpecError> {
    let what = if lhs { "lhs" } else { "random" };
    let t = table(src, v, &format!("`{what}`"))?;
    let n_v = t.get("n").ok_or_else(|| {
        SpecError::new(
            src,
            Some(v.span.clone()),
            format!("`{what}` needs `n`, the number of samples"),
        )
    })?;
    let n = match n_v.value {
        Value::Integer(n) if n >= 1 && n as usize <= MAX_POINTS => n as usize,
        _ => {
            return Err(SpecError::new(
                src,
                Some(n_v.span.clone()),
                format!("`n` must be an integer in 1..={MAX_POINTS}"),
            ));
        }
    };
    let seed = match t.get("seed") {
        None => pipeline_seed,
        Some(s) => match s.value {
            Value::Integer(x) if x >= 0 => x as u64,
            _ => {
                return Err(SpecError::new(
                    src,
                    Some(s.span.clone()),
                    "`seed` must be a non-negative integer",
                ));
            }
        },
    };
    let mut dists = Vec::new();
    for (k, x) in t.iter() {
        if k.value == "n" || k.value == "seed" {
            continue;
        }
        let d = match &x.value {
            Value::Array(a) if a.len() == 2 => Dist::Uniform(
                number(src, &a[0], "a bound")?,
                number(src, &a[1], "a bound")?,
            ),
            Value::Table(tt) if tt.entries.len() == 1 => {
                let (name, args) = &tt.entries[0];
                let Value::Array(a) = &args.value else {
                    return Err(SpecError::new(
                        src,
                        Some(args.span.clone()),
                        format!("`{}` takes an array", name.value),
                    ));
                };
                match name.value.as_str() {
                    "uniform" | "loguniform" | "integers" if a.len() == 2 => {
                        let lo = number(src, &a[0], "a bound")?;
                        let hi = number(src, &a[1], "a bound")?;
                        match name.value.as_str() {
                            "uniform" => Dist::Uniform(lo, hi),
                            "loguniform" if lo > 0.0 && hi > 0.0 => Dist::LogUniform(lo, hi),
                            "loguniform" => {
                                return Err(SpecError::new(
                                    src,
                                    Some(args.span.clone()),
                                    "loguniform bounds must be > 0",
                                ));
                            }
                            _ => Dist::Integers(lo as i64, hi as i64),
                        }
                    }
                    "choice" if !a.is_empty() => Dist::Choice(
                        a.iter()
                            .map(|x| scalar_json(src, x))
                            .collect::<Result<_, _>>()?,
                    ),
                    other => {
                        return Err(SpecError::new(src, Some(name.span.clone()), format!("unknown or malformed distribution `{other}`"))
                            .help("use `{ uniform = [low, high] }`, `{ loguniform = [low, high] }`, `{ integers = [low, high] }` (high included) or `{ choice = [a, b, ...] }`"));
                    }
                }
            }
            _ => {
                return Err(SpecError::new(src, Some(x.span.clone()), format!("`{}` needs a distribution", k.value))
                    .help("use `[low, high]` or `{ uniform = [low, high] }`, `{ loguniform = [...] }`, `{ integers = [...] }`, `{ choice = [...] }`"));
            }
        };
        if let Dist::Uniform(lo, hi) | Dist::LogUniform(lo, hi) = d
            && lo > hi
        {
            return Err(SpecError::new(
                src,
                Some(x.span.clone()),
                format!("low {lo} is above high {hi}"),
            ));
        }
        dists.push((k.clone(), d));
    }
    if dists.is_empty() {
        return Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!("`{what}` samples no parameter"),
        ));
    }
    let ndim = dists.len();
    let mut cols = Vec::with_capacity(ndim);
    for (j, (name, dist)) in dists.into_iter().enumerate() {
        // One independent stream per column, derived from the seed and the column's position.
        let mut rng = SplitMix(
            seed ^ (j as u64 + 1).wrapping_mul(0xA24B_AED4_963E_E407)
                ^ if lhs { 0x5151 } else { 0 },
        );
        let units: Vec<f64> = if lhs {
            let mut perm: Vec<usize> = (0..n).collect();
            for i in (1..n).rev() {
                let k = rng.below(i + 1);
                perm.swap(i, k);
            }
            perm.iter()
                .map(|&p| (p as f64 + rng.unit()) / n as f64)
                .collect()
        } else {
            (0..n).map(|_| rng.unit()).collect()
        };
        let values = units
            .into_iter()
            .map(|u| match &dist {
                Dist::Uniform(lo, hi) => Json::from(lo + (hi - lo) * u),
                Dist::LogUniform(lo, hi) => Json::from(lo * (hi / lo).powf(u)),
                Dist::Integers(lo, hi) => {
                    let span = (hi - lo + 1).max(1) as f64;
                    Json::from(lo + ((u * span) as i64).min(hi - lo))
                }
                Dist::Choice(c) => c[((u * c.len() as f64) as usize).min(c.len() - 1)].clone(),
            })
            .collect();
        cols.push(Column { name, values });
    }
    Ok(cols)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::value::parse_document;

    fn expand(text: &str) -> Result<Points, SpecError> {
        let src = Source::new("t.toml", text);
        let doc = parse_document(text).unwrap();
        let Value::Table(t) = &doc.value.get("sweep").unwrap().value else {
            panic!()
        };
        SweepSpec::parse(&src, t, 0..0, 7).map(|s| s.expand())
    }

    #[test]
    fn grid_is_a_product_first_column_slowest() {
        let p = expand("[sweep]\ngrid.a = [1, 2]\ngrid.b = [\"x\", \"y\", \"z\"]\n").unwrap();
        assert_eq!(p.columns, ["a", "b"]);
        assert_eq!(p.len(), 6);
        assert_eq!(p.rows[0], [Json::from(1), Json::from("x")]);
        assert_eq!(p.rows[1], [Json::from(1), Json::from("y")]);
        assert_eq!(p.rows[3], [Json::from(2), Json::from("x")]);
    }

    #[test]
    fn generators() {
        let p = expand("[sweep]\ngrid.a = { linspace = [0, 1, 5] }\n").unwrap();
        let a: Vec<f64> = p.rows.iter().map(|r| r[0].as_f64().unwrap()).collect();
        assert_eq!(a, [0.0, 0.25, 0.5, 0.75, 1.0]);
        let p = expand("[sweep]\ngrid.a = { range = [0, 6, 2] }\n").unwrap();
        assert_eq!(
            p.rows
                .iter()
                .map(|r| r[0].as_i64().unwrap())
                .collect::<Vec<_>>(),
            [0, 2, 4]
        );
        let p = expand("[sweep]\ngrid.a = { geomspace = [1, 100, 3] }\n").unwrap();
        let a: Vec<f64> = p.rows.iter().map(|r| r[0].as_f64().unwrap()).collect();
        assert!((a[1] - 10.0).abs() < 1e-12 && a[2] == 100.0);
    }

    #[test]
    fn zip_and_grid_combine_as_product() {
        let p =
            expand("[sweep]\nzip = { a = [1, 2], b = [10, 20] }\ngrid.c = [0, 1, 2]\n").unwrap();
        assert_eq!(p.len(), 6);
        assert_eq!(p.columns, ["a", "b", "c"]);
        assert_eq!(p.rows[4], [Json::from(2), Json::from(20), Json::from(1)]);
    }

    #[test]
    fn zip_lengths_must_match() {
        let e = expand("[sweep]\nzip = { a = [1, 2], b = [10] }\n").unwrap_err();
        assert!(e.message().contains("has 1 values"), "{}", e.message());
    }

    #[test]
    fn random_and_lhs_are_seeded_and_in_range() {
        let text = "[sweep]\nrandom = { n = 50, seed = 3, x = { uniform = [2.0, 3.0] } }\n";
        let p1 = expand(text).unwrap();
        assert_eq!(p1, expand(text).unwrap());
        assert!(
            p1.rows
                .iter()
                .all(|r| (2.0..3.0).contains(&r[0].as_f64().unwrap()))
        );
        let other =
            expand("[sweep]\nrandom = { n = 50, seed = 4, x = { uniform = [2.0, 3.0] } }\n")
                .unwrap();
        assert_ne!(p1.rows, other.rows);
        // Latin hypercube: exactly one sample in each of the n strata of every column.
        let p = expand("[sweep]\nlhs = { n = 20, x = [0.0, 1.0], y = [0.0, 10.0] }\n").unwrap();
        for (j, scale) in [(0, 1.0), (1, 10.0)] {
            let mut strata: Vec<usize> = p
                .rows
                .iter()
                .map(|r| (r[j].as_f64().unwrap() / scale * 20.0) as usize)
                .collect();
            strata.sort_unstable();
            assert_eq!(strata, (0..20).collect::<Vec<_>>());
        }
    }

    #[test]
    fn points_must_agree_on_keys() {
        let ok = expand("[sweep]\npoints = [{ a = 1, b = 2 }, { b = 3, a = 4 }]\n").unwrap();
        assert_eq!(ok.rows[1], [Json::from(4), Json::from(3)]);
        assert!(expand("[sweep]\npoints = [{ a = 1 }, { b = 3 }]\n").is_err());
    }

    #[test]
    fn duplicate_columns_are_rejected() {
        let e = expand("[sweep]\ngrid.a = [1]\nzip.a = [2]\n").unwrap_err();
        assert!(e.message().contains("declared twice"));
    }
}
