#!/usr/bin/env bash
# Builds the abi3 wheel and checks that it installs and works in a fresh virtual environment with no
# Rust toolchain on PATH. The environment sees the machine's site-packages (numpy, torch) so that torch
# is not downloaded again; the wheel itself is installed with --no-deps and must shadow any other p3.
set -euo pipefail
cd "$(dirname "$0")/.."

rm -rf dist
maturin build --release --locked -o dist
wheels=(dist/p3-*-cp311-abi3-*.whl)
[ "${#wheels[@]}" -eq 1 ] || { echo "expected one abi3 wheel, got: ${wheels[*]}"; exit 1; }

venv=$(mktemp -d)/venv
python -m venv --system-site-packages "$venv"
"$venv/bin/python" -m pip install --quiet --no-deps --force-reinstall "${wheels[0]}"

# Only the venv and the system's basic tools on PATH: no cargo, rustc or maturin.
clean_path="$venv/bin:/usr/bin:/bin"
if PATH="$clean_path" command -v cargo >/dev/null; then
    echo "cargo is still on the clean PATH"; exit 1
fi
cd "$(mktemp -d)"
PATH="$clean_path" "$venv/bin/python" - "$venv" <<'PY'
import sys

import numpy as np

import p3

venv = sys.argv[1]
assert p3.__file__.startswith(venv), f"imported p3 from {p3.__file__}, not from the wheel in {venv}"
ws = p3.Workspace()
cams = p3.cameras.ravens_default()
depths = [np.full(c.image_size, 0.9, np.float32) for c in cams]
colors = [np.zeros((*c.image_size, 3), np.uint8) for c in cams]
height, _ = p3.projection.fuse(cams, colors, depths, ws)
assert height.shape == ws.shape
assert (p3.SE2(1, 2, 0.5) @ p3.SE2(1, 2, 0.5).inverse()).x < 1e-12
# Package data: the teaching page ships inside the wheel.
from importlib import resources
assert resources.files("p3.teach").joinpath("static/teach.html").read_text().startswith("<!doctype html>")
print(f"wheel OK: p3 {p3.__version__} from {p3.__file__}")
PY
PATH="$clean_path" "$venv/bin/p3" --help >/dev/null
echo "wheel OK: the p3 console script runs"
