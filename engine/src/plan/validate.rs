//! Pass 1, validate: every stage's kind exists, sweeps are well formed, inputs name real slots
//! of the right arity bound to stages whose artifacts the slot accepts, required inputs are
//! bound, and `foreach` names sweep stages.

use std::sync::Arc;

use super::err;
use crate::builtin::SWEEP_KIND;
use crate::registry::Registry;
use crate::spec::error::allowed_help;
use crate::spec::{PipelineSpec, SpecError};
use crate::stage::{Arity, DynStage};

/// The stages' kinds, in file order: the output of [`validate`].
pub(super) struct Validated {
    /// Stage `i`'s kind.
    pub kinds: Vec<Arc<dyn DynStage>>,
}

/// Checks every stage against the registry.
pub(super) fn validate(s: &PipelineSpec, registry: &Registry) -> Result<Validated, SpecError> {
    let names: Vec<&str> = s.stages.iter().map(|st| st.name.value.as_str()).collect();
    let kind_names = registry.names();
    let mut kinds = Vec::with_capacity(s.stages.len());
    for st in &s.stages {
        let kind = registry.get(&st.kind.value).ok_or_else(|| {
            err(
                s,
                st.kind.span.clone(),
                format!("unknown stage kind `{}`", st.kind.value),
            )
            .label("not a registered kind")
            .help(allowed_help(&st.kind.value, &kind_names))
        })?;
        let is_sweep = kind.kind() == SWEEP_KIND;
        if is_sweep && st.sweep.is_none() {
            return Err(err(
                s,
                st.name.span.clone(),
                format!("sweep stage `{}` has no `sweep` table", st.name.value),
            )
            .help("declare its points, e.g. `sweep.grid.atwood = [0.1, 0.5]`"));
        }
        if is_sweep && !st.params.value.entries.is_empty() {
            return Err(err(
                s,
                st.params.span.clone(),
                format!("sweep stage `{}` takes no `params`", st.name.value),
            )
            .help("a sweep's points go in its `sweep` table"));
        }
        if is_sweep && (!st.inputs.is_empty() || !st.foreach.is_empty()) {
            return Err(err(
                s,
                st.name.span.clone(),
                format!(
                    "sweep stage `{}` takes no inputs and no `foreach`",
                    st.name.value
                ),
            ));
        }
        let slots = kind.inputs();
        for inp in &st.inputs {
            let Some(slot) = slots.iter().find(|sl| sl.name == inp.slot.value) else {
                let allowed: Vec<&str> = slots.iter().map(|sl| sl.name).collect();
                let help = if allowed.is_empty() {
                    format!("kind `{}` takes no inputs", kind.kind())
                } else {
                    allowed_help(&inp.slot.value, &allowed)
                };
                return Err(err(
                    s,
                    inp.slot.span.clone(),
                    format!("kind `{}` has no input `{}`", kind.kind(), inp.slot.value),
                )
                .label("unknown input")
                .help(help));
            };
            let Some(target) = s.stage(&inp.stage.value) else {
                return Err(err(
                    s,
                    inp.stage.span.clone(),
                    format!(
                        "input `{}` refers to `{}`, which is not a stage of this pipeline",
                        inp.slot.value, inp.stage.value
                    ),
                )
                .label("no such stage")
                .help(allowed_help(&inp.stage.value, &names)));
            };
            if target.name.value == st.name.value {
                return Err(err(
                    s,
                    inp.stage.span.clone(),
                    format!(
                        "stage `{}` takes its own output as input `{}`",
                        st.name.value, inp.slot.value
                    ),
                )
                .label("a stage cannot depend on itself"));
            }
            match (slot.arity, inp.gather) {
                (Arity::One, true) => {
                    return Err(err(s, inp.stage.span.clone(), format!("input `{}` of kind `{}` takes one artifact, but `{}[*]` gathers all nodes", slot.name, kind.kind(), inp.stage.value))
                        .help(format!("write `\"{}\"` to bind the matching node", inp.stage.value)));
                }
                (Arity::Many, false) => {
                    return Err(err(
                        s,
                        inp.stage.span.clone(),
                        format!(
                            "input `{}` of kind `{}` gathers many artifacts",
                            slot.name,
                            kind.kind()
                        ),
                    )
                    .help(format!(
                        "write `\"{}[*]\"` to bind every node of `{}`",
                        inp.stage.value, inp.stage.value
                    )));
                }
                _ => {}
            }
            if let Some(made) = registry.get(&target.kind.value).map(|k| k.outputs_types())
                && !slot.accepts.is_empty()
                && !made.iter().any(|t| slot.accepts.contains(t))
            {
                let made = made
                    .iter()
                    .map(|t| format!("`{t}`"))
                    .collect::<Vec<_>>()
                    .join(" or ");
                let wanted: Vec<String> = slot.accepts.iter().map(|t| format!("`{t}`")).collect();
                let makers: Vec<&str> = registry
                    .iter()
                    .filter(|k| k.outputs_types().iter().any(|t| slot.accepts.contains(t)))
                    .map(|k| k.kind())
                    .collect();
                return Err(err(
                    s,
                    inp.stage.span.clone(),
                    format!(
                        "input `{}` of kind `{}` takes {} artifacts, but stage `{}` (kind `{}`) makes {made} artifacts",
                        slot.name,
                        kind.kind(),
                        wanted.join(" or "),
                        target.name.value,
                        target.kind.value
                    ),
                )
                .label("wrong artifact type")
                .help(format!(
                    "bind a stage of kind {}",
                    makers
                        .iter()
                        .map(|k| format!("`{k}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        }
        for slot in slots.iter().filter(|sl| sl.required) {
            if !st.inputs.iter().any(|i| i.slot.value == slot.name) {
                let form = if slot.arity == Arity::Many {
                    "\"STAGE[*]\""
                } else {
                    "\"STAGE\""
                };
                return Err(err(
                    s,
                    st.name.span.clone(),
                    format!(
                        "stage `{}` (kind `{}`) needs input `{}`",
                        st.name.value,
                        kind.kind(),
                        slot.name
                    ),
                )
                .help(format!("add `inputs.{} = {form}`: {}", slot.name, slot.doc)));
            }
        }
        for f in &st.foreach {
            match s.stage(&f.value) {
                None => {
                    return Err(err(
                        s,
                        f.span.clone(),
                        format!(
                            "`foreach` refers to `{}`, which is not a stage of this pipeline",
                            f.value
                        ),
                    )
                    .help(allowed_help(&f.value, &names)));
                }
                Some(t) if t.kind.value != SWEEP_KIND => {
                    return Err(err(
                        s,
                        f.span.clone(),
                        format!(
                            "`foreach` needs a sweep stage, but `{}` is of kind `{}`",
                            f.value, t.kind.value
                        ),
                    )
                    .help("declare the points in a stage of kind `sweep`"));
                }
                Some(_) => {}
            }
        }
        kinds.push(kind.clone());
    }
    Ok(Validated { kinds })
}
