//! An owned TOML tree that keeps the byte span of every key and value, so that any error found
//! after parsing — a wrong type, an unknown key, a value out of range — can point at its source.

use std::ops::Range;

use toml::de::{DeTable, DeValue};

/// A byte range in the pipeline file.
pub type Span = Range<usize>;

/// A value with the byte span it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Spanned<T> {
    /// The value.
    pub value: T,
    /// Where it is written.
    pub span: Span,
}

impl<T> Spanned<T> {
    /// Pairs a value with its span.
    pub fn new(value: T, span: Span) -> Self {
        Self { value, span }
    }
}

/// A TOML value with spans.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A string.
    String(String),
    /// An integer.
    Integer(i64),
    /// A float.
    Float(f64),
    /// A boolean.
    Boolean(bool),
    /// A date-time, kept as written.
    Datetime(String),
    /// An array.
    Array(Vec<Spanned<Value>>),
    /// A table.
    Table(Table),
}

/// A table: entries in the order they are written.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Keys (with their spans) and values.
    pub entries: Vec<(Spanned<String>, Spanned<Value>)>,
}

impl Table {
    /// The entry for `key`, if present.
    pub fn get(&self, key: &str) -> Option<&Spanned<Value>> {
        self.entries
            .iter()
            .find(|(k, _)| k.value == key)
            .map(|(_, v)| v)
    }
    /// The key's own span, if present.
    pub fn key_span(&self, key: &str) -> Option<Span> {
        self.entries
            .iter()
            .find(|(k, _)| k.value == key)
            .map(|(k, _)| k.span.clone())
    }
    /// Iterates over the entries.
    pub fn iter(&self) -> impl Iterator<Item = (&Spanned<String>, &Spanned<Value>)> {
        self.entries.iter().map(|(k, v)| (k, v))
    }
}

impl Value {
    /// The TOML type name, for messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::String(_) => "a string",
            Value::Integer(_) => "an integer",
            Value::Float(_) => "a float",
            Value::Boolean(_) => "a boolean",
            Value::Datetime(_) => "a date-time",
            Value::Array(_) => "an array",
            Value::Table(_) => "a table",
        }
    }

    /// Converts to JSON, the form typed stage configurations are deserialised from.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Value::String(s) | Value::Datetime(s) => serde_json::Value::String(s.clone()),
            Value::Integer(i) => serde_json::Value::from(*i),
            Value::Float(f) => serde_json::Number::from_f64(*f)
                .map(serde_json::Value::Number)
                .unwrap_or(serde_json::Value::Null),
            Value::Boolean(b) => serde_json::Value::Bool(*b),
            Value::Array(a) => {
                serde_json::Value::Array(a.iter().map(|v| v.value.to_json()).collect())
            }
            Value::Table(t) => serde_json::Value::Object(
                t.entries
                    .iter()
                    .map(|(k, v)| (k.value.clone(), v.value.to_json()))
                    .collect(),
            ),
        }
    }

    /// Finds the span of the value at a path of object keys / array indices below this value.
    pub fn find<'a>(&'a self, path: &[PathSegment]) -> Option<(&'a Value, Option<Span>)> {
        let mut cur = self;
        let mut span = None;
        for seg in path {
            match (seg, cur) {
                (PathSegment::Key(k), Value::Table(t)) => {
                    let v = t.get(k)?;
                    span = Some(v.span.clone());
                    cur = &v.value;
                }
                (PathSegment::Index(i), Value::Array(a)) => {
                    let v = a.get(*i)?;
                    span = Some(v.span.clone());
                    cur = &v.value;
                }
                _ => return None,
            }
        }
        Some((cur, span))
    }
}

/// One step of a path into a value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathSegment {
    /// A table key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// A syntax error, a non-finite float or an integer literal that does not fit.
#[derive(Debug)]
pub struct ParseError {
    /// Whether the text is not TOML at all (rather than TOML that sdt cannot accept).
    pub syntax: bool,
    /// Where.
    pub span: Span,
    /// What is wrong.
    pub message: String,
}

/// Parses TOML text into a spanned tree.
pub fn parse_document(text: &str) -> Result<Spanned<Table>, ParseError> {
    let doc = DeTable::parse(text).map_err(|e| ParseError {
        syntax: true,
        span: e.span().unwrap_or(0..0),
        message: e.message().trim().to_string(),
    })?;
    let span = doc.span();
    let table = doc.into_inner();
    let mut errors = Vec::new();
    let t = convert_table(&table, &mut errors);
    match errors.into_iter().next() {
        Some(e) => Err(e),
        None => Ok(Spanned::new(t, span)),
    }
}

fn convert_table(t: &DeTable<'_>, errors: &mut Vec<ParseError>) -> Table {
    let mut entries = Vec::with_capacity(t.len());
    for (k, v) in t.iter() {
        let key = Spanned::new(k.get_ref().to_string(), k.span());
        let val = convert_value(v.get_ref(), v.span(), errors);
        entries.push((key, Spanned::new(val, v.span())));
    }
    Table { entries }
}

fn convert_value(v: &DeValue<'_>, span: Span, errors: &mut Vec<ParseError>) -> Value {
    match v {
        DeValue::String(s) => Value::String(s.to_string()),
        DeValue::Integer(i) => match i64::from_str_radix(i.as_str(), i.radix()) {
            Ok(n) => Value::Integer(n),
            Err(_) => {
                errors.push(ParseError {
                    syntax: false,
                    span,
                    message: format!("integer {i} does not fit in 64 bits"),
                });
                Value::Integer(0)
            }
        },
        DeValue::Float(f) => match f.as_str().parse::<f64>() {
            Ok(x) if x.is_finite() => Value::Float(x),
            _ => {
                errors.push(ParseError {
                    syntax: false,
                    span,
                    message: format!(
                        "float `{}` is not finite; sdt parameters must be finite numbers",
                        f.as_str()
                    ),
                });
                Value::Float(0.0)
            }
        },
        DeValue::Boolean(b) => Value::Boolean(*b),
        DeValue::Datetime(d) => Value::Datetime(d.to_string()),
        DeValue::Array(a) => Value::Array(
            a.iter()
                .map(|x| Spanned::new(convert_value(x.get_ref(), x.span(), errors), x.span()))
                .collect(),
        ),
        DeValue::Table(t) => Value::Table(convert_table(t, errors)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_point_at_the_source() {
        let text = "[a]\nb = 1\nc = [1.5, \"x\"]\n[a.d]\ne = true\n";
        let doc = parse_document(text).unwrap();
        let a = match &doc.value.get("a").unwrap().value {
            Value::Table(t) => t.clone(),
            _ => panic!(),
        };
        let b = a.get("b").unwrap();
        assert_eq!(&text[b.span.clone()], "1");
        let tree = Value::Table(a.clone());
        let (v, span) = tree
            .find(&[PathSegment::Key("c".into()), PathSegment::Index(1)])
            .unwrap();
        assert_eq!(v, &Value::String("x".into()));
        assert_eq!(&text[span.unwrap()], "\"x\"");
        let (_, span) = Value::Table(a)
            .find(&[PathSegment::Key("d".into()), PathSegment::Key("e".into())])
            .unwrap();
        assert_eq!(&text[span.unwrap()], "true");
    }

    #[test]
    fn non_finite_floats_are_rejected() {
        assert!(parse_document("x = nan").is_err());
        assert!(parse_document("x = inf").is_err());
        assert!(parse_document("x = 1e400").is_err());
    }
}
