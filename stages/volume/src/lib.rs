//! sdt-volume (in progress).
