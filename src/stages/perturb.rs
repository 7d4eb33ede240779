//! `perturb`: symmetry-broken variants of a lifted sequence (`sdt_volume::perturb`): embedded
//! dense spheres, a smooth random deformation, correlated density noise, or the identity for the
//! symmetric family. Each is seeded (node seed, mixed with `seed`) and recorded as a description,
//! not as voxels, so projectors march only where the density differs from the symmetric base.
//!
//! ```toml
//! [stages.perturb]
//! kind = "perturb"
//! inputs = { volume = "lift" }
//! sweep.points = [{ variant = "identity" }, { variant = "sphere" }]   # the two families
//! params = { sphere = { radius = 0.08, density = 3.0 } }
//! ```
//! Parameters: `variant` (`"identity"`, `"sphere"`, `"deformation"`, `"noise"` or a list of
//! them), `sphere` (`count`, `radius`, `density`, `centre`), `deformation` (`amplitude`,
//! `min_wavelength`, `modes`, `support_radius`), `noise` (`amplitude`, `correlation_length`,
//! `modes`, `support_radius`), `per_frame`, `mixing_margin`, `seed`, and `materialize` (store the
//! voxels too). The artifact is self-contained: the profile of its input plus `perturbations`
//! (see `docs/artifacts.md`, "volume").

use sdt_volume::{
    DeformationParams, NoiseParams, PerturbParams, SphereParams, Variant, VariantSpec,
    materialize_perturbed, perturb,
};
use serde::{Deserialize, Serialize};

use super::common::{failed, param_error};
use super::lift::{lazy_attrs, write_volume};
use crate::schema;
use crate::schema::volume::{Volume, VolumeAttrs};
use crate::stage::{Arity, ArtifactType, InputSlot, ParamError, Stage, StageContext, StageError};

/// The `perturb` kind.
pub struct Perturb;

/// Parameters of `perturb` (those of `sdt_volume::PerturbParams`, plus `materialize`).
#[derive(Debug, Clone, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PerturbConfig {
    /// Which perturbations (default `"identity"`).
    #[serde(default = "identity", deserialize_with = "variant_spec")]
    pub variant: VariantSpec,
    /// Sphere parameters.
    #[serde(default)]
    pub sphere: SphereParams,
    /// Deformation parameters.
    #[serde(default)]
    pub deformation: DeformationParams,
    /// Density-noise parameters.
    #[serde(default)]
    pub noise: NoiseParams,
    /// New perturbations in every frame (default false: one feature that persists in time).
    #[serde(default)]
    pub per_frame: bool,
    /// Margin that defines the mixing region (default 0.05).
    #[serde(default = "margin")]
    #[schemars(extend("minimum" = 0.0, "exclusiveMaximum" = 0.5))]
    pub mixing_margin: f64,
    /// Extra seed mixed into the node seed (default 0).
    #[serde(default)]
    pub seed: u64,
    /// Also store the voxels (default false).
    #[serde(default)]
    pub materialize: bool,
}

/// The variants `variant` may name, for messages.
const ALLOWED_VARIANTS: &str =
    "allowed: `identity`, `sphere`, `deformation`, `noise`, or a list of them";

/// `variant`, with a message that names the allowed values (serde's untagged `VariantSpec` only
/// says that nothing matched).
fn variant_spec<'de, D: serde::Deserializer<'de>>(d: D) -> Result<VariantSpec, D::Error> {
    use serde::de::{Error, IntoDeserializer};
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Raw {
        One(String),
        Many(Vec<String>),
    }
    let one = |s: String| {
        Variant::deserialize(s.as_str().into_deserializer()).map_err(
            |_: serde::de::value::Error| {
                D::Error::custom(format!("unknown variant `{s}`; {ALLOWED_VARIANTS}"))
            },
        )
    };
    match Raw::deserialize(d) {
        Ok(Raw::One(s)) => one(s).map(VariantSpec::One),
        Ok(Raw::Many(v)) => v
            .into_iter()
            .map(one)
            .collect::<Result<_, _>>()
            .map(VariantSpec::Many),
        Err(_) => Err(D::Error::custom(format!(
            "expected a variant name or a list of names; {ALLOWED_VARIANTS}"
        ))),
    }
}

fn identity() -> VariantSpec {
    VariantSpec::One(Variant::Identity)
}
fn margin() -> f64 {
    PerturbParams::default().mixing_margin
}

impl PerturbConfig {
    fn params(&self) -> PerturbParams {
        PerturbParams {
            variant: self.variant.clone(),
            sphere: self.sphere.clone(),
            deformation: self.deformation.clone(),
            noise: self.noise.clone(),
            per_frame: self.per_frame,
            mixing_margin: self.mixing_margin,
            seed: self.seed,
        }
    }
}

/// `"identity"`, `"sphere"`, `"deformation+noise"`, … in the order they are applied.
pub fn variant_label(v: &VariantSpec) -> String {
    let order = [
        (Variant::Deformation, "deformation"),
        (Variant::Noise, "noise"),
        (Variant::Sphere, "sphere"),
    ];
    let names: Vec<&str> = order
        .iter()
        .filter(|(k, _)| v.contains(*k))
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        "identity".into()
    } else {
        names.join("+")
    }
}

/// A stable 64-bit number for a sequence id (mixed into the perturbation streams).
fn id_number(id: &str) -> u64 {
    let h = blake3::hash(id.as_bytes());
    u64::from_le_bytes(h.as_bytes()[..8].try_into().expect("8 bytes"))
}

impl Stage for Perturb {
    type Config = PerturbConfig;
    const KIND: &'static str = "perturb";
    const OUTPUTS: &'static [ArtifactType] = &[schema::volume::TYPE];
    const VERSION: u32 = 1;
    const SEEDED: bool = true;
    const SUMMARY: &'static str =
        "symmetry-broken variants: dense spheres, smooth deformation, density noise, or identity";

    fn inputs(&self) -> &'static [InputSlot] {
        &[InputSlot {
            name: "volume",
            arity: Arity::One,
            required: true,
            accepts: &[schema::volume::TYPE],
            doc: "a lifted sequence",
        }]
    }

    fn outputs(&self) -> &'static [&'static str] {
        &["profile", "time"]
    }

    fn validate(&self, c: &PerturbConfig) -> Result<(), ParamError> {
        c.params()
            .validate()
            .map_err(|e| param_error(&e.parameter, &e))
    }

    fn run(&self, c: &PerturbConfig, ctx: &mut StageContext<'_>) -> Result<(), StageError> {
        let input = ctx.input("volume")?;
        let volume = Volume::open(input)?;
        if !volume.is_lazy() {
            return Err(StageError::failed(format!(
                "input `volume`: node `{}` holds voxels without a radial profile (variant `{}`), and \
                 perturb breaks the symmetry of a lifted sequence: bind `volume` to a `lift` or \
                 `perturb` stage",
                input.provenance().node,
                volume.attrs.variant
            )));
        }
        let seq = volume.lifted()?;
        let times = volume.time()?;
        let sequence = volume.attrs.sequence.clone().at(ctx.coords);
        let params = c.params();
        ctx.progress(0.0, "perturbing");
        let perts = perturb(&seq, &params, ctx.seed, id_number(&sequence.id))
            .map_err(|e| failed("perturb failed", e))?;
        let attrs = VolumeAttrs {
            variant: variant_label(&c.variant),
            perturbations: perts.clone(),
            perturb_params: Some(params),
            frames: volume.attrs.frames.clone(),
            physical: volume.attrs.physical,
            ..lazy_attrs(&seq, sequence)
        };
        write_volume(
            ctx,
            &seq,
            &times,
            c.materialize,
            |t| materialize_perturbed(&seq, &perts, t).map_err(|e| failed("materialize", e)),
            &attrs,
        )?;
        Ok(())
    }
}
