//! The built-in simulator service (being wired).
