//! Model-based test: random pipelines of test kinds, random edits; the incremental result must
//! equal a clean run, and a second run after it must compute nothing.

use proptest::prelude::*;

use crate::fixture::{digests, run};

#[derive(Debug, Clone)]
enum StageModel {
    /// `test.source`, fanned out over the shared sweep (`value` from it) or over an inline
    /// sweep of `step`, or a single node.
    Source {
        fan: Fan,
        value: i32,
        step: i32,
        len: usize,
    },
    /// `test.map` of an earlier stage.
    Map {
        input: usize,
        scale: i32,
        offset: i32,
        quantum: Option<u8>,
    },
    /// `test.sum` gathering an earlier stage.
    Sum { input: usize },
}

#[derive(Debug, Clone)]
enum Fan {
    None,
    Foreach,
    Inline(Vec<i32>),
}

#[derive(Debug, Clone)]
struct Model {
    sweep: Vec<i32>,
    stages: Vec<StageModel>,
}

impl Model {
    fn toml(&self) -> String {
        let mut s = String::from("[pipeline]\nname = \"model\"\nseed = 5\n");
        let list = |v: &[i32]| {
            format!(
                "[{}]",
                v.iter()
                    .map(|x| x.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        s += &format!(
            "[stages.pts]\nkind = \"sweep\"\nsweep.grid.value = {}\n",
            list(&self.sweep)
        );
        for (i, st) in self.stages.iter().enumerate() {
            s += &format!("[stages.s{i}]\n");
            match st {
                StageModel::Source {
                    fan,
                    value,
                    step,
                    len,
                } => {
                    s += "kind = \"test.source\"\n";
                    match fan {
                        Fan::None => {
                            s += &format!(
                                "params = {{ value = {value}, step = {step}, len = {len} }}\n"
                            )
                        }
                        Fan::Foreach => {
                            s += &format!(
                                "foreach = \"pts\"\nparams = {{ step = {step}, len = {len} }}\n"
                            )
                        }
                        Fan::Inline(steps) => {
                            s += &format!(
                                "sweep.grid.step = {}\nparams = {{ value = {value}, len = {len} }}\n",
                                list(steps)
                            )
                        }
                    }
                }
                StageModel::Map {
                    input,
                    scale,
                    offset,
                    quantum,
                } => {
                    let q = quantum.map_or(String::new(), |q| format!(", quantum = {q}.0"));
                    s += &format!(
                        "kind = \"test.map\"\ninputs = {{ x = \"s{input}\" }}\nparams = {{ scale = {scale}.0, offset = {offset}.0{q} }}\n"
                    );
                }
                StageModel::Sum { input } => {
                    s += &format!("kind = \"test.sum\"\ninputs = {{ xs = \"s{input}[*]\" }}\n")
                }
            }
        }
        s
    }
}

fn stage(i: usize) -> BoxedStrategy<StageModel> {
    let fan = prop_oneof![
        Just(Fan::None),
        Just(Fan::Foreach),
        prop::collection::vec(-3..3i32, 1..3).prop_map(Fan::Inline)
    ];
    let source = (fan, -5..5i32, -2..3i32, 1..4usize).prop_map(|(fan, value, step, len)| {
        StageModel::Source {
            fan,
            value,
            step,
            len,
        }
    });
    if i == 0 {
        return source.boxed();
    }
    prop_oneof![
        source,
        (0..i, -2..3i32, -2..3i32, prop::option::of(1..3u8)).prop_map(
            |(input, scale, offset, quantum)| StageModel::Map {
                input,
                scale,
                offset,
                quantum
            }
        ),
        (0..i).prop_map(|input| StageModel::Sum { input }),
    ]
    .boxed()
}

fn model() -> impl Strategy<Value = Model> {
    (prop::collection::vec(-4..4i32, 1..4), 1..6usize).prop_flat_map(|(sweep, n)| {
        let stages: Vec<BoxedStrategy<StageModel>> = (0..n).map(stage).collect();
        (Just(sweep), stages).prop_map(|(sweep, stages)| Model { sweep, stages })
    })
}

/// One random edit of a parameter or sweep value.
fn edit(m: &Model, which: usize, delta: i32) -> Model {
    let mut m = m.clone();
    let n = m.stages.len() + 1;
    let target = which % n;
    if target == 0 {
        let k = which / n % m.sweep.len();
        m.sweep[k] += delta;
        return m;
    }
    match &mut m.stages[target - 1] {
        StageModel::Source {
            fan, value, step, ..
        } => match fan {
            Fan::Inline(steps) if which.is_multiple_of(2) => steps[0] += delta,
            _ if which.is_multiple_of(3) => *step += delta,
            _ => *value += delta,
        },
        StageModel::Map {
            offset,
            quantum,
            scale,
            ..
        } => match which % 3 {
            0 => *offset += delta,
            1 => *scale += delta,
            _ => *quantum = if quantum.is_some() { None } else { Some(2) },
        },
        StageModel::Sum { .. } => {
            // Nothing to edit on a sum; edit the sweep instead.
            m.sweep[0] += delta;
        }
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]
    #[test]
    fn incremental_equals_clean(m in model(), which in 0..1000usize, delta in prop_oneof![Just(-1i32), Just(1), Just(2)]) {
        let edited = edit(&m, which, delta);
        let warm = tempfile::tempdir().unwrap();
        let clean = tempfile::tempdir().unwrap();
        let first = run(&m.toml(), warm.path(), 2);
        prop_assert!(first.success(), "{}", m.toml());
        let incremental = run(&edited.toml(), warm.path(), 2);
        let fresh = run(&edited.toml(), clean.path(), 1);
        prop_assert!(incremental.success() && fresh.success());
        prop_assert_eq!(digests(&incremental), digests(&fresh));
        prop_assert!(incremental.ran <= fresh.ran);
        let again = run(&edited.toml(), warm.path(), 2);
        prop_assert_eq!(again.ran, 0);
    }
}
