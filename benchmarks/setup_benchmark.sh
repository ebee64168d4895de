#!/usr/bin/env bash
# First-time set-up on a fresh clone, with empty package caches: `make`'s locked uv install against a plain
# `pip install -e '.[dev]'` of the same pyproject.toml, then the seconds until `dse serve` answers /health.
#
#   bash benchmarks/setup_benchmark.sh
#
# Both installs download every package; run them one after the other in one invocation and compare the ratio.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=$(mktemp -d)
trap 'pkill -f "dse serve --host 127.0.0.1 --port 8765" || true; rm -rf "$work"' EXIT
seconds() { python3 -c "import sys; print(f'{float(sys.argv[2]) - float(sys.argv[1]):.1f}')" "$@"; }

git clone -q "$repo" "$work/clone"
cd "$work/clone"
echo "load $(cut -d' ' -f1-3 /proc/loadavg)"

start=$(date +%s.%N)
UV_CACHE_DIR="$work/uv-cache" PIP_NO_CACHE_DIR=1 make .venv/.installed > "$work/make.log" 2>&1
echo "make (uv sync --locked, uv itself included): $(seconds "$start" "$(date +%s.%N)") s"

start=$(date +%s.%N)
python3 -m venv "$work/pip-venv"
PIP_NO_CACHE_DIR=1 "$work/pip-venv/bin/pip" install --quiet -e '.[dev]' > "$work/pip.log" 2>&1
echo "pip install -e '.[dev]' (unlocked): $(seconds "$start" "$(date +%s.%N)") s"

start=$(date +%s.%N)
.venv/bin/dse serve --host 127.0.0.1 --port 8765 > "$work/serve.log" 2>&1 &
until curl -sf http://127.0.0.1:8765/health > /dev/null; do sleep 0.1; done
echo "dse serve answers /health after: $(seconds "$start" "$(date +%s.%N)") s"
