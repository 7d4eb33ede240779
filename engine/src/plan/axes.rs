//! Pass 3, axes: every sweep stage and every inline sweep defines an axis; a stage's axes are
//! those of the inputs it maps plus its own. A parameter set both in `params` and by one of the
//! stage's sweeps is ambiguous and rejected.

use std::collections::HashMap;
use std::sync::Arc;

use super::order::{Ordered, position};
use super::validate::Validated;
use super::{Axis, err};
use crate::builtin::SWEEP_KIND;
use crate::spec::value::Value;
use crate::spec::{PipelineSpec, SpecError};

/// The axes and which stage has which: the output of [`assign`].
pub(super) struct AxisMap {
    /// Every axis.
    pub axes: Vec<Axis>,
    /// Sweep stage → its axis.
    pub sweep_axis: HashMap<usize, usize>,
    /// Stage → its axes (indices into `axes`), in inheritance order.
    pub stage_axes: Vec<Vec<usize>>,
    /// Stage with an inline sweep → that axis.
    pub inline_axis: HashMap<usize, usize>,
}

impl AxisMap {
    /// The axes that set parameters of stage `i`: its `foreach` sweeps and its inline sweep.
    pub fn param_axes(&self, s: &PipelineSpec, i: usize) -> Vec<usize> {
        let st = &s.stages[i];
        self.stage_axes[i]
            .iter()
            .copied()
            .filter(|&a| {
                self.inline_axis.get(&i) == Some(&a)
                    || st.foreach.iter().any(|f| f.value == self.axes[a].name)
            })
            .collect()
    }
}

/// Assigns axes to stages and rejects parameters set twice.
pub(super) fn assign(s: &PipelineSpec, v: &Validated, o: &Ordered) -> Result<AxisMap, SpecError> {
    let kinds = &v.kinds;
    let order = &o.order;
    let pos = |name: &str| position(s, name);
    let mut axes: Vec<Axis> = Vec::new();
    let mut sweep_axis: HashMap<usize, usize> = HashMap::new(); // sweep stage → axis
    for (i, st) in s.stages.iter().enumerate() {
        if kinds[i].kind() == SWEEP_KIND {
            let points = st.sweep.as_ref().expect("checked").expand();
            sweep_axis.insert(i, axes.len());
            axes.push(Axis {
                name: st.name.value.clone(),
                points: Arc::new(points),
                inline: false,
            });
        }
    }
    let mut stage_axes: Vec<Vec<usize>> = vec![Vec::new(); s.stages.len()];
    let mut inline_axis: HashMap<usize, usize> = HashMap::new();
    for &i in order {
        let st = &s.stages[i];
        let mut ax: Vec<usize> = Vec::new();
        for inp in st.inputs.iter().filter(|i| !i.gather) {
            for &a in &stage_axes[pos(&inp.stage.value)] {
                if !ax.contains(&a) {
                    ax.push(a);
                }
            }
        }
        for f in &st.foreach {
            let a = sweep_axis[&pos(&f.value)];
            if !ax.contains(&a) {
                ax.push(a);
            }
        }
        if kinds[i].kind() != SWEEP_KIND
            && let Some(sw) = &st.sweep
        {
            inline_axis.insert(i, axes.len());
            ax.push(axes.len());
            axes.push(Axis {
                name: st.name.value.clone(),
                points: Arc::new(sw.expand()),
                inline: true,
            });
        }
        stage_axes[i] = ax;
    }

    // Parameters set both in `params` and by a sweep are ambiguous.
    for &i in order {
        let st = &s.stages[i];
        for &a in &stage_axes[i] {
            let axis = &axes[a];
            let own =
                inline_axis.get(&i) == Some(&a) || st.foreach.iter().any(|f| f.value == axis.name);
            if !own {
                continue;
            }
            for (c, col) in axis.points.columns.iter().enumerate() {
                let path = crate::stage::dotted_path(col);
                if let Some((_, Some(span))) = Value::Table(st.params.value.clone()).find(&path) {
                    let (line, _) = s.source.line_col(axis.points.column_spans[c].start);
                    return Err(err(
                        s,
                        span,
                        format!(
                            "parameter `{col}` of stage `{}` is set here and by sweep `{}`",
                            st.name.value, axis.name
                        ),
                    )
                    .help(format!(
                        "the sweep sets it on line {line}; remove one of the two"
                    )));
                }
            }
        }
    }
    Ok(AxisMap {
        axes,
        sweep_axis,
        stage_axes,
        inline_axis,
    })
}
