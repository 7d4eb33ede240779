//! sdt-field (in progress).
mod config;
mod data;
mod error;
pub mod loss;
pub mod operator;
pub mod physics;
pub mod project_op;
pub mod time_axis;
pub use config::*;
pub use data::*;
pub use error::{FieldError, ParamError};
