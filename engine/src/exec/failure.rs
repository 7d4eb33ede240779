//! Why a node failed, as a type: what the scheduler's retries, the run record and `sdt run`'s
//! messages see. The variant says whether a retry can help.

use serde::{Deserialize, Serialize};

use crate::artifact::ArtifactError;
use crate::stage::StageError;

/// Why a node failed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum NodeError {
    /// The stage reported a failure: the same inputs fail again.
    #[error("{message}")]
    Stage {
        /// What went wrong.
        message: String,
    },
    /// A parameter does not fit the data the stage received: the same inputs fail again.
    #[error("parameter `{parameter}`: {message}")]
    BadParameter {
        /// The parameter, named as the pipeline file names it.
        parameter: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The stage panicked (a bug: it panics again).
    #[error("stage panicked: {message}")]
    Panic {
        /// The panic message.
        message: String,
    },
    /// The run was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// Reading or writing files failed (a full disk, a network filesystem): may be transient.
    #[error("{message}")]
    Io {
        /// What was being done, and the cause.
        message: String,
    },
    /// The job running the node was lost (killed for time or memory, its host failed, it left
    /// the queue without a result): may be transient.
    #[error("{message}")]
    LostJob {
        /// What the cluster said.
        message: String,
    },
    /// The executor could not hand the node over (e.g. `sbatch` failed): may be transient.
    #[error("could not submit: {message}")]
    Submit {
        /// The executor's message.
        message: String,
    },
}

impl NodeError {
    /// Whether a retry can help: I/O failures, lost jobs and failed submissions; never a stage
    /// failure, a bad parameter, a panic or a cancellation.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            NodeError::Io { .. } | NodeError::LostJob { .. } | NodeError::Submit { .. }
        )
    }

    /// The variant's name as it is serialised (`stage`, `bad_parameter`, …).
    pub fn kind(&self) -> &'static str {
        match self {
            NodeError::Stage { .. } => "stage",
            NodeError::BadParameter { .. } => "bad_parameter",
            NodeError::Panic { .. } => "panic",
            NodeError::Cancelled => "cancelled",
            NodeError::Io { .. } => "io",
            NodeError::LostJob { .. } => "lost_job",
            NodeError::Submit { .. } => "submit",
        }
    }

    /// The same error with `context` (e.g. the cluster job that ran the node) before its
    /// message.
    #[must_use]
    pub fn with_context(self, context: &str) -> Self {
        let pre = |m: String| format!("{context}: {m}");
        match self {
            NodeError::Stage { message } => NodeError::Stage {
                message: pre(message),
            },
            NodeError::BadParameter { parameter, message } => NodeError::BadParameter {
                parameter,
                message: pre(message),
            },
            NodeError::Panic { message } => NodeError::Panic {
                message: pre(message),
            },
            NodeError::Cancelled => NodeError::Cancelled,
            NodeError::Io { message } => NodeError::Io {
                message: pre(message),
            },
            NodeError::LostJob { message } => NodeError::LostJob {
                message: pre(message),
            },
            NodeError::Submit { message } => NodeError::Submit {
                message: pre(message),
            },
        }
    }

    /// An I/O failure with context.
    pub fn io(context: impl std::fmt::Display, e: impl std::fmt::Display) -> Self {
        NodeError::Io {
            message: format!("{context}: {e}"),
        }
    }

    /// The line `sdt exec-node` writes to its log so that the submitting side learns the typed
    /// cause: [`NodeError::LOG_PREFIX`] then the JSON.
    pub fn log_line(&self) -> String {
        format!(
            "{}{}",
            Self::LOG_PREFIX,
            serde_json::to_string(self).expect("a NodeError serialises")
        )
    }

    /// The prefix of [`NodeError::log_line`].
    pub const LOG_PREFIX: &'static str = "sdt-node-error: ";

    /// The last [`NodeError::log_line`] in a log, if any.
    pub fn from_log(log: &str) -> Option<Self> {
        log.lines()
            .rev()
            .find_map(|l| l.trim().strip_prefix(Self::LOG_PREFIX))
            .and_then(|j| serde_json::from_str(j).ok())
    }
}

impl From<StageError> for NodeError {
    fn from(e: StageError) -> Self {
        match e {
            StageError::Artifact(a) => a.into(),
            StageError::Failed(message) => NodeError::Stage { message },
            StageError::BadParameter(p) => NodeError::BadParameter {
                parameter: p.parameter,
                message: p.message,
            },
            StageError::Io(message) => NodeError::Io { message },
            StageError::Cancelled => NodeError::Cancelled,
        }
    }
}

impl From<ArtifactError> for NodeError {
    fn from(e: ArtifactError) -> Self {
        match e {
            // Reading or writing the store: the filesystem may recover.
            ArtifactError::Io { .. } | ArtifactError::Zarr { .. } => NodeError::Io {
                message: e.to_string(),
            },
            // What the stage asked for is not there or is malformed: it asks again.
            _ => NodeError::Stage {
                message: e.to_string(),
            },
        }
    }
}

impl From<crate::Error> for NodeError {
    fn from(e: crate::Error) -> Self {
        match e {
            crate::Error::Artifact(a) => a.into(),
            other => NodeError::Io {
                message: other.to_string(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_io_lost_jobs_and_submissions_are_transient() {
        let m = || "x".to_string();
        assert!(NodeError::Io { message: m() }.is_transient());
        assert!(NodeError::LostJob { message: m() }.is_transient());
        assert!(NodeError::Submit { message: m() }.is_transient());
        assert!(!NodeError::Stage { message: m() }.is_transient());
        assert!(
            !NodeError::BadParameter {
                parameter: m(),
                message: m()
            }
            .is_transient()
        );
        assert!(!NodeError::Panic { message: m() }.is_transient());
        assert!(!NodeError::Cancelled.is_transient());
    }

    #[test]
    fn the_log_line_round_trips_and_the_last_one_wins() {
        let a = NodeError::Io {
            message: "disk full".into(),
        };
        let b = NodeError::BadParameter {
            parameter: "noise.i0".into(),
            message: "must be > 0".into(),
        };
        let log = format!(
            "started\n{}\nmore output\n  {}  \n",
            a.log_line(),
            b.log_line()
        );
        assert_eq!(NodeError::from_log(&log), Some(b));
        assert_eq!(NodeError::from_log("nothing here"), None);
        let j = serde_json::to_value(&a).unwrap();
        assert_eq!(j["kind"], "io");
        assert_eq!(a.kind(), "io");
    }
}
