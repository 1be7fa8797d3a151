//! # wqm-tests: end-to-end tests across the wqm crates
//!
//! The tests live in `tests/tests/`; this library is empty on purpose. Each test states one
//! claim about the assembled system (robot description, CLI, and later simulator, controllers,
//! policies and comparisons working together).
#![warn(missing_docs)]
