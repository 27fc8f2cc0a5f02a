//! The reasoning service (being built).
