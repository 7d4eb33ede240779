//! sdt-hydro (in progress).
