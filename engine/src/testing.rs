//! Small stage kinds for testing the engine itself, registered only when `SDT_TEST_KINDS=1`
//! (or by tests that build their own registry). They make arrays `x` of numbers.
//!
//! - `test.source`: `x[i] = value + i·step` (+ seeded noise of amplitude `noise`), length `len`;
//! - `test.map`: `x = scale·input + offset`, optionally rounded to multiples of `quantum` (so that
//!   a parameter change can leave the output unchanged: early cutoff), optionally only the first
//!   `take` values (more than the input has is a parameter the stage rejects while running);
//! - `test.sum`: the elementwise sum of every gathered input.
//!
//! Each takes `delay_ms` (sleep before writing, for crash tests) and `fail` (fail on purpose);
//! `test.source` also takes `fail_first` (fail that many attempts with a transient I/O error,
//! then succeed: for retries) and `panic` (panic on purpose). `fail` is a deterministic stage
//! failure, which is never retried.
//!
//! [`run_text`] and friends run pipeline text in-process, for tests of the engine and of the
//! applications built on it.

use serde::{Deserialize, Serialize};

use crate::registry::Registry;
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// A small test pipeline named `name`: a sweep over `value = VALUES` (a TOML list), one
/// `test.source` node per point, and a `test.sum` over all of them (for tests).
pub fn sum_pipeline(name: &str, values: &str) -> String {
    format!(
        r#"
[pipeline]
name = "{name}"
[stages.params]
kind = "sweep"
sweep.grid.value = {values}
[stages.src]
kind = "test.source"
foreach = "params"
params = {{ len = 3 }}
[stages.total]
kind = "test.sum"
inputs = {{ xs = "src[*]" }}
"#
    )
}

/// Parses and plans pipeline text (panics with the rendered diagnostic: for tests).
pub fn plan_text(text: &str, registry: &Registry) -> crate::Plan {
    let spec = crate::PipelineSpec::parse(crate::spec::Source::new("test.toml", text), "test")
        .unwrap_or_else(|e| panic!("{}", e.render()));
    crate::Plan::build(spec, registry).unwrap_or_else(|e| panic!("{}", e.render()))
}

/// Runs pipeline text in-process on the cache at `cache` with `jobs` local workers, only the
/// closure of `targets` (stage names or node ids; all nodes if empty).
pub fn run_text(
    text: &str,
    registry: &Registry,
    cache: &std::path::Path,
    jobs: usize,
    keep_going: bool,
    targets: &[&str],
) -> crate::schedule::RunReport {
    let plan = std::sync::Arc::new(plan_text(text, registry));
    let targets = targets
        .iter()
        .flat_map(|t| {
            plan.target_nodes(t)
                .unwrap_or_else(|| panic!("no target {t}"))
        })
        .collect();
    let engine = std::sync::Arc::new(crate::exec::Engine {
        plan,
        cache: crate::cache::Cache::open(cache).expect("cache opens"),
        cancel: std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false)),
    });
    let mut exec =
        crate::executor::LocalExecutor::new(jobs, std::sync::Arc::new(crate::exec::NoProgress))
            .expect("local executor");
    crate::schedule::run(
        &engine,
        &mut exec,
        &crate::schedule::RunOptions {
            keep_going,
            targets,
        },
        &mut |_| {},
    )
}

/// Node ids of a run with the given status, sorted.
pub fn with_status(r: &crate::schedule::RunReport, s: crate::exec::Status) -> Vec<String> {
    let mut v: Vec<String> = r
        .nodes
        .iter()
        .filter(|n| n.status == s)
        .map(|n| n.id.clone())
        .collect();
    v.sort();
    v
}

/// Node id → artifact digest (hex) of a run.
pub fn digests(r: &crate::schedule::RunReport) -> std::collections::BTreeMap<String, String> {
    r.nodes
        .iter()
        .filter_map(|n| n.digest.map(|d| (n.id.clone(), d.to_hex())))
        .collect()
}

/// Every array's little-endian bytes in every artifact of the cache at `cache`, by (node id,
/// array): to compare two caches bit for bit.
pub fn array_bytes(
    cache: &std::path::Path,
) -> std::collections::BTreeMap<(String, String), Vec<u8>> {
    let cache = crate::cache::Cache::open(cache).expect("cache opens");
    let mut out = std::collections::BTreeMap::new();
    for (_, dir) in cache.artifacts().expect("cache lists") {
        let a = crate::artifact::ArtifactReader::open(&dir).expect("artifact opens");
        for name in a.provenance().arrays.keys() {
            let bytes = crate::artifact::AnyArray::read(&a, name)
                .expect("array reads")
                .to_le_bytes();
            out.insert((a.provenance().node.clone(), name.clone()), bytes);
        }
    }
    out
}

/// The artifact type of every test kind: an array `x [i]` of `f64`.
pub const NUMBERS: ArtifactType = ArtifactType::new("test.numbers");

/// The environment variable that enables the engine's test-only stage kinds (`test.*`) in an
/// application's registry ([`register_from_env`]).
pub const TEST_KINDS_ENV: &str = "SDT_TEST_KINDS";

/// Registers the test kinds when [`TEST_KINDS_ENV`] is `1`.
pub fn register_from_env(r: &mut Registry) {
    if std::env::var(TEST_KINDS_ENV).is_ok_and(|v| v == "1") {
        register(r);
    }
}

/// Registers the test kinds.
pub fn register(r: &mut Registry) {
    r.register(Source);
    r.register(Map);
    r.register(Sum);
}

fn pause(ms: u64, ctx: &StageContext<'_>) -> Result<(), StageError> {
    let end = std::time::Instant::now() + std::time::Duration::from_millis(ms);
    while std::time::Instant::now() < end {
        if ctx.is_cancelled() {
            return Err(StageError::Cancelled);
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    Ok(())
}

fn read_x(a: &crate::artifact::ArtifactReader) -> Result<Vec<f64>, StageError> {
    Ok(a.read::<f64>("x")?.into_raw_vec_and_offset().0)
}

fn write_x(ctx: &mut StageContext<'_>, x: Vec<f64>) -> Result<(), StageError> {
    ctx.output
        .array("x", &["i"], ndarray::Array1::from(x).view().into_dyn())?;
    Ok(())
}

/// `test.source`.
pub struct Source;
/// Parameters of `test.source`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// First value.
    #[serde(default)]
    pub value: f64,
    /// Increment.
    #[serde(default)]
    pub step: f64,
    /// Length.
    #[serde(default = "four")]
    #[schemars(range(min = 1, max = 1_000_000))]
    pub len: usize,
    /// Amplitude of seeded noise.
    #[serde(default)]
    pub noise: f64,
    /// Sleep this long first.
    #[serde(default)]
    pub delay_ms: u64,
    /// Fail on purpose.
    #[serde(default)]
    pub fail: bool,
    /// Fail the first this-many attempts (counted in the node's scratch directory) with a
    /// transient I/O error, then succeed.
    #[serde(default)]
    pub fail_first: u32,
    /// Panic on purpose.
    #[serde(default)]
    pub panic: bool,
}
fn four() -> usize {
    4
}

impl Stage for Source {
    type Config = SourceConfig;
    const KIND: &'static str = "test.source";
    const OUTPUTS: &'static [ArtifactType] = &[NUMBERS];
    const VERSION: u32 = 1;
    const SEEDED: bool = true;
    const SUMMARY: &'static str = "test kind: x[i] = value + i*step (+ seeded noise)";
    fn outputs(&self) -> &'static [&'static str] {
        &["x"]
    }
    fn validate(&self, c: &SourceConfig) -> Result<(), ParamError> {
        if !(1..=1_000_000).contains(&c.len) {
            return Err(ParamError::new(
                "len",
                format!("len = {} is out of range: allowed 1..=1000000", c.len),
            ));
        }
        Ok(())
    }
    fn run(&self, c: &SourceConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        pause(c.delay_ms, ctx)?;
        if c.fail {
            return Err(StageError::failed("failing on purpose (fail = true)"));
        }
        if c.panic {
            panic!("panicking on purpose (panic = true)");
        }
        if c.fail_first > 0 {
            let counter = ctx.scratch_dir()?.join("attempts");
            let n: u32 = std::fs::read_to_string(&counter)
                .ok()
                .and_then(|s| s.trim().parse().ok())
                .unwrap_or(0)
                + 1;
            std::fs::write(&counter, n.to_string())
                .map_err(|e| StageError::failed(format!("writing {}: {e}", counter.display())))?;
            if n <= c.fail_first {
                return Err(StageError::Io(format!(
                    "failing attempt {n} of the first {} on purpose (a simulated transient I/O error)",
                    c.fail_first
                )));
            }
        }
        let mut s = ctx.seed;
        let x = (0..c.len)
            .map(|i| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                c.value + i as f64 * c.step + c.noise * u
            })
            .collect();
        write_x(ctx, x)
    }
}

/// `test.map`.
pub struct Map;
/// Parameters of `test.map`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MapConfig {
    /// Factor.
    #[serde(default = "one")]
    pub scale: f64,
    /// Offset.
    #[serde(default)]
    pub offset: f64,
    /// Round to multiples of this.
    #[serde(default)]
    #[schemars(extend("exclusiveMinimum" = 0.0))]
    pub quantum: Option<f64>,
    /// Sleep this long first.
    #[serde(default)]
    pub delay_ms: u64,
    /// Fail on purpose.
    #[serde(default)]
    pub fail: bool,
    /// Keep only the first this-many values (at most the input's length, checked while
    /// running). Left out of the canonical parameters when unset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub take: Option<usize>,
}
fn one() -> f64 {
    1.0
}

impl Stage for Map {
    type Config = MapConfig;
    const KIND: &'static str = "test.map";
    const OUTPUTS: &'static [ArtifactType] = &[NUMBERS];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "test kind: x = scale*input + offset, optionally quantised";
    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "x",
            arity: Arity::One,
            required: true,
            accepts: &[],
            doc: "an artifact with an array `x`",
        }]
    }
    fn outputs(&self) -> &'static [&'static str] {
        &["x"]
    }
    fn validate(&self, c: &MapConfig) -> Result<(), ParamError> {
        if let Some(q) = c.quantum
            && q <= 0.0
        {
            return Err(ParamError::new(
                "quantum",
                format!("quantum = {q} must be > 0"),
            ));
        }
        Ok(())
    }
    fn run(&self, c: &MapConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        pause(c.delay_ms, ctx)?;
        if c.fail {
            return Err(StageError::failed("failing on purpose (fail = true)"));
        }
        let mut x = read_x(ctx.input("x")?)?;
        if let Some(take) = c.take {
            if take > x.len() {
                return Err(StageError::bad_parameter(
                    "take",
                    format!("take = {take} is more than the input's {} values", x.len()),
                ));
            }
            x.truncate(take);
        }
        let y = x
            .into_iter()
            .map(|v| {
                let y = c.scale * v + c.offset;
                match c.quantum {
                    Some(q) => (y / q).round() * q,
                    None => y,
                }
            })
            .collect();
        write_x(ctx, y)
    }
}

/// `test.sum`.
pub struct Sum;
/// Parameters of `test.sum`.
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SumConfig {
    /// Sleep this long first.
    #[serde(default)]
    pub delay_ms: u64,
    /// Fail on purpose.
    #[serde(default)]
    pub fail: bool,
}

impl Stage for Sum {
    type Config = SumConfig;
    const KIND: &'static str = "test.sum";
    const OUTPUTS: &'static [ArtifactType] = &[NUMBERS];
    const VERSION: u32 = 1;
    const METRICS: bool = true;
    const SUMMARY: &'static str = "test kind: elementwise sum of all gathered inputs";
    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "xs",
            arity: Arity::Many,
            required: true,
            accepts: &[],
            doc: "artifacts with arrays `x` of one length",
        }]
    }
    fn outputs(&self) -> &'static [&'static str] {
        &["x"]
    }
    fn run(&self, c: &SumConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        pause(c.delay_ms, ctx)?;
        if c.fail {
            return Err(StageError::failed("failing on purpose (fail = true)"));
        }
        let mut total: Option<Vec<f64>> = None;
        for b in ctx.inputs("xs") {
            let x = read_x(&b.artifact)?;
            match &mut total {
                None => total = Some(x),
                Some(t) if t.len() == x.len() => t.iter_mut().zip(x).for_each(|(a, b)| *a += b),
                Some(t) => {
                    return Err(StageError::failed(format!(
                        "input {} has length {}, expected {}",
                        b.node,
                        x.len(),
                        t.len()
                    )));
                }
            }
        }
        let total = total.unwrap_or_default();
        let sum: f64 = total.iter().sum();
        ctx.output.attr(
            "metrics",
            serde_json::json!({ "sum": sum, "count": ctx.inputs("xs").len() }),
        )?;
        write_x(ctx, total)
    }
}
