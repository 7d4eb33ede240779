//! sdt-field (in progress).
