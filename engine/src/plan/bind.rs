//! Pass 5, bind: each node's input slots get the upstream nodes whose coordinates match its own
//! (or every node of a gathered stage), and each node learns its dependents. A bound node whose
//! artifact type (which may depend on its parameters, e.g. `import`'s `layout`) is not one the
//! slot accepts is an error at the input reference.

use super::expand::Expanded;
use super::order::{Ordered, position};
use super::{Axis, NodeIdx, err};
use crate::spec::{PipelineSpec, SpecError};

/// Binds inputs in place and returns node → dependents.
pub(super) fn bind(
    s: &PipelineSpec,
    o: &Ordered,
    axes: &[Axis],
    e: &mut Expanded,
) -> Result<Vec<Vec<NodeIdx>>, SpecError> {
    let order = &o.order;
    let stages = &e.stages;
    let stage_pos = &e.stage_pos;
    let nodes = &mut e.nodes;
    let pos = |name: &str| position(s, name);
    let mut dependents = vec![Vec::new(); nodes.len()];
    for &i in order {
        let st = &s.stages[i];
        let ps = &stages[stage_pos[&i]];
        let mut slots: Vec<&crate::spec::InputRef> = st.inputs.iter().collect();
        slots.sort_by(|a, b| a.slot.value.cmp(&b.slot.value));
        // `n` is also the node index pushed into `dependents`.
        #[allow(clippy::needless_range_loop)]
        for n in ps.first..ps.first + ps.count {
            let mut inputs = Vec::with_capacity(slots.len());
            for inp in &slots {
                let up = pos(&inp.stage.value);
                let ups = &stages[stage_pos[&up]];
                let bound: Vec<NodeIdx> = if inp.gather {
                    (ups.first..ups.first + ups.count).collect()
                } else {
                    let coords = &nodes[n].coords;
                    let ulens: Vec<usize> =
                        ups.axes.iter().map(|&a| axes[a].points.len()).collect();
                    let mut flat = 0;
                    for (k, &a) in ups.axes.iter().enumerate() {
                        let c = coords
                            .iter()
                            .find(|(x, _)| *x == a)
                            .expect("mapped axes are inherited")
                            .1;
                        flat = flat * ulens[k] + c;
                    }
                    vec![ups.first + flat]
                };
                let accepts = ps
                    .kind
                    .inputs()
                    .iter()
                    .find(|sl| sl.name == inp.slot.value)
                    .map_or(&[][..], |sl| sl.accepts);
                for &b in &bound {
                    let made = nodes[b].output;
                    if !accepts.is_empty() && !accepts.contains(&made) {
                        let wanted: Vec<String> =
                            accepts.iter().map(|t| format!("`{t}`")).collect();
                        return Err(err(
                            s,
                            inp.stage.span.clone(),
                            format!(
                                "input `{}` of stage `{}` takes {} artifacts, but node `{}` makes a `{made}` artifact",
                                inp.slot.value,
                                st.name.value,
                                wanted.join(" or "),
                                nodes[b].id
                            ),
                        )
                        .label("wrong artifact type")
                        .help("check the parameters that choose what the input stage makes (e.g. `import`'s `layout`)"));
                    }
                    dependents[b].push(n);
                }
                inputs.push((inp.slot.value.clone(), bound));
            }
            nodes[n].inputs = inputs;
        }
    }
    for d in &mut dependents {
        d.sort_unstable();
        d.dedup();
    }
    Ok(dependents)
}
