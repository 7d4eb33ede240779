//! sdt-xray (in progress).
