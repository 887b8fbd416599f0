#!/usr/bin/env bash
# Runs locally exactly what CI runs after installation: formatting, lints, the README's test command,
# and the wheel check. Usage: scripts/check.sh   (after `pip install -e '.[dev]'`)
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all --check

step "cargo clippy (warnings denied)"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "tests: the README's test command"
cargo test --locked && python -m pytest

step "wheel: build, install into a clean environment without Rust, import"
scripts/check-wheel.sh
