//! A kind's parameter reference, flattened from the JSON schema of its configuration
//! ([`crate::stage::DynStage::config_schema`]): one [`ParamDoc`] a parameter, nested tables
//! included.
//!
//! ## Design
//! The schema is what `schemars` derives from the configuration's types (draft 2020-12, nested
//! types under `$defs`), so the reference cannot drift from what deserialises. The flattening
//! resolves `$ref`s, treats `Option` (a `null` alternative) as a parameter that may be left out,
//! a sub-table as dotted paths (`noise.i0`), an array of tables as `modes[].k`, a map of tables as
//! `name.*.field`, unit enums as their allowed strings, and an internally tagged enum (every
//! alternative a table with one constant property, e.g. `kind`) as that tag's allowed values plus
//! each variant's fields, marked with the tag value they apply to.

use serde_json::{Map, Value as Json};

/// A numeric bound of a parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    /// The bound.
    pub value: f64,
    /// Whether the bound itself is excluded.
    pub exclusive: bool,
}

/// For which value of a tagged table's tag a parameter applies (`geometry.kind = "cone"`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct When {
    /// The tag's path (`geometry.kind`).
    pub tag: String,
    /// The tag values for which the parameter exists.
    pub values: Vec<String>,
}

impl std::fmt::Display for When {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let values: Vec<String> = self.values.iter().map(|v| format!("{v:?}")).collect();
        write!(f, "{} = {}", self.tag, values.join(" | "))
    }
}

/// One parameter of a kind.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDoc {
    /// Its path in the stage's `params` table: dotted for nested tables (`noise.i0`), `[]` for
    /// the tables of an array (`modes[].k`), `*` for the entries of a map.
    pub path: String,
    /// Its type in words: `number`, `integer`, `string`, `boolean`, `table`, `array of number`,
    /// `[number, number]`, `map of number`, `string or array of string`, `any`.
    pub ty: String,
    /// Its default, if it has one (`null`: unset unless given).
    pub default: Option<Json>,
    /// Whether its table must give it.
    pub required: bool,
    /// The values it may take (empty: any of its type).
    pub choices: Vec<Json>,
    /// Its lower bound (of each element, for an array).
    pub minimum: Option<Bound>,
    /// Its upper bound (of each element, for an array).
    pub maximum: Option<Bound>,
    /// The first sentence of its documentation.
    pub doc: String,
    /// The tag values it applies to, for a field of one variant of a tagged table.
    pub when: Option<When>,
}

impl ParamDoc {
    /// The last segment of its path (`i0` for `noise.i0`).
    pub fn name(&self) -> &str {
        let p = self.path.rsplit('.').next().unwrap_or(&self.path);
        p.trim_end_matches("[]")
    }

    /// The allowed values or range in words (`0 < g <= 1e6`, `"a", "b"`), if any.
    pub fn allowed(&self) -> Option<String> {
        if !self.choices.is_empty() {
            let c: Vec<String> = self.choices.iter().map(Json::to_string).collect();
            return Some(c.join(", "));
        }
        let name = self.name();
        let lo = self
            .minimum
            .map(|b| (fmt_num(b.value), if b.exclusive { "<" } else { "≤" }));
        let hi = self
            .maximum
            .map(|b| (fmt_num(b.value), if b.exclusive { "<" } else { "≤" }));
        let range = match (lo, hi) {
            (None, None) => return None,
            (Some((l, op)), None) => format!("{name} {} {l}", flip(op)),
            (None, Some((h, op))) => format!("{name} {op} {h}"),
            (Some((l, lop)), Some((h, hop))) => format!("{l} {lop} {name} {hop} {h}"),
        };
        Some(if self.ty.starts_with("array") {
            format!("each: {range}")
        } else {
            range
        })
    }
}

fn flip(op: &str) -> &'static str {
    if op == "<" { ">" } else { "≥" }
}

/// A bound as people write it: `0.25`, `4096`, `1e6`, `1e-4`.
pub fn fmt_num(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Every parameter of a configuration whose JSON schema is `schema` (a root schema with its
/// `$defs`), in the schema's order (the fields' declaration order where serde_json keeps it),
/// tables before their fields.
pub fn parameters(schema: &Json) -> Vec<ParamDoc> {
    let mut w = Walker {
        root: schema,
        out: Vec::new(),
    };
    let root = w.resolve(schema);
    w.param(&root, "", false, None, None);
    w.out
}

struct Walker<'a> {
    root: &'a Json,
    out: Vec<ParamDoc>,
}

fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// The first sentence of a description, on one line.
pub fn first_sentence(text: &str) -> String {
    let para = text.split("\n\n").next().unwrap_or("");
    // Rustdoc links (`[`x`]`) read as code in a terminal or a table.
    let line = para
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace("[`", "`")
        .replace("`]", "`");
    let mut from = 0;
    while let Some(i) = line[from..].find(". ") {
        let end = from + i;
        let word = line[..end]
            .rsplit(' ')
            .next()
            .unwrap_or("")
            .trim_start_matches(['(', '[', '`']);
        // "e.g. ", "i.e. ", "vs. ": not the end of a sentence.
        if !matches!(word, "e.g" | "i.e" | "vs" | "cf" | "etc" | "approx") {
            return line[..=end].to_string();
        }
        from = end + 2;
    }
    line
}

fn bound(s: &Json, inclusive: &str, exclusive: &str) -> Option<Bound> {
    if let Some(v) = s.get(exclusive).and_then(Json::as_f64) {
        return Some(Bound {
            value: v,
            exclusive: true,
        });
    }
    s.get(inclusive).and_then(Json::as_f64).map(|v| Bound {
        value: v,
        exclusive: false,
    })
}

fn alternatives(s: &Json) -> Option<&Vec<Json>> {
    s.get("oneOf")
        .or_else(|| s.get("anyOf"))
        .and_then(Json::as_array)
}

fn is_null(s: &Json) -> bool {
    s.get("type").and_then(Json::as_str) == Some("null")
        || s.get("const").is_some_and(Json::is_null)
}

impl Walker<'_> {
    /// `s` with its `$ref` (and `allOf`) merged in; `s`'s own keys (description, default) win.
    fn resolve(&self, s: &Json) -> Json {
        let Some(obj) = s.as_object() else {
            return s.clone();
        };
        let mut merged = Map::new();
        if let Some(r) = obj.get("$ref").and_then(Json::as_str)
            && let Some(target) = r.strip_prefix('#').and_then(|p| self.root.pointer(p))
            && let Json::Object(t) = self.resolve(target)
        {
            merged = t;
        }
        if let Some(all) = obj.get("allOf").and_then(Json::as_array) {
            for part in all {
                if let Json::Object(p) = self.resolve(part) {
                    merge_object(&mut merged, p);
                }
            }
        }
        for (k, v) in obj {
            if k != "$ref" && k != "allOf" {
                merged.insert(k.clone(), v.clone());
            }
        }
        Json::Object(merged)
    }

    /// `s` resolved, without its `null` alternative (an `Option`: may be left out).
    fn strip_null(&self, s: &Json) -> Json {
        let mut s = self.resolve(s);
        let Some(obj) = s.as_object_mut() else {
            return s;
        };
        if let Some(Json::Array(types)) = obj.get_mut("type") {
            types.retain(|t| t != "null");
            if types.len() == 1 {
                let t = types[0].clone();
                obj.insert("type".into(), t);
            }
        }
        if let Some(Json::Array(values)) = obj.get_mut("enum") {
            values.retain(|v| !v.is_null());
        }
        for key in ["oneOf", "anyOf"] {
            let Some(Json::Array(alts)) = obj.get(key) else {
                continue;
            };
            let kept: Vec<Json> = alts
                .iter()
                .filter(|a| !is_null(&self.resolve(a)))
                .cloned()
                .collect();
            if kept.len() == alts.len() {
                continue;
            }
            obj.remove(key);
            if let [one] = kept.as_slice() {
                let Json::Object(inner) = self.strip_null(one) else {
                    continue;
                };
                let outer = std::mem::replace(obj, inner);
                for (k, v) in outer {
                    obj.insert(k, v);
                }
            } else {
                obj.insert(key.into(), Json::Array(kept));
            }
        }
        s
    }

    /// The choices of `s` if it is a string (or other constant) choice: `enum`, `const`, or
    /// alternatives that are all constants.
    fn choices(&self, s: &Json) -> Option<Vec<Json>> {
        if let Some(c) = s.get("const") {
            return Some(vec![c.clone()]);
        }
        if let Some(Json::Array(e)) = s.get("enum") {
            return Some(e.clone());
        }
        let alts = alternatives(s)?;
        let mut out = Vec::new();
        for a in alts {
            out.extend(self.choices(&self.strip_null(a))?);
        }
        Some(out)
    }

    /// The property that is constant in every alternative of `alts` (an internally tagged enum).
    fn tag_of(&self, alts: &[Json]) -> Option<String> {
        let first = alts.first()?.get("properties")?.as_object()?;
        first
            .iter()
            .filter(|(_, p)| p.get("const").is_some())
            .map(|(k, _)| k.clone())
            .find(|k| {
                alts.iter().all(|a| {
                    a.get("properties")
                        .and_then(|p| p.get(k))
                        .is_some_and(|p| p.get("const").is_some())
                })
            })
    }

    /// A type in words.
    fn type_name(&self, s: &Json) -> String {
        let s = self.strip_null(s);
        if s.as_bool() == Some(true) {
            return "any".into();
        }
        if let Some(c) = self.choices(&s) {
            let mut kinds: Vec<&str> = c.iter().map(json_type).collect();
            kinds.dedup();
            return kinds.join(" or ");
        }
        if let Some(alts) = alternatives(&s) {
            let mut names: Vec<String> = alts.iter().map(|a| self.type_name(a)).collect();
            names.dedup();
            return names.join(" or ");
        }
        if s.get("properties").is_some() {
            return "table".into();
        }
        match s.get("type").and_then(Json::as_str) {
            Some("array") => {
                if let Some(Json::Array(items)) = s.get("prefixItems") {
                    let names: Vec<String> = items.iter().map(|i| self.type_name(i)).collect();
                    format!("[{}]", names.join(", "))
                } else {
                    match s.get("items") {
                        Some(i) => format!("array of {}", self.type_name(i)),
                        None => "array".into(),
                    }
                }
            }
            Some("object") => match s.get("additionalProperties") {
                Some(v) if v.is_object() => format!("map of {}", self.type_name(v)),
                _ => "table".into(),
            },
            Some(t) => t.into(),
            None => "any".into(),
        }
    }

    fn push(&mut self, mut doc: ParamDoc) {
        if let Some(i) = self.out.iter().position(|d| d.path == doc.path) {
            // The same field in two variants of a tagged table: one row, both tag values.
            let old = &mut self.out[i];
            if let (Some(a), Some(b)) = (&mut old.when, doc.when.take()) {
                a.values.extend(b.values);
            }
            return;
        }
        self.out.push(doc);
    }

    fn param(
        &mut self,
        prop: &Json,
        path: &str,
        required: bool,
        inherited: Option<&Json>,
        when: Option<&When>,
    ) {
        let s = self.strip_null(prop);
        let default = s
            .get("default")
            .or(inherited)
            .cloned()
            .filter(|_| !required);
        let doc = first_sentence(s.get("description").and_then(Json::as_str).unwrap_or(""));
        let row = |ty: String| ParamDoc {
            path: path.to_string(),
            ty,
            default: default.clone(),
            required,
            choices: Vec::new(),
            minimum: bound(&s, "minimum", "exclusiveMinimum"),
            maximum: bound(&s, "maximum", "exclusiveMaximum"),
            doc: doc.clone(),
            when: when.cloned(),
        };
        if let Some(c) = self.choices(&s) {
            let mut r = row(self.type_name(&s));
            r.choices = c;
            self.push(r);
            return;
        }
        if s.get("properties").is_some() {
            if !path.is_empty() {
                let mut r = row("table".into());
                r.default = None;
                self.push(r);
            }
            self.object(&s, path, default.as_ref(), when);
            return;
        }
        if let Some(alts) = alternatives(&s) {
            let alts: Vec<Json> = alts.iter().map(|a| self.strip_null(a)).collect();
            if let Some(tag) = self.tag_of(&alts) {
                self.tagged(&alts, &tag, path, row("table".into()), default.as_ref());
            } else {
                // Untagged: the choices of every alternative (`"a"` or `["a", "b"]`).
                let mut r = row(self.type_name(&s));
                for a in &alts {
                    let items = a.get("items").map(|i| self.strip_null(i));
                    for c in self
                        .choices(a)
                        .or_else(|| items.and_then(|i| self.choices(&i)))
                        .unwrap_or_default()
                    {
                        if !r.choices.contains(&c) {
                            r.choices.push(c);
                        }
                    }
                }
                self.push(r);
            }
            return;
        }
        let ty = self.type_name(&s);
        match s.get("type").and_then(Json::as_str) {
            Some("array") => {
                let items = s.get("items").map(|i| self.strip_null(i));
                let mut r = row(ty);
                if let Some(items) = &items {
                    r.minimum = bound(items, "minimum", "exclusiveMinimum");
                    r.maximum = bound(items, "maximum", "exclusiveMaximum");
                    r.choices = self.choices(items).unwrap_or_default();
                }
                self.push(r);
                if let Some(items) = items.filter(|i| i.get("properties").is_some()) {
                    self.object(&items, &format!("{path}[]"), None, when);
                }
            }
            Some("object") => {
                self.push(row(ty));
                if let Some(v) = s.get("additionalProperties").map(|v| self.strip_null(v))
                    && v.get("properties").is_some()
                {
                    self.object(&v, &join(path, "*"), None, when);
                }
            }
            _ => self.push(row(ty)),
        }
    }

    fn object(&mut self, s: &Json, prefix: &str, default: Option<&Json>, when: Option<&When>) {
        let required: Vec<&str> = s
            .get("required")
            .and_then(Json::as_array)
            .map(|r| r.iter().filter_map(Json::as_str).collect())
            .unwrap_or_default();
        let Some(props) = s.get("properties").and_then(Json::as_object) else {
            return;
        };
        for (name, prop) in props {
            self.param(
                prop,
                &join(prefix, name),
                required.contains(&name.as_str()),
                default.and_then(|d| d.get(name)),
                when,
            );
        }
    }

    /// An internally tagged enum at `path`: the table, its tag's choices, then every variant's
    /// fields marked with the tag value.
    fn tagged(
        &mut self,
        alts: &[Json],
        tag: &str,
        path: &str,
        mut table: ParamDoc,
        default: Option<&Json>,
    ) {
        let tag_path = join(path, tag);
        let values: Vec<Json> = alts
            .iter()
            .filter_map(|a| a.pointer(&format!("/properties/{tag}/const")).cloned())
            .collect();
        let required = table.required;
        if !path.is_empty() {
            table.default = None;
            self.push(table.clone());
        }
        self.push(ParamDoc {
            path: tag_path.clone(),
            ty: "string".into(),
            default: default.and_then(|d| d.get(tag)).cloned(),
            required: required && default.is_none(),
            choices: values,
            minimum: None,
            maximum: None,
            doc: format!(
                "Which variant of `{}`.",
                if path.is_empty() { "the table" } else { path }
            ),
            when: None,
        });
        for alt in alts {
            let Some(value) = alt.pointer(&format!("/properties/{tag}/const")) else {
                continue;
            };
            let when = When {
                tag: tag_path.clone(),
                values: vec![
                    value
                        .as_str()
                        .map_or_else(|| value.to_string(), str::to_string),
                ],
            };
            let inherited = default.filter(|d| d.get(tag) == Some(value));
            let mut variant = alt.clone();
            if let Some(Json::Object(p)) = variant.get_mut("properties") {
                p.remove(tag);
            }
            self.object(&variant, path, inherited, Some(&when));
        }
    }
}

fn merge_object(into: &mut Map<String, Json>, from: Map<String, Json>) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(Json::Object(a)), Json::Object(b)) if k == "properties" => a.extend(b),
            (Some(Json::Array(a)), Json::Array(b)) if k == "required" => a.extend(b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

fn json_type(v: &Json) -> &'static str {
    match v {
        Json::String(_) => "string",
        Json::Number(n) if n.is_f64() => "number",
        Json::Number(_) => "integer",
        Json::Bool(_) => "boolean",
        Json::Null => "null",
        Json::Array(_) => "array",
        Json::Object(_) => "table",
    }
}
