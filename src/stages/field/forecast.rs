//! The `infer` stage's forecast scored beside the field, the way `evaluate` scores the field: the
//! same held-out views of each frame against the recorded line integrals (projection peak of
//! the case), and the same ground truth inside the support (volume peak of the case). The
//! forecast is the simulation of the recovered (A, g, k·a0), lifted onto the data's grid; it
//! never saw the scored samples (`infer` fits the fine-tuning views only).

use ndarray::{Array3, Array4, Axis, s};
use sdt_field::{CaseMetrics, Sequence, Support};
use sdt_volume::{LiftParams, LiftedSequence};
use serde_json::{Value as Json, json};

use crate::schema::inference::Inference;
use crate::stage::StageError;

fn fail(id: &str, e: impl std::fmt::Display) -> StageError {
    StageError::failed(format!("input `inference`: forecast of `{id}`: {e}"))
}

/// The forecast's scores for one held-out sequence, or `None` when the inference did not fit it:
/// on exactly the views the field was scored on (`m.heldout_views`) and the ground truth `truth`
/// (attenuation `[t, z, y, x]`), with the field's own later-frame scores beside them.
pub(crate) fn score(
    inference: &Inference<'_>,
    seq: &Sequence,
    truth: &Array4<f32>,
    m: &CaseMetrics,
) -> Result<Option<Json>, StageError> {
    let heldout = &m.heldout_views;
    let Some(k) = inference.index_of(&seq.id) else {
        return Ok(None);
    };
    let id = seq.id.as_str();
    let lines: Array3<f32> = inference.projections(k)?;
    let (nt, _, nv, nu) = seq.projections.dim();
    if lines.dim() != (nt, nv, nu) {
        return Err(fail(
            id,
            format!(
                "projections {:?}, the data {:?}: bind the inference of these projections",
                lines.shape(),
                [nt, nv, nu]
            ),
        ));
    }
    let lift: LiftParams = inference
        .attrs
        .infer_config
        .get("lift")
        .filter(|v| !v.is_null())
        .map(|v| serde_json::from_value(v.clone()))
        .transpose()
        .map_err(|e| fail(id, e))?
        .unwrap_or_default();
    let lifted = LiftedSequence::from_profiles(
        seq.grid,
        inference.profile(k)?,
        seq.radius,
        lift.supersample,
    )
    .map_err(|e| fail(id, e))?;
    let support = Support::new(&seq.grid, seq.radius);
    let kappa = seq.attenuation as f32;

    // Per frame: the held-out views (every view of a later frame), and the support volume.
    let (mut proj, mut vol) = (vec![f64::NAN; nt], vec![f64::NAN; nt]);
    for t in 0..nt {
        let views = heldout.get(t).map_or(&[][..], Vec::as_slice);
        if views.is_empty() {
            continue;
        }
        let recorded = seq
            .projections
            .slice(s![t, .., .., ..])
            .select(Axis(0), views);
        let predicted = lines
            .slice(s![t, .., ..])
            .broadcast((views.len(), nv, nu))
            .expect("one image for every view")
            .to_owned();
        proj[t] = sdt_metrics::psnr(
            recorded.view().into_dyn(),
            predicted.view().into_dyn(),
            m.projection_peak,
        )
        .map_err(|e| fail(id, e))?;
        let v = lifted.materialize(t).mapv(|x| x * kappa);
        vol[t] = support
            .psnr(truth.index_axis(Axis(0), t), v.view(), m.volume_peak)
            .map_err(|e| fail(id, e))?;
    }
    // Later frames: no fitted view (the split's held-out times).
    let later: Vec<usize> = (0..nt)
        .filter(|&t| seq.usable.row(t).iter().all(|&u| !u))
        .collect();
    let mean = |x: &[f64], over: &mut dyn Iterator<Item = usize>| -> Json {
        let v: Vec<f64> = over.map(|t| x[t]).filter(|p| !p.is_nan()).collect();
        if v.is_empty() {
            Json::Null
        } else {
            json!(v.iter().sum::<f64>() / v.len() as f64)
        }
    };
    let field_proj: Vec<f64> = m.heldout_per_frame.iter().map(|s| s.psnr).collect();
    let field_vol = &m.volume.psnr_per_frame;
    let e = &inference.attrs.estimates[id];
    Ok(Some(json!({
        "projection_psnr": mean(&proj, &mut (0..nt)),
        "volume_psnr": mean(&vol, &mut (0..nt)),
        "later_frames": later,
        "later_projection_psnr": mean(&proj, &mut later.iter().copied()),
        "later_volume_psnr": mean(&vol, &mut later.iter().copied()),
        "field_later_projection_psnr": mean(&field_proj, &mut later.iter().copied()),
        "field_later_volume_psnr": mean(field_vol, &mut later.iter().copied()),
        "atwood": e.atwood.value,
        "g": e.g.value,
        "ka0": e.ka0.value,
    })))
}
