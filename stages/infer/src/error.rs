//! The error type of the inference crate.

/// Why an inference, a forecast or a baseline could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InferError {
    /// A setting of the setup or of the configuration is out of range.
    #[error("parameter `{parameter}` = {value} is out of range: allowed {allowed}")]
    Param {
        /// The name of the setting (as in a pipeline file, e.g. `levels[0].nr`).
        parameter: String,
        /// The offending value, as text.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The observation is malformed (shapes, times, mask).
    #[error("invalid observation: {0}")]
    Observation(String),
    /// The setup describes something the axisymmetric forward model cannot reproduce.
    #[error("unsupported setup: {0}")]
    Unsupported(String),
    /// The simulation at the starting point, or of the forecast, failed.
    #[error("simulation at atwood = {atwood}, g = {g}, ka0 = {ka0} failed: {source}")]
    Simulation {
        /// Atwood number of the failed run.
        atwood: f64,
        /// Gravity of the failed run.
        g: f64,
        /// k·a0 of the failed run.
        ka0: f64,
        /// The solver's error.
        source: sdt_hydro::HydroError,
    },
    /// Lifting or projecting the simulated frames failed.
    #[error("forward model: {0}")]
    Forward(String),
    /// No candidate of the global start could be simulated.
    #[error(
        "no start candidate could be simulated ({tried} tried); widen `bounds` or check the setup"
    )]
    NoStart {
        /// Candidates tried.
        tried: usize,
    },
}

impl InferError {
    pub(crate) fn param(
        parameter: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self::Param {
            parameter: parameter.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl From<sdt_volume::VolumeError> for InferError {
    fn from(e: sdt_volume::VolumeError) -> Self {
        Self::Forward(e.to_string())
    }
}

impl From<sdt_xray::XrayError> for InferError {
    fn from(e: sdt_xray::XrayError) -> Self {
        Self::Forward(e.to_string())
    }
}
