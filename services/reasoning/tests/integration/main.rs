//! The package's integration tests, one test binary (each file a module): one link
//! and one copy of the dependencies' generic code instead of one per file.
//! `cargo test -p PKG --test integration MODULE::` runs one file's tests.

mod common;

mod decompose_table;
mod full_path;
mod reply_styles;
