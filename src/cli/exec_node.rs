//! `sdt exec-node` (hidden): a Slurm job's task runs one node ([`crate::session::execute_by_id`]).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use super::output::plan_of;
use crate::cache::Cache;
use crate::exec::Engine;
use crate::session::{ExecNodeError, execute_by_id};
use crate::{Error, Registry};

/// `sdt exec-node`: runs `nodes[array index]` (the index from `--array-index` or
/// `$SLURM_ARRAY_TASK_ID`), or every node in order when there is no index.
pub(super) fn exec_node(
    pipeline: &Path,
    nodes: &[String],
    array_index: Option<usize>,
    cache_dir: &Path,
    registry: &Registry,
) -> Result<i32, Error> {
    let index = match array_index {
        Some(i) => Some(i),
        None => std::env::var("SLURM_ARRAY_TASK_ID")
            .ok()
            .and_then(|s| s.parse().ok()),
    };
    let picked: Vec<&String> = match index {
        Some(i) => vec![nodes.get(i).ok_or_else(|| {
            Error::User(format!(
                "array index {i} is out of range (0..{})",
                nodes.len()
            ))
        })?],
        None => nodes.iter().collect(),
    };
    let plan = Arc::new(plan_of(Some(pipeline), registry)?);
    let cache = Cache::open(cache_dir)?;
    let _gc = cache.hold_against_gc()?;
    let engine = Engine {
        plan,
        cache,
        cancel: Arc::new(AtomicBool::new(false)),
    };
    for id in picked {
        match execute_by_id(&engine, id) {
            Ok((key, o)) => println!("{id} {:?} {} {}", o.status, key, o.digest),
            Err(ExecNodeError::Setup(e)) => return Err(e),
            Err(ExecNodeError::Node { id, source }) => {
                // The typed cause, for the submitting side (see `NodeError::from_log`).
                eprintln!("{}", source.log_line());
                return Err(Error::Failed(format!("node {id}: {source}")));
            }
        }
    }
    Ok(0)
}
