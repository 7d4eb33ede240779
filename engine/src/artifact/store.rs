//! How arrays are stored: chunks, codecs, names.

use std::sync::Arc;

use serde_json::Value as Json;
use zarrs::array::ArrayBuilder;
use zarrs::filesystem::FilesystemStore;

use super::{ArtifactError, Elem};

/// Chunks are cut so that none is much larger than this many bytes.
const TARGET_CHUNK_BYTES: usize = 4 << 20;

pub(crate) fn check_name(name: &str) -> Result<(), ArtifactError> {
    let ok = !name.is_empty()
        && name != "files"
        && name != "sdt"
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ArtifactError::BadName(name.to_string()))
    }
}

/// Writes one array at `path` of `store` the way every sdt artifact and release stores arrays:
/// [`chunk_shape`] chunks, zstd at `zstd_level`, dimension names, attributes, no zarrs-specific
/// metadata. An error is `(what was being done, the cause)`.
pub fn store_array<T: Elem>(
    store: &Arc<FilesystemStore>,
    path: &str,
    shape: &[u64],
    dims: &[&str],
    data: &[T],
    attrs: serde_json::Map<String, Json>,
    zstd_level: i32,
) -> Result<(), (String, String)> {
    let array = create_array::<T>(store, path, shape, dims, attrs, zstd_level)?;
    if !data.is_empty() {
        array
            .store_array_subset(&array.subset_all(), data)
            .map_err(|e| fail(path, "writing array")(&e))?;
    }
    Ok(())
}

fn fail(path: &str, what: &str) -> impl Fn(&dyn std::fmt::Display) -> (String, String) {
    let context = format!("{what} {}", path.trim_start_matches('/'));
    move |e: &dyn std::fmt::Display| (context.clone(), e.to_string())
}

/// Creates the array of [`store_array`] (its metadata written, no chunk yet), for writing in
/// pieces.
pub(crate) fn create_array<T: Elem>(
    store: &Arc<FilesystemStore>,
    path: &str,
    shape: &[u64],
    dims: &[&str],
    attrs: serde_json::Map<String, Json>,
    zstd_level: i32,
) -> Result<zarrs::array::Array<FilesystemStore>, (String, String)> {
    let chunks = chunk_shape(shape, std::mem::size_of::<T>());
    let mut builder = ArrayBuilder::new(shape.to_vec(), chunks, T::data_type(), T::fill());
    builder
        .bytes_to_bytes_codecs(vec![Arc::new(zarrs::array::codec::ZstdCodec::new(
            zstd_level, false,
        ))])
        .dimension_names(Some(dims.to_vec()))
        .attributes(attrs);
    let array = builder
        .build(store.clone(), path)
        .map_err(|e| fail(path, "creating array")(&e))?;
    let opts = zarrs::array::ArrayMetadataOptions::default().with_include_zarrs_metadata(false);
    array
        .store_metadata_opt(&opts)
        .map_err(|e| fail(path, "writing metadata of")(&e))?;
    Ok(array)
}

/// Writes `data`, the elements of `slabs` consecutive indices of `array`'s first axis starting
/// at `first`, row-major.
pub(crate) fn store_slabs<T: Elem>(
    array: &zarrs::array::Array<FilesystemStore>,
    path: &str,
    first: u64,
    slabs: u64,
    data: &[T],
) -> Result<(), (String, String)> {
    let mut ranges: Vec<std::ops::Range<u64>> = array.shape().iter().map(|&s| 0..s).collect();
    ranges[0] = first..first + slabs;
    let subset = zarrs::array::ArraySubset::new_with_ranges(&ranges);
    array
        .store_array_subset(&subset, data)
        .map_err(|e| fail(path, "writing slabs of")(&e))
}

/// Chunk shape: whole trailing axes, leading axes cut until a chunk is about
/// `TARGET_CHUNK_BYTES` (4 MiB).
pub fn chunk_shape(shape: &[u64], elem_bytes: usize) -> Vec<u64> {
    let mut chunk: Vec<u64> = shape.iter().map(|&s| s.max(1)).collect();
    let bytes = |c: &[u64]| c.iter().product::<u64>() as usize * elem_bytes;
    for axis in 0..chunk.len() {
        while chunk[axis] > 1 && bytes(&chunk) > TARGET_CHUNK_BYTES {
            chunk[axis] = chunk[axis].div_ceil(2);
        }
    }
    chunk
}
