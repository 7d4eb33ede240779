//! `sweep`: the table of parameter points of a sweep, expanded when planning.
//!
//! ```toml
//! [stages.params]
//! kind = "sweep"
//! sweep.grid.atwood = [0.1, 0.5]
//! sweep.grid.g = [1.0, 2.0]
//! ```
//! Stages with `foreach = "params"` get one node per point, the point's values merged into their
//! parameters. The artifact holds the table: attributes `columns` and `rows`, and a `float64`
//! array `[point]` per numeric column.

use serde::{Deserialize, Serialize};
use serde_json::Value as Json;

use crate::stage::{ArtifactType, ParamError, Stage, StageContext, StageError};

/// The kind name of sweep stages.
pub const SWEEP_KIND: &str = "sweep";

/// The artifact type of a sweep: its table of points.
pub const SWEEP_TABLE: ArtifactType = ArtifactType::new("sweep_table");

/// The `sweep` kind.
pub struct Sweep;

/// The expanded table (filled in by the planner from the `sweep` table).
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepTable {
    /// Column names: the swept parameters (filled in by the planner from the stage's `sweep`
    /// table — `grid`, `zip`, `points`, `random`, `lhs` — not written in the pipeline file).
    pub columns: Vec<String>,
    /// Rows of values, one a point, one value a column (filled in by the planner).
    pub rows: Vec<Vec<Json>>,
}

impl Stage for Sweep {
    type Config = SweepTable;
    const KIND: &'static str = SWEEP_KIND;
    const OUTPUTS: &'static [ArtifactType] = &[SWEEP_TABLE];
    const VERSION: u32 = 1;
    const SUMMARY: &'static str = "a table of parameter points; `foreach` fans stages out over it";

    fn validate(&self, t: &SweepTable) -> Result<(), ParamError> {
        if t.rows.iter().any(|r| r.len() != t.columns.len()) {
            return Err(ParamError::new(
                "rows",
                "every row needs one value per column",
            ));
        }
        Ok(())
    }

    fn run(&self, t: &SweepTable, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        ctx.output.attr("columns", &t.columns)?;
        ctx.output.attr("rows", &t.rows)?;
        for (j, c) in t.columns.iter().enumerate() {
            let vals: Option<Vec<f64>> = t.rows.iter().map(|r| r[j].as_f64()).collect();
            if let Some(v) = vals {
                let name = c.replace('.', "_");
                ctx.output.array(
                    &name,
                    &["point"],
                    ndarray::Array1::from(v).view().into_dyn(),
                )?;
            }
        }
        Ok(())
    }
}
