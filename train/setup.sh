#!/usr/bin/env bash
# Creates the training environment once, from PyPI only, and prints its path.
#
#   bash train/setup.sh           create it if needed (first time: ~3 GB of wheels, a few minutes)
#   bash train/setup.sh --check   print its path if it exists, else exit 3 (creates nothing)
#
# The environment is a virtualenv of train/requirements.lock (every package pinned) in a
# machine-level cache, named by the hash of the lock's pinned lines, so that every checkout and
# every CI run on the machine reuses it and a changed pin makes a new one:
#   ${SEMGRID_TRAIN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/semgrid}/train-env-<hash>
# Run the package with train/python (it sets PYTHONPATH to this checkout's train/):
#   train/python -m semgrid_train --help
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
lock="$here/requirements.lock"
# Named by the pinned lines only: a changed comment reuses the environment.
hash=$(grep -v '^#' "$lock" | sha256sum | cut -c1-16)
base="${SEMGRID_TRAIN_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/semgrid}"
env="$base/train-env-$hash"
if [ -x "$env/bin/python" ] && [ -f "$env/.semgrid-complete" ]; then
    echo "$env"
    exit 0
fi
if [ "${1:-}" = "--check" ]; then
    exit 3
fi
python=${PYTHON:-python3}
echo "semgrid: creating the training environment in $env (once; ~3 GB from PyPI)" >&2
mkdir -p "$base"
# A half-made environment (killed install) is removed and made again.
rm -rf "$env"
"$python" -m venv "$env"
"$env/bin/python" -m pip install --quiet --disable-pip-version-check --require-virtualenv \
    --no-input --progress-bar off -r "$lock" >&2
touch "$env/.semgrid-complete"
echo "semgrid: training environment ready" >&2
echo "$env"
