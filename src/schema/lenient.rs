//! Reading back JSON that a stage wrote with `serde_json` from a Rust value, which is lossy in
//! two ways: non-finite floats (NaN, ±∞) become `null`, and the stage may have removed some fields
//! (wall times: `seconds`, `elapsed_s`, so that reruns give identical bytes). [`from_value`]
//! deserialises such JSON into the writer's own type: `null` read as a float is NaN, and a
//! struct field named in `removed` that the JSON lacks reads as `0`.
//!
//! ```
//! # use sdt::schema::lenient::from_value;
//! #[derive(serde::Deserialize)]
//! struct Case { psnr: f64, seconds: f64, front: Option<f64> }
//! let v = serde_json::json!({ "psnr": null, "front": null });
//! let c: Case = from_value(&v, &["seconds"]).unwrap();
//! assert!(c.psnr.is_nan() && c.seconds == 0.0 && c.front.is_none());
//! ```

use serde::de::value::{F64Deserializer, StrDeserializer};
use serde::de::{
    self, DeserializeOwned, DeserializeSeed, Deserializer, IntoDeserializer, MapAccess, SeqAccess,
    Visitor,
};
use serde_json::Value as Json;

/// Deserialises `value` into `T`, reading `null` floats as NaN and missing struct fields named in
/// `removed` as `0` (an `Option` field that is `null` stays `None`).
///
/// # Errors
/// When `value` does not have `T`'s shape otherwise; the error names the path.
pub fn from_value<T: DeserializeOwned>(
    value: &Json,
    removed: &'static [&'static str],
) -> Result<T, serde_path_to_error::Error<serde_json::Error>> {
    serde_path_to_error::deserialize(Lenient { value, removed })
}

/// A `serde_json::Value` read leniently.
#[derive(Clone, Copy)]
struct Lenient<'a> {
    value: &'a Json,
    removed: &'static [&'static str],
}

impl<'a> Lenient<'a> {
    fn child(self, value: &'a Json) -> Self {
        Self { value, ..self }
    }
}

impl<'de> Deserializer<'de> for Lenient<'_> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Json::Null => v.visit_unit(),
            Json::Bool(b) => v.visit_bool(*b),
            Json::Number(n) => {
                if let Some(u) = n.as_u64() {
                    v.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    v.visit_i64(i)
                } else {
                    v.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Json::String(s) => v.visit_str(s),
            Json::Array(items) => v.visit_seq(Seq {
                items: items.iter(),
                parent: self,
            }),
            Json::Object(map) => v.visit_map(Map {
                entries: map.iter(),
                missing: Vec::new(),
                pending: None,
                parent: self,
            }),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Json::Null => v.visit_f64(f64::NAN),
            _ => self.deserialize_any(v),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Json::Null => v.visit_f32(f32::NAN),
            _ => self.deserialize_any(v),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Json::Null => v.visit_none(),
            _ => v.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        v: V,
    ) -> Result<V::Value, Self::Error> {
        v.visit_newtype_struct(self)
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        fields: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, Self::Error> {
        let Json::Object(map) = self.value else {
            return self.deserialize_any(v);
        };
        let missing = fields
            .iter()
            .copied()
            .filter(|f| self.removed.contains(f) && !map.contains_key(*f))
            .collect();
        v.visit_map(Map {
            entries: map.iter(),
            missing,
            pending: None,
            parent: self,
        })
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        name: &'static str,
        variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, Self::Error> {
        match self.value {
            Json::String(s) => v.visit_enum(
                IntoDeserializer::<serde_json::Error>::into_deserializer(s.as_str()),
            ),
            // Variants with content are read strictly (sdt's metrics have none).
            other => other.clone().deserialize_enum(name, variants, v),
        }
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map identifier ignored_any
    }
}

struct Seq<'a> {
    items: std::slice::Iter<'a, Json>,
    parent: Lenient<'a>,
}

impl<'de> SeqAccess<'de> for Seq<'_> {
    type Error = serde_json::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, Self::Error> {
        self.items
            .next()
            .map(|x| seed.deserialize(self.parent.child(x)))
            .transpose()
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

struct Map<'a> {
    entries: serde_json::map::Iter<'a>,
    /// Removed fields still to be supplied as 0, after the entries.
    missing: Vec<&'static str>,
    /// The value of the key just read: `Some(None)` for a missing field.
    pending: Option<Option<&'a Json>>,
    parent: Lenient<'a>,
}

impl<'de> MapAccess<'de> for Map<'_> {
    type Error = serde_json::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        if let Some((k, v)) = self.entries.next() {
            self.pending = Some(Some(v));
            return seed
                .deserialize(StrDeserializer::<serde_json::Error>::new(k))
                .map(Some);
        }
        match self.missing.pop() {
            Some(f) => {
                self.pending = Some(None);
                seed.deserialize(StrDeserializer::<serde_json::Error>::new(f))
                    .map(Some)
            }
            None => Ok(None),
        }
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, Self::Error> {
        match self.pending.take() {
            Some(Some(v)) => seed.deserialize(self.parent.child(v)),
            Some(None) => seed.deserialize(F64Deserializer::<serde_json::Error>::new(0.0)),
            None => Err(de::Error::custom(
                "a map value was asked for before its key",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;
    use serde_json::json;

    use super::from_value;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "snake_case")]
    enum Method {
        Fbp,
        SirtSupport,
    }

    #[derive(Debug, Deserialize)]
    struct Row {
        method: Method,
        psnr: f64,
        per_frame: Vec<f64>,
        front: Option<f64>,
        views: Vec<Vec<usize>>,
        seconds: f64,
        nested: Inner,
    }

    #[derive(Debug, Deserialize)]
    struct Inner {
        elapsed_s: f64,
        ssim: f32,
    }

    #[test]
    fn nulls_are_nan_removed_fields_are_zero_and_options_stay_none() {
        let v = json!({
            "method": "sirt_support", "psnr": null, "per_frame": [1.5, null, 3],
            "front": null, "views": [[0, 36], []], "nested": { "ssim": null },
        });
        let r: Row = from_value(&v, &["seconds", "elapsed_s"]).unwrap();
        assert_eq!(r.method, Method::SirtSupport);
        assert!(r.psnr.is_nan());
        assert_eq!(r.per_frame[0], 1.5);
        assert!(r.per_frame[1].is_nan());
        assert_eq!(r.per_frame[2], 3.0);
        assert_eq!(r.front, None);
        assert_eq!(r.views, vec![vec![0, 36], vec![]]);
        assert_eq!((r.seconds, r.nested.elapsed_s), (0.0, 0.0));
        assert!(r.nested.ssim.is_nan());
        let fbp: Method = from_value(&json!("fbp"), &[]).unwrap();
        assert_eq!(fbp, Method::Fbp);
    }

    #[test]
    fn other_missing_fields_and_wrong_types_are_errors_that_name_the_path() {
        // One missing field at a time: which of several is reported first depends on the map's
        // key order (serde_json's `preserve_order` may be on in the workspace).
        let v = json!({ "method": "fbp", "psnr": 1.0, "per_frame": [], "front": 2.0,
                        "views": [], "nested": { "ssim": 0.5, "elapsed_s": 0 } });
        let e = from_value::<Row>(&v, &[]).unwrap_err();
        assert!(e.to_string().contains("seconds"), "{e}");
        let v = json!({ "method": "fbp", "psnr": 1.0, "per_frame": [], "front": 2.0,
                        "views": [], "seconds": 1.0, "nested": { "ssim": 0.5 } });
        let e = from_value::<Row>(&v, &[]).unwrap_err();
        assert!(
            e.to_string().contains("nested") && e.to_string().contains("elapsed_s"),
            "{e}"
        );
        let v = json!({ "method": "fbp", "psnr": "x", "per_frame": [], "front": 2.0,
                        "views": [], "seconds": 1.0, "nested": { "ssim": 0.5, "elapsed_s": 0 } });
        let e = from_value::<Row>(&v, &[]).unwrap_err();
        assert_eq!(e.path().to_string(), "psnr");
    }
}
