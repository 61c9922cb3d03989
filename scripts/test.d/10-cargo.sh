#!/usr/bin/env bash
# All Rust unit, property and integration tests of the workspace.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo test --workspace --locked
