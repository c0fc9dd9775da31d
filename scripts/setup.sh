#!/usr/bin/env bash
# Create .venv in the repository and install the full CPU stack plus t2r-plugin (editable).
#
# Idempotent: a second run with unchanged requirement files only checks a stamp and returns.
# mmcv 2.1.0 has no prebuilt wheels on PyPI, so it is compiled once (about 12 minutes on two
# cores) and its wheel is cached in $T2R_CACHE (default ~/.cache/t2r-plugin), outside the repo.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${T2R_VENV:-$repo/.venv}"
cache="${T2R_CACHE:-$HOME/.cache/t2r-plugin}"
python="${PYTHON:-python3.11}"
wheels="$cache/wheels"
mkdir -p "$wheels"

log() { printf '[setup %s] %s\n' "$(date +%H:%M:%S)" "$*"; }

# Everything that decides what gets installed goes into the stamp.
stamp_src="$(cat "$repo/requirements/"*.txt "$repo/pyproject.toml" "$0" | sha256sum | cut -c1-16)"
stamp="$venv/.t2r-setup-$stamp_src"
if [[ -f "$stamp" ]]; then
  log "environment up to date ($venv)"
  exit 0
fi

if [[ ! -x "$venv/bin/python" ]]; then
  log "creating $venv with $python"
  "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check)

# torch first (the CPU build: a plain 'torch' may resolve to a multi-GB CUDA build), and a
# setuptools that torch accepts (>=77) and that still ships pkg_resources (<81), which
# mmcv's setup.py imports.
log "installing torch (CPU) and build tools"
"${pip[@]}" install -q "torch==2.13.0" "setuptools>=77,<81" wheel "numpy>=2.0,<2.5" ninja

mmcv_whl="$(ls "$wheels"/mmcv-2.1.0-*.whl 2>/dev/null | head -n1 || true)"
if [[ -z "$mmcv_whl" ]]; then
  log "building mmcv 2.1.0 with CPU ops (one time, ~12 min on 2 cores; cached in $wheels)"
  tmp="$(mktemp -d)"
  MMCV_WITH_OPS=1 FORCE_CUDA=0 MAX_JOBS="${MAX_JOBS:-$(nproc)}" \
    "${pip[@]}" wheel -q --no-deps --no-build-isolation -w "$tmp" "mmcv==2.1.0"
  mv "$tmp"/mmcv-2.1.0-*.whl "$wheels/"
  rm -rf "$tmp"
  mmcv_whl="$(ls "$wheels"/mmcv-2.1.0-*.whl | head -n1)"
else
  log "reusing cached $mmcv_whl"
fi

log "installing mmcv, the OpenMMLab stack and tools"
"${pip[@]}" install -q "$mmcv_whl" -r "$repo/requirements/stack.txt"
"${pip[@]}" install -q --no-deps -r "$repo/requirements/nodeps.txt"
log "installing t2r-plugin (editable)"
"${pip[@]}" install -q --no-deps --no-build-isolation -e "$repo"

log "checking the stack"
"$venv/bin/python" -c "import mmcv.ops, mmdet3d.models, spconv.pytorch, transformers; print('stack ready')"
rm -f "$venv"/.t2r-setup-*
touch "$stamp"
log "done"
