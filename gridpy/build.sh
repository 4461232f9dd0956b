#!/usr/bin/env bash
# Builds the Python binding (the module `semgrid`) into this checkout, for train/python and the
# tests:  bash gridpy/build.sh   ->  target/gridpy/site/semgrid
#
# It runs `pip install ./gridpy` (maturin, the PEP 517 backend, compiles the crate in release
# mode) with the training environment's pip (bash train/setup.sh), into target/gridpy/site
# rather than into that shared environment, with its own cargo target directory
# (target/gridpy/cargo) so that it can run while another cargo command holds target/.
# In your own Python environment, `pip install ./gridpy` from the repository root is all it takes.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
env=$(bash "$root/train/setup.sh")
site="$root/target/gridpy/site"
export CARGO_TARGET_DIR="$root/target/gridpy/cargo"
# A fresh directory each time: a half-written install is never left in place of a good one.
tmp=$(mktemp -d "$root/target/gridpy/.site.XXXXXX" 2>/dev/null || { mkdir -p "$root/target/gridpy"; mktemp -d "$root/target/gridpy/.site.XXXXXX"; })
trap 'rm -rf "$tmp"' EXIT
"$env/bin/python" -m pip install --quiet --disable-pip-version-check --no-input --no-deps --target "$tmp" "$root/gridpy" >&2
rm -rf "$site.old"
[ -d "$site" ] && mv "$site" "$site.old"
mv "$tmp" "$site"
rm -rf "$site.old"
echo "$site"
