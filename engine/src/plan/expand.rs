//! Pass 4, expand: one node per point of a stage's axes, its sweep values merged into its
//! parameters, which its kind deserialises, validates and canonicalises (in parallel); a bad
//! parameter is reported at the value in `params` or in the sweep that set it.

use std::collections::HashMap;

use rayon::prelude::*;

use super::axes::AxisMap;
use super::order::Ordered;
use super::validate::Validated;
use super::{Axis, Node, PlannedStage, err, node_id, node_seed, set_dotted, unravel};
use crate::builtin::SWEEP_KIND;
use crate::spec::value::{PathSegment, Span, Value};
use crate::spec::{PipelineSpec, SpecError};
use serde_json::Value as Json;

/// Stages and their nodes in topological order: the output of [`expand`].
pub(super) struct Expanded {
    /// Planned stages, in topological order.
    pub stages: Vec<super::PlannedStage>,
    /// Nodes, grouped by stage.
    pub nodes: Vec<Node>,
    /// Spec stage index → index in `stages`.
    pub stage_pos: HashMap<usize, usize>,
}

/// Makes every node.
pub(super) fn expand(
    s: &PipelineSpec,
    v: &Validated,
    o: &Ordered,
    m: &AxisMap,
) -> Result<Expanded, SpecError> {
    let kinds = &v.kinds;
    let order = &o.order;
    let axes = &m.axes;
    let sweep_axis = &m.sweep_axis;
    let stage_axes = &m.stage_axes;
    // Nodes.
    let mut stages = Vec::with_capacity(order.len());
    let mut nodes: Vec<Node> = Vec::new();
    let mut stage_pos: HashMap<usize, usize> = HashMap::new();
    for &i in order {
        let st = &s.stages[i];
        let kind = kinds[i].clone();
        let ax = stage_axes[i].clone();
        let lens: Vec<usize> = ax.iter().map(|&a| axes[a].points.len()).collect();
        let count: usize = lens.iter().product();
        let first = nodes.len();
        stage_pos.insert(i, stages.len());
        let base_params = if kind.kind() == SWEEP_KIND {
            axes[sweep_axis[&i]].points.to_json()
        } else {
            Value::Table(st.params.value.clone()).to_json()
        };
        let param_axes = m.param_axes(s, i);
        let stage_name = st.name.value.clone();
        let pipeline_seed = s.seed;
        let results: Vec<Result<Node, (usize, crate::stage::ConfigError)>> = (0..count)
            .into_par_iter()
            .map(|n| {
                let coords = unravel(n, &ax, &lens);
                let mut params = base_params.clone();
                for &a in &param_axes {
                    let p = coords.iter().find(|(x, _)| *x == a).expect("own axis").1;
                    let points = &axes[a].points;
                    for (col, v) in points.columns.iter().zip(&points.rows[p]) {
                        set_dotted(&mut params, col, v.clone());
                    }
                }
                let params = kind.canonicalize(params).map_err(|e| (n, e))?;
                let output = kind.output_of(&params);
                let seed = node_seed(pipeline_seed, &stage_name, &coords, axes);
                Ok(Node {
                    id: node_id(&stage_name, &coords, axes),
                    stage: 0,
                    coords,
                    params,
                    output,
                    seed,
                    inputs: Vec::new(),
                })
            })
            .collect();
        let mut failures = results.iter().filter_map(|r| r.as_ref().err());
        if let Some((n, e)) = failures.next() {
            let more = failures.count();
            let coords = unravel(*n, &ax, &lens);
            return Err(param_error(s, st, axes, &param_axes, &coords, e, more));
        }
        let pidx = stages.len();
        for r in results {
            let mut node = r.expect("no failures");
            node.stage = pidx;
            nodes.push(node);
        }
        stages.push(PlannedStage {
            name: stage_name,
            kind,
            axes: ax,
            first,
            count,
            resources: st.resources.over(&s.resources),
            retries: st.retries,
        });
    }
    Ok(Expanded {
        stages,
        nodes,
        stage_pos,
    })
}

pub(super) fn param_error(
    s: &PipelineSpec,
    st: &crate::spec::StageSpec,
    axes: &[Axis],
    param_axes: &[usize],
    coords: &[(usize, usize)],
    e: &crate::stage::ConfigError,
    more: usize,
) -> SpecError {
    let dotted: String = e
        .path
        .iter()
        .map(|p| match p {
            PathSegment::Key(k) => k.clone(),
            PathSegment::Index(i) => i.to_string(),
        })
        .collect::<Vec<_>>()
        .join(".");
    let id = node_id(&st.name.value, coords, axes);
    let in_node = if coords.is_empty() {
        String::new()
    } else {
        format!(" (node `{id}`)")
    };
    let more = if more > 0 {
        format!("; {more} more node(s) of this stage fail too")
    } else {
        String::new()
    };
    let params_tree = Value::Table(st.params.value.clone());
    // An unknown field: point at its key, in `params` or in the sweep that sets it.
    if e.message.starts_with("unknown field") {
        let key = e.message.split('`').nth(1).unwrap_or_default();
        let mut path = e.path.clone();
        if path.last() != Some(&PathSegment::Key(key.to_string())) {
            path.push(PathSegment::Key(key.to_string()));
        }
        let key_span = match path.as_slice() {
            [PathSegment::Key(k)] => st.params.value.key_span(k),
            [parents @ .., PathSegment::Key(k)] => match params_tree.find(parents) {
                Some((Value::Table(t), _)) => t.key_span(k),
                _ => None,
            },
            _ => None,
        };
        if let Some(span) = key_span {
            return err(
                s,
                span,
                format!(
                    "stage `{}`: unknown parameter `{dotted}` for kind `{}`",
                    st.name.value, st.kind.value
                ),
            )
            .label("not a parameter of this kind")
            .help(e.message.clone());
        }
        for &a in param_axes {
            if let Some(span) = axes[a].points.column_span(&dotted) {
                return err(s, span, format!("stage `{}`: sweep `{}` sets `{dotted}`, which is not a parameter of kind `{}`", st.name.value, axes[a].name, st.kind.value)).label("not a parameter of this kind").help(e.message.clone());
            }
        }
    }
    // Where to point: the parameter in `params`, else the sweep value that set it.
    if let Some((_, Some(span))) = params_tree.find(&e.path) {
        return err(
            s,
            span,
            format!(
                "stage `{}`{in_node}: parameter `{dotted}`: {}",
                st.name.value, e.message
            ),
        )
        .label("invalid value")
        .help(format!(
            "see `sdt kinds {}` for its parameters{more}",
            st.kind.value
        ));
    }
    for &a in param_axes {
        let points = &axes[a].points;
        for (c, col) in points.columns.iter().enumerate() {
            if !dotted.is_empty() && (dotted == *col || dotted.starts_with(&format!("{col}."))) {
                let p = coords.iter().find(|(x, _)| *x == a).map_or(0, |x| x.1);
                let value = &points.rows[p][c];
                let span = value_span(s, &points.column_spans[c], value)
                    .unwrap_or_else(|| points.column_spans[c].clone());
                return err(
                    s,
                    span,
                    format!(
                        "stage `{}`{in_node}: parameter `{dotted}` = {value}: {}",
                        st.name.value, e.message
                    ),
                )
                .label(format!("set by sweep `{}` (point {p})", axes[a].name))
                .help(format!(
                    "see `sdt kinds {}` for its parameters{more}",
                    st.kind.value
                ));
            }
        }
    }
    let what = if dotted.is_empty() {
        String::new()
    } else {
        format!("parameter `{dotted}`: ")
    };
    err(
        s,
        st.params.span.clone(),
        format!("stage `{}`{in_node}: {what}{}", st.name.value, e.message),
    )
    .help(format!(
        "see `sdt kinds {}` for its parameters{more}",
        st.kind.value
    ))
}

/// The span of `value` inside the sweep column declared at `key_span`, when the column is a
/// list that contains it (else `None`: point at the column).
fn value_span(s: &PipelineSpec, key_span: &Span, value: &Json) -> Option<Span> {
    fn find<'a>(
        t: &'a crate::spec::value::Table,
        key_span: &Span,
    ) -> Option<&'a crate::spec::value::Spanned<Value>> {
        for (k, v) in t.iter() {
            if k.span == *key_span {
                return Some(v);
            }
            if let Value::Table(inner) = &v.value
                && let Some(found) = find(inner, key_span)
            {
                return Some(found);
            }
        }
        None
    }
    let doc = crate::spec::value::parse_document(&s.source.text).ok()?;
    let v = find(&doc.value, key_span)?;
    match &v.value {
        Value::Array(items) => items
            .iter()
            .find(|x| x.value.to_json() == *value)
            .map(|x| x.span.clone()),
        _ => Some(v.span.clone()),
    }
}
