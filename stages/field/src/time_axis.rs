//! Time nodes: fields are stored at `n` nodes spread evenly over the training times and
//! interpolated linearly between them (clamped outside).
//!
//! The axis is either the frames' own times (absolute) or each sequence's *relative* time,
//! `(t − t_first)/(t_last − t_first)` over all its frames: with `time_unit = "growth"` every
//! sequence's frames sit at the same multiples of its own growth time, so relative time puts the
//! frames of every growth rate at the same stage of their evolution on one node, where absolute
//! time gives every growth rate nodes of its own.

use serde::{Deserialize, Serialize};

use crate::TrainingSet;

/// Evenly spaced time nodes over `[t_min, t_max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeAxis {
    /// First node.
    pub t_min: f64,
    /// Last node.
    pub t_max: f64,
    /// Number of nodes (≥ 1).
    pub nodes: usize,
    /// Nodes over each sequence's relative time (see the module's documentation) rather than
    /// its frames' times (models trained before this existed: `false`).
    /// Not written when `false`, so an absolute axis serialises as it did before.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub relative: bool,
}

/// Frame `t`'s position on a relative or an absolute axis.
fn key(relative: bool, times: &[f64], t: usize) -> f64 {
    if relative {
        relative_time(times, t)
    } else {
        times[t]
    }
}

/// Frame `t`'s relative time in a sequence with frame times `times`: 0 at its first frame, 1 at
/// its last (0 for a single frame).
pub fn relative_time(times: &[f64], t: usize) -> f64 {
    let (first, last) = (times[0], times[times.len() - 1]);
    if last > first {
        (times[t] - first) / (last - first)
    } else {
        0.0
    }
}

impl TimeAxis {
    /// `nodes` nodes (0: one per distinct frame time, at most 256) over the times of the
    /// frames of `set` that have a usable view (all its frames when none has one).
    ///
    /// With `relative`, the axis is the sequences' relative times (see [`relative_time`]).
    ///
    /// Nodes only span times some view constrains: a node at a time no training view saw would
    /// keep its initial value (a uniform half-heavy field) for ever, and every later frame
    /// would be rendered from it. Past the last node the field holds its last state.
    pub(crate) fn covering(set: &TrainingSet, nodes: usize, relative: bool) -> Self {
        let seen = |s: &crate::Sequence, t: usize| !s.usable_views(t).is_empty();
        let key = |s: &crate::Sequence, t: usize| key(relative, &s.times, t);
        let mut times: Vec<f64> = set
            .sequences
            .iter()
            .flat_map(|s| {
                (0..s.num_frames())
                    .filter(move |&t| seen(s, t))
                    .map(move |t| key(s, t))
            })
            .collect();
        if times.is_empty() {
            times = set
                .sequences
                .iter()
                .flat_map(|s| (0..s.num_frames()).map(move |t| key(s, t)))
                .collect();
        }
        times.sort_by(f64::total_cmp);
        if relative {
            // The same stage of two sequences may differ in its last bits.
            times.dedup_by(|a, b| (*a - *b).abs() <= 1e-9);
        } else {
            times.dedup();
        }
        let n = if nodes == 0 {
            times.len().min(256)
        } else {
            nodes
        };
        TimeAxis {
            t_min: times[0],
            t_max: *times.last().expect("non-empty"),
            nodes: n.max(1),
            relative,
        }
    }

    /// Where frame `t` of a sequence with frame times `times` sits on this axis.
    pub fn key(&self, times: &[f64], t: usize) -> f64 {
        key(self.relative, times, t)
    }

    /// `(i0, i1, w)` with the value at `t` equal to `(1 − w)·f[i0] + w·f[i1]`.
    pub fn weights(&self, t: f64) -> (usize, usize, f64) {
        if self.nodes <= 1 || self.t_max <= self.t_min {
            return (0, 0, 0.0);
        }
        let f = ((t - self.t_min) / (self.t_max - self.t_min) * (self.nodes - 1) as f64)
            .clamp(0.0, (self.nodes - 1) as f64);
        let i0 = (f.floor() as usize).min(self.nodes - 1);
        let i1 = (i0 + 1).min(self.nodes - 1);
        (i0, i1, f - i0 as f64)
    }

    /// `t` mapped to `[−1, 1]` over the node range (0 for a static axis).
    pub fn normalised(&self, t: f64) -> f64 {
        if self.t_max <= self.t_min {
            0.0
        } else {
            2.0 * (t - self.t_min) / (self.t_max - self.t_min) - 1.0
        }
    }
}
