//! The element types artifacts store, and the one place that dispatches on a stored type name.

use ndarray::ArrayD;
use serde_json::Value as Json;
use zarrs::array::DataType;

use crate::key::Digest;

/// Element types that artifacts store.
pub trait Elem:
    zarrs::array::Element + zarrs::array::ElementOwned + bytemuck::Pod + Send + Sync + 'static
{
    /// The Zarr data type name (`float32`, …).
    const NAME: &'static str;
    /// The Zarr data type.
    fn data_type() -> DataType;
    /// The fill value.
    fn fill() -> zarrs::array::builder::ArrayBuilderFillValue;
}

macro_rules! elem {
    ($t:ty, $name:literal, $dt:ident, $zero:expr) => {
        impl Elem for $t {
            const NAME: &'static str = $name;
            fn data_type() -> DataType {
                zarrs::array::data_type::$dt()
            }
            fn fill() -> zarrs::array::builder::ArrayBuilderFillValue {
                let z: $t = $zero;
                z.into()
            }
        }
    };
}
elem!(f32, "float32", float32, 0.0);
elem!(f64, "float64", float64, 0.0);
elem!(i64, "int64", int64, 0);
elem!(u32, "uint32", uint32, 0);
elem!(u8, "uint8", uint8, 0);

/// An array of any stored element type. Code that handles arrays whatever their type (verify,
/// copy into a release, compare) goes through this enum; [`AnyArray::read`] is the one place
/// that maps a stored type name to a Rust type.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyArray {
    /// `float32`.
    Float32(ArrayD<f32>),
    /// `float64`.
    Float64(ArrayD<f64>),
    /// `int64`.
    Int64(ArrayD<i64>),
    /// `uint32`.
    Uint32(ArrayD<u32>),
    /// `uint8`.
    Uint8(ArrayD<u8>),
}

/// Evaluates `$body` with `$a` bound to the typed array inside an
/// [`AnyArray`](crate::artifact::AnyArray), whatever its element type (`$body` is compiled once
/// per type).
#[macro_export]
macro_rules! with_any_array {
    ($any:expr, $a:ident => $body:expr) => {
        match $any {
            $crate::artifact::AnyArray::Float32($a) => $body,
            $crate::artifact::AnyArray::Float64($a) => $body,
            $crate::artifact::AnyArray::Int64($a) => $body,
            $crate::artifact::AnyArray::Uint32($a) => $body,
            $crate::artifact::AnyArray::Uint8($a) => $body,
        }
    };
}

impl AnyArray {
    /// Reads array `name` of `artifact`, whatever its stored type; an unknown type is an error.
    pub fn read(
        artifact: &super::ArtifactReader,
        name: &str,
    ) -> Result<Self, super::ArtifactError> {
        let rec = artifact.array_record(name)?;
        Ok(match rec.dtype.as_str() {
            "float32" => Self::Float32(artifact.read(name)?),
            "float64" => Self::Float64(artifact.read(name)?),
            "int64" => Self::Int64(artifact.read(name)?),
            "uint32" => Self::Uint32(artifact.read(name)?),
            "uint8" => Self::Uint8(artifact.read(name)?),
            other => {
                return Err(super::ArtifactError::BadArray {
                    path: artifact.dir().display().to_string(),
                    name: name.to_string(),
                    message: format!("has unknown type {other}"),
                });
            }
        })
    }

    /// The bytes one element of stored type `dtype` takes, if sdt stores that type.
    pub fn element_size(dtype: &str) -> Option<usize> {
        match dtype {
            "float64" | "int64" => Some(8),
            "float32" | "uint32" => Some(4),
            "uint8" => Some(1),
            _ => None,
        }
    }

    /// The stored type name.
    pub fn dtype(&self) -> &'static str {
        fn name<T: Elem>(_: &ArrayD<T>) -> &'static str {
            T::NAME
        }
        crate::with_any_array!(self, a => name(a))
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        crate::with_any_array!(self, a => a.shape())
    }

    /// The array's digest as [`super::array_digest`] computes it under `name`, `dims`, `attrs`.
    pub fn digest(
        &self,
        name: &str,
        dims: &[String],
        attrs: &serde_json::Map<String, Json>,
    ) -> Digest {
        crate::with_any_array!(self, a => {
            let shape: Vec<u64> = a.shape().iter().map(|&s| s as u64).collect();
            let std = a.as_standard_layout();
            super::array_digest(name, &shape, dims, attrs, std.as_slice().expect("standard layout"))
        })
    }

    /// Stores it at `path` of `store` as [`super::store_array`] does (chunks, zstd, dimension
    /// names, attributes).
    pub fn store(
        &self,
        store: &std::sync::Arc<zarrs::filesystem::FilesystemStore>,
        path: &str,
        dims: &[&str],
        attrs: serde_json::Map<String, Json>,
        zstd_level: i32,
    ) -> Result<(), (String, String)> {
        crate::with_any_array!(self, a => {
            let shape: Vec<u64> = a.shape().iter().map(|&s| s as u64).collect();
            let std = a.as_standard_layout();
            super::store_array(store, path, &shape, dims, std.as_slice().expect("standard layout"), attrs, zstd_level)
        })
    }

    /// The elements' bytes, little-endian, C order.
    pub fn to_le_bytes(&self) -> Vec<u8> {
        fn le<T: Elem>(a: &ArrayD<T>) -> Vec<u8> {
            let std = a.as_standard_layout();
            let data = std.as_slice().expect("standard layout");
            let mut out = Vec::with_capacity(std::mem::size_of_val(data));
            for x in data {
                let b = bytemuck::bytes_of(x);
                if cfg!(target_endian = "big") {
                    out.extend(b.iter().rev());
                } else {
                    out.extend_from_slice(b);
                }
            }
            out
        }
        crate::with_any_array!(self, a => le(a))
    }
}
