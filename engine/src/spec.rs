//! Pipeline files: TOML in, a [`PipelineSpec`] out, with every key's span kept for diagnostics.
//!
//! See `docs/pipeline-format.md` for the format. The spec is only *parsed and checked for shape*
//! here; kinds, inputs, parameters and cycles are checked when a [`crate::plan::Plan`] is built.

pub mod error;
pub mod sweep;
pub mod value;

use std::path::Path;

pub use error::{Source, SpecError};
use sweep::SweepSpec;
use value::{Span, Spanned, Table, Value};

use crate::key::Digest;

/// A parsed pipeline file.
#[derive(Debug, Clone)]
pub struct PipelineSpec {
    /// The file it came from.
    pub source: Source,
    /// `[pipeline] name`, or the file stem.
    pub name: String,
    /// `[pipeline] description`.
    pub description: Option<String>,
    /// `[pipeline] seed`: the root of every node's seed.
    pub seed: u64,
    /// Stages in file order.
    pub stages: Vec<StageSpec>,
    /// Default resources for every stage (`[resources]`).
    pub resources: Resources,
    /// blake3 of the file's text.
    pub digest: Digest,
}

/// One `[stages.NAME]` table.
#[derive(Debug, Clone)]
pub struct StageSpec {
    /// The stage's name (its key in `[stages]`).
    pub name: Spanned<String>,
    /// The span of the whole stage table.
    pub span: Span,
    /// `kind`.
    pub kind: Spanned<String>,
    /// `params`, or an empty table.
    pub params: Spanned<Table>,
    /// `inputs`.
    pub inputs: Vec<InputRef>,
    /// `foreach`: sweep stages whose points fan this stage out.
    pub foreach: Vec<Spanned<String>>,
    /// `sweep`: an inline sweep over this stage's own parameters.
    pub sweep: Option<SweepSpec>,
    /// `resources`, over the pipeline's defaults.
    pub resources: Resources,
    /// `retries`: how many times a failed node is retried.
    pub retries: u32,
    /// `description`.
    pub description: Option<String>,
}

/// A reference from an input slot to another stage.
#[derive(Debug, Clone)]
pub struct InputRef {
    /// The input slot's name.
    pub slot: Spanned<String>,
    /// The stage referred to.
    pub stage: Spanned<String>,
    /// `"stage[*]"`: bind every node of the stage (fan-in) instead of the matching one.
    pub gather: bool,
}

/// Cluster resources of a stage (used by the Slurm executor).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Resources {
    /// CPUs per task.
    pub cpus: Option<u32>,
    /// Memory, in Slurm's syntax (`4G`, `500M`).
    pub memory: Option<String>,
    /// Time limit, in Slurm's syntax (`30`, `1:00:00`, `1-00:00:00`).
    pub time: Option<String>,
    /// Partition.
    pub partition: Option<String>,
    /// Account.
    pub account: Option<String>,
    /// Extra `sbatch` arguments.
    pub sbatch: Vec<String>,
    /// The `%K` throttle of a job array.
    pub array_throttle: Option<u32>,
}

impl Resources {
    /// `self` with unset fields taken from `defaults`.
    pub fn over(&self, defaults: &Resources) -> Resources {
        Resources {
            cpus: self.cpus.or(defaults.cpus),
            memory: self.memory.clone().or_else(|| defaults.memory.clone()),
            time: self.time.clone().or_else(|| defaults.time.clone()),
            partition: self
                .partition
                .clone()
                .or_else(|| defaults.partition.clone()),
            account: self.account.clone().or_else(|| defaults.account.clone()),
            sbatch: if self.sbatch.is_empty() {
                defaults.sbatch.clone()
            } else {
                self.sbatch.clone()
            },
            array_throttle: self.array_throttle.or(defaults.array_throttle),
        }
    }
}

const TOP_KEYS: [&str; 3] = ["pipeline", "stages", "resources"];
const PIPELINE_KEYS: [&str; 3] = ["name", "description", "seed"];
const STAGE_KEYS: [&str; 8] = [
    "kind",
    "params",
    "inputs",
    "foreach",
    "sweep",
    "resources",
    "retries",
    "description",
];
const RESOURCE_KEYS: [&str; 7] = [
    "cpus",
    "memory",
    "time",
    "partition",
    "account",
    "sbatch",
    "array_throttle",
];

impl PipelineSpec {
    /// Reads and parses a pipeline file.
    pub fn from_file(path: &Path) -> Result<Self, crate::Error> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::Error::Io {
            context: format!("reading pipeline file {}", path.display()),
            source: e,
        })?;
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("pipeline")
            .to_string();
        Ok(Self::parse(
            Source::new(path.display().to_string(), text),
            &stem,
        )?)
    }

    /// Parses pipeline text; `default_name` is used when `[pipeline] name` is absent.
    pub fn parse(source: Source, default_name: &str) -> Result<Self, SpecError> {
        let src = &source;
        let doc = value::parse_document(&source.text).map_err(|e| {
            let msg = if e.syntax {
                format!("invalid TOML: {}", e.message)
            } else {
                e.message.clone()
            };
            SpecError::new(src, Some(e.span.clone()), msg).label("here")
        })?;
        let top = &doc.value;
        check_keys(src, top, &TOP_KEYS, "a pipeline file")?;

        let mut name = default_name.to_string();
        let mut description = None;
        let mut seed = 0u64;
        if let Some(p) = top.get("pipeline") {
            let t = expect_table(src, p, "`[pipeline]`")?;
            check_keys(src, t, &PIPELINE_KEYS, "`[pipeline]`")?;
            if let Some(v) = t.get("name") {
                name = expect_string(src, v, "`name`")?.to_string();
                if !valid_name(&name) {
                    return Err(SpecError::new(
                        src,
                        Some(v.span.clone()),
                        format!("invalid pipeline name `{name}`"),
                    )
                    .help("use letters, digits, `_` and `-`, starting with a letter"));
                }
            }
            if let Some(v) = t.get("description") {
                description = Some(expect_string(src, v, "`description`")?.to_string());
            }
            if let Some(v) = t.get("seed") {
                seed = expect_u64(src, v, "`seed`")?;
            }
        }
        let resources = match top.get("resources") {
            Some(r) => parse_resources(src, r)?,
            None => Resources::default(),
        };

        let stages_v = top.get("stages").ok_or_else(|| {
            SpecError::new(src, Some(0..0), "this pipeline declares no stages")
                .help("add at least one `[stages.NAME]` table with a `kind`")
        })?;
        let stages_t = expect_table(src, stages_v, "`[stages]`")?;
        if stages_t.entries.is_empty() {
            return Err(
                SpecError::new(src, Some(stages_v.span.clone()), "`[stages]` is empty")
                    .help("add at least one `[stages.NAME]` table with a `kind`"),
            );
        }
        let mut stages = Vec::with_capacity(stages_t.entries.len());
        for (k, v) in stages_t.iter() {
            stages.push(parse_stage(src, k, v, seed)?);
        }
        let digest = Digest::from_bytes(*blake3::hash(source.text.as_bytes()).as_bytes());
        Ok(Self {
            source,
            name,
            description,
            seed,
            stages,
            resources,
            digest,
        })
    }

    /// The stage called `name`.
    pub fn stage(&self, name: &str) -> Option<&StageSpec> {
        self.stages.iter().find(|s| s.name.value == name)
    }
}

/// Stage, slot and pipeline names: a letter, then letters, digits, `_` or `-`.
pub fn valid_name(s: &str) -> bool {
    let mut c = s.chars();
    matches!(c.next(), Some(ch) if ch.is_ascii_alphabetic())
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
}

fn parse_stage(
    src: &Source,
    name: &Spanned<String>,
    v: &Spanned<Value>,
    seed: u64,
) -> Result<StageSpec, SpecError> {
    if !valid_name(&name.value) {
        return Err(SpecError::new(
            src,
            Some(name.span.clone()),
            format!("invalid stage name `{}`", name.value),
        )
        .help("stage names use letters, digits, `_` and `-`, starting with a letter"));
    }
    let t = expect_table(src, v, &format!("stage `{}`", name.value))?;
    check_keys(src, t, &STAGE_KEYS, &format!("stage `{}`", name.value))?;
    let kind_v = t.get("kind").ok_or_else(|| {
        SpecError::new(
            src,
            Some(name.span.clone()),
            format!("stage `{}` has no `kind`", name.value),
        )
        .help("every stage needs `kind = \"...\"`; `sdt kinds` lists them")
    })?;
    let kind = Spanned::new(
        expect_string(src, kind_v, "`kind`")?.to_string(),
        kind_v.span.clone(),
    );
    let params = match t.get("params") {
        Some(p) => Spanned::new(expect_table(src, p, "`params`")?.clone(), p.span.clone()),
        None => Spanned::new(Table::default(), name.span.clone()),
    };
    let mut inputs = Vec::new();
    if let Some(iv) = t.get("inputs") {
        let it = expect_table(src, iv, "`inputs`")?;
        for (slot, target) in it.iter() {
            let s = expect_string(src, target, &format!("input `{}`", slot.value))?;
            let (stage, gather) = match s.strip_suffix("[*]") {
                Some(base) => (base, true),
                None => (s, false),
            };
            if !valid_name(stage) {
                return Err(SpecError::new(src, Some(target.span.clone()), format!("`{s}` is not a stage reference"))
                    .help("write `\"STAGE\"` for the matching node of STAGE, or `\"STAGE[*]\"` for all of its nodes"));
            }
            // The span of the stage name inside the quoted string, for precise labels.
            let inner = target.span.start + 1..target.span.start + 1 + stage.len();
            inputs.push(InputRef {
                slot: slot.clone(),
                stage: Spanned::new(stage.to_string(), inner),
                gather,
            });
        }
    }
    let mut foreach = Vec::new();
    if let Some(fv) = t.get("foreach") {
        match &fv.value {
            Value::String(s) => foreach.push(Spanned::new(s.clone(), fv.span.clone())),
            Value::Array(a) => {
                for x in a {
                    foreach.push(Spanned::new(
                        expect_string(src, x, "a `foreach` entry")?.to_string(),
                        x.span.clone(),
                    ));
                }
            }
            other => {
                return Err(SpecError::new(
                    src,
                    Some(fv.span.clone()),
                    format!(
                        "`foreach` must be a sweep stage's name or a list of them, found {}",
                        other.type_name()
                    ),
                ));
            }
        }
    }
    let sweep = match t.get("sweep") {
        Some(sv) => Some(SweepSpec::parse(
            src,
            expect_table(src, sv, "`sweep`")?,
            sv.span.clone(),
            seed,
        )?),
        None => None,
    };
    let resources = match t.get("resources") {
        Some(r) => parse_resources(src, r)?,
        None => Resources::default(),
    };
    let retries = match t.get("retries") {
        Some(r) => {
            let n = expect_u64(src, r, "`retries`")?;
            if n > 10 {
                return Err(SpecError::new(
                    src,
                    Some(r.span.clone()),
                    format!("`retries` = {n} is out of range"),
                )
                .help("allowed: 0..=10"));
            }
            n as u32
        }
        None => 0,
    };
    let description = match t.get("description") {
        Some(d) => Some(expect_string(src, d, "`description`")?.to_string()),
        None => None,
    };
    Ok(StageSpec {
        name: name.clone(),
        span: v.span.clone(),
        kind,
        params,
        inputs,
        foreach,
        sweep,
        resources,
        retries,
        description,
    })
}

fn parse_resources(src: &Source, v: &Spanned<Value>) -> Result<Resources, SpecError> {
    let t = expect_table(src, v, "`resources`")?;
    check_keys(src, t, &RESOURCE_KEYS, "`resources`")?;
    let mut r = Resources::default();
    for (k, x) in t.iter() {
        match k.value.as_str() {
            "cpus" => {
                let n = expect_u64(src, x, "`cpus`")?;
                if !(1..=4096).contains(&n) {
                    return Err(SpecError::new(
                        src,
                        Some(x.span.clone()),
                        format!("`cpus` = {n} is out of range"),
                    )
                    .help("allowed: 1..=4096"));
                }
                r.cpus = Some(n as u32);
            }
            "memory" => {
                let s = expect_string(src, x, "`memory`")?;
                if !valid_memory(s) {
                    return Err(SpecError::new(src, Some(x.span.clone()), format!("`memory` = \"{s}\" is not a Slurm memory size"))
                        .help("a whole number with an optional unit K, M, G or T, e.g. \"4G\" or \"500M\""));
                }
                r.memory = Some(s.to_string());
            }
            "time" => {
                let s = expect_string(src, x, "`time`")?;
                if !valid_time(s) {
                    return Err(SpecError::new(
                        src,
                        Some(x.span.clone()),
                        format!("`time` = \"{s}\" is not a Slurm time limit"),
                    )
                    .help("minutes (\"30\"), \"MM:SS\", \"HH:MM:SS\" or \"D-HH:MM:SS\""));
                }
                r.time = Some(s.to_string());
            }
            "partition" => r.partition = Some(expect_string(src, x, "`partition`")?.to_string()),
            "account" => r.account = Some(expect_string(src, x, "`account`")?.to_string()),
            "sbatch" => {
                let Value::Array(a) = &x.value else {
                    return Err(SpecError::new(
                        src,
                        Some(x.span.clone()),
                        "`sbatch` must be an array of strings",
                    ));
                };
                r.sbatch = a
                    .iter()
                    .map(|s| expect_string(src, s, "an `sbatch` argument").map(str::to_string))
                    .collect::<Result<_, _>>()?;
            }
            "array_throttle" => {
                let n = expect_u64(src, x, "`array_throttle`")?;
                if !(1..=100_000).contains(&n) {
                    return Err(SpecError::new(
                        src,
                        Some(x.span.clone()),
                        format!("`array_throttle` = {n} is out of range"),
                    )
                    .help("allowed: 1..=100000"));
                }
                r.array_throttle = Some(n as u32);
            }
            _ => unreachable!("checked by check_keys"),
        }
    }
    Ok(r)
}

fn valid_memory(s: &str) -> bool {
    let digits = s.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    !digits.is_empty() && digits.len() + 1 >= s.len() && digits.chars().all(|c| c.is_ascii_digit())
}

fn valid_time(s: &str) -> bool {
    let (days, rest) = match s.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, s),
    };
    let num = |x: &str| !x.is_empty() && x.len() <= 4 && x.chars().all(|c| c.is_ascii_digit());
    if let Some(d) = days
        && !num(d)
    {
        return false;
    }
    let parts: Vec<&str> = rest.split(':').collect();
    (1..=3).contains(&parts.len()) && parts.iter().all(|p| num(p))
}

/// Rejects keys not in `allowed`, suggesting the closest.
pub(crate) fn check_keys(
    src: &Source,
    t: &Table,
    allowed: &[&str],
    what: &str,
) -> Result<(), SpecError> {
    for (k, _) in t.iter() {
        if !allowed.contains(&k.value.as_str()) {
            return Err(SpecError::new(
                src,
                Some(k.span.clone()),
                format!("unknown key `{}` in {what}", k.value),
            )
            .label("not allowed here")
            .help(error::allowed_help(&k.value, allowed)));
        }
    }
    Ok(())
}

pub(crate) fn expect_table<'a>(
    src: &Source,
    v: &'a Spanned<Value>,
    what: &str,
) -> Result<&'a Table, SpecError> {
    match &v.value {
        Value::Table(t) => Ok(t),
        other => Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!("{what} must be a table, found {}", other.type_name()),
        )),
    }
}

pub(crate) fn expect_string<'a>(
    src: &Source,
    v: &'a Spanned<Value>,
    what: &str,
) -> Result<&'a str, SpecError> {
    match &v.value {
        Value::String(s) => Ok(s),
        other => Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!("{what} must be a string, found {}", other.type_name()),
        )),
    }
}

pub(crate) fn expect_u64(src: &Source, v: &Spanned<Value>, what: &str) -> Result<u64, SpecError> {
    match v.value {
        Value::Integer(i) if i >= 0 => Ok(i as u64),
        ref other => Err(SpecError::new(
            src,
            Some(v.span.clone()),
            format!(
                "{what} must be a non-negative integer, found {}",
                describe(other)
            ),
        )),
    }
}

fn describe(v: &Value) -> String {
    match v {
        Value::Integer(i) => format!("{i}"),
        other => other.type_name().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PipelineSpec, SpecError> {
        PipelineSpec::parse(Source::new("p.toml", text), "p")
    }

    #[test]
    fn parses_stages_inputs_and_gathers() {
        let p = parse(
            "[pipeline]\nname = \"demo\"\nseed = 3\n[stages.a]\nkind = \"x\"\nparams = { n = 1 }\n[stages.b]\nkind = \"y\"\ninputs = { one = \"a\", all = \"a[*]\" }\nretries = 2\n",
        )
        .unwrap();
        assert_eq!(p.name, "demo");
        assert_eq!(p.seed, 3);
        assert_eq!(p.stages.len(), 2);
        let b = p.stage("b").unwrap();
        assert_eq!(b.retries, 2);
        assert_eq!(b.inputs.len(), 2);
        assert!(!b.inputs[0].gather && b.inputs[1].gather);
        assert_eq!(&p.source.text[b.inputs[1].stage.span.clone()], "a");
    }

    #[test]
    fn unknown_keys_are_errors_with_suggestions() {
        let e = parse("[stages.a]\nkind = \"x\"\nparms = {}\n").unwrap_err();
        assert_eq!(e.message(), "unknown key `parms` in stage `a`");
        assert!(e.help_text().unwrap().contains("did you mean `params`"));
        assert_eq!(e.location(), Some((3, 1)));
    }

    #[test]
    fn resources_are_validated() {
        assert!(
            parse(
                "[stages.a]\nkind = \"x\"\nresources = { memory = \"4G\", time = \"1:00:00\" }\n"
            )
            .is_ok()
        );
        assert!(parse("[stages.a]\nkind = \"x\"\nresources = { memory = \"lots\" }\n").is_err());
        assert!(parse("[stages.a]\nkind = \"x\"\nresources = { time = \"1h\" }\n").is_err());
    }
}
