//! sdt-metrics (in progress).
