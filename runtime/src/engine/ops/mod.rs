//! One file per op kind, each running its op on the arena: called only from the dispatch in
//! `Model::exec` (`engine/mod.rs`).

pub(super) mod activation;
pub(super) mod add;
pub(super) mod conv;
pub(super) mod dense;
pub(super) mod flatten;
pub(super) mod pool;
