//! Build plumbing, no code. Its dependencies carry the features `cargo test --workspace`
//! enables, so that the packages also built on their own (xtask, capl-py) compile every
//! dependency once for both builds. See `Cargo.toml`.
#![no_std]
