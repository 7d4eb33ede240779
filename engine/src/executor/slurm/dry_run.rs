//! `sdt plan --executor slurm`: the `sbatch` calls that a run's first submission round would make.

use std::collections::BTreeMap;

use super::{SlurmCommands, max_array_size, submit};
use crate::cache::Cache;
use crate::plan::{NodeIdx, Plan};
use submit::RunDir;

/// One job array of a planned first submission round.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PlannedArray {
    /// The stage.
    pub stage: String,
    /// Its nodes, in array index order.
    pub nodes: Vec<String>,
    /// `sbatch` and its arguments (paths with `RUN_ID` for the id the run will get).
    pub argv: Vec<String>,
}

/// The `sbatch` calls of the first submission round of a run of `scope`: the uncached nodes
/// whose inputs are all cached. Later rounds depend on what those compute.
pub fn first_round(
    plan: &Plan,
    cache: &Cache,
    scope: &[bool],
) -> Result<Vec<PlannedArray>, String> {
    let root = std::fs::canonicalize(cache.root()).map_err(|e| {
        format!(
            "resolving the cache directory {}: {e}",
            cache.root().display()
        )
    })?;
    let dir = RunDir::new(&root, "RUN_ID");
    let cmds = SlurmCommands::default();
    let max_array = max_array_size(&cmds);
    let r = crate::explain::resolve(plan, cache, scope);
    let ready: Vec<NodeIdx> = (0..plan.nodes.len())
        .filter(|&n| scope[n] && r.keys[n].is_some() && r.digests[n].is_none())
        .collect();
    let mut by_stage: BTreeMap<usize, Vec<NodeIdx>> = BTreeMap::new();
    for n in ready {
        by_stage.entry(plan.nodes[n].stage).or_default().push(n);
    }
    let mut out = Vec::new();
    let mut seq = 0;
    for (s, nodes) in by_stage {
        let st = &plan.stages[s];
        for chunk in nodes.chunks(max_array) {
            seq += 1;
            let mut argv = vec![cmds.sbatch.clone()];
            argv.extend(submit::sbatch_args(
                &dir,
                &st.name,
                &st.resources,
                chunk.len(),
            ));
            argv.push(dir.script(seq, &st.name).display().to_string());
            out.push(PlannedArray {
                stage: st.name.clone(),
                nodes: chunk.iter().map(|&n| plan.nodes[n].id.clone()).collect(),
                argv,
            });
        }
    }
    Ok(out)
}

/// `sdt plan --executor slurm`'s text for a first round.
pub fn render_first_round(rounds: &[PlannedArray]) -> String {
    let tasks: usize = rounds.iter().map(|r| r.nodes.len()).sum();
    let mut s = format!(
        "slurm: the first submission round is {} job array(s) of {tasks} task(s); downstream nodes are submitted as their inputs land\n",
        rounds.len()
    );
    for r in rounds {
        s.push_str(&format!(
            "  {}\n",
            submit::shell_line(&r.argv[0], &r.argv[1..])
        ));
        let shown: Vec<&str> = r.nodes.iter().take(8).map(String::as_str).collect();
        let more = if r.nodes.len() > shown.len() {
            format!(" … and {} more", r.nodes.len() - shown.len())
        } else {
            String::new()
        };
        s.push_str(&format!(
            "    # tasks 0..{}: {}{more}\n",
            r.nodes.len(),
            shown.join(" ")
        ));
    }
    if rounds.is_empty() {
        s.push_str("  (nothing to submit now)\n");
    } else {
        s.push_str("  (RUN_ID is the id the run gets when it starts; each task runs `sdt exec-node` for its node)\n");
    }
    s
}
