#!/usr/bin/env bash
# Create a virtual environment in the repository with a full CPU stack plus t2r-plugin
# (editable). T2R_STACK picks the stack (README "Installation"):
#
#   default        .venv                Python 3.11, torch 2.13 CPU, numpy 2, transformers 5
#   openmmlab-2.1  .venv-openmmlab-2.1  Python 3.10, torch 2.1.2, numpy 1.26, transformers 4.55:
#                                       the last prebuilt OpenMMLab stack (mmcv 2.1.0's wheels
#                                       exist for torch <= 2.1), what most mmdet3d 1.4 users run
#
# T2R_VENV overrides the folder, PYTHON the interpreter, T2R_CACHE the wheel cache.
# Options (nothing is installed): --print prints the resolved settings; --check exits 0 if the
# stack's environment is set up and current (its stamp matches), else 1 saying why.
#
# Idempotent: a second run with unchanged requirement files only checks a stamp and returns.
# mmcv 2.1.0 has no prebuilt wheels on PyPI, so it is compiled once per stack (about 12
# minutes on two idle cores for the default stack) and its wheel is cached in
# $T2R_CACHE/wheels (default ~/.cache/t2r-plugin): the default stack's at the top, each other
# stack's in a subfolder named after it, so wheels of different torch builds never mix.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
script="$repo/scripts/setup.sh"
cache="${T2R_CACHE:-$HOME/.cache/t2r-plugin}"
stack="${T2R_STACK:-default}"
mode="${1:-install}"

die() { printf 'setup: %s\n' "$*" >&2; exit 2; }
log() { printf '[setup %s] %s\n' "$(date +%H:%M:%S)" "$*"; }

case "$mode" in
  install | --print | --check) ;;
  *) die "unknown option '$mode' (known: --print, --check)" ;;
esac

# Everything that differs between stacks. torch_nodeps is installed with --no-deps first, then
# build (torch's own requirements and the mmcv build tools) with dependencies.
case "$stack" in
  default)
    venv_default="$repo/.venv"
    python_default=python3.11
    reqs="$repo/requirements"
    wheels="$cache/wheels"
    torch_nodeps=()
    torch_note=""
    # The CPU build from /opt/wheels or the index (a plain 'torch' may resolve to a multi-GB
    # CUDA build), and a setuptools that torch accepts (>=77) and that still ships
    # pkg_resources (<81), which mmcv's setup.py imports.
    build=("torch==2.13.0" "setuptools>=77,<81" wheel "numpy>=2.0,<2.5" ninja)
    ;;
  openmmlab-2.1)
    venv_default="$repo/.venv-openmmlab-2.1"
    python_default=python3.10
    reqs="$repo/requirements/openmmlab-2.1"
    wheels="$cache/wheels/openmmlab-2.1"
    # torch 2.1.2's CUDA build from PyPI without the NVIDIA libraries nothing loads on CPU
    # (why: requirements/openmmlab-2.1/torch.txt).
    torch_nodeps=(-r "$reqs/torch.txt")
    build=(-r "$reqs/build.txt")
    torch_note="pip will say torch misses triton, nvidia-cusolver and nvidia-cuda-nvrtc: left out on purpose (requirements/openmmlab-2.1/torch.txt)"
    ;;
  *) die "unknown T2R_STACK '$stack' (known: default, openmmlab-2.1)" ;;
esac
venv="${T2R_VENV:-$venv_default}"
python="${PYTHON:-$python_default}"
want_py="${python_default#python}"

# Everything that decides what gets installed goes into the stamp: this script, pyproject.toml
# and the stack's requirement files (requirements/nodeps.txt is shared by both stacks).
stamp_files=("$script" "$repo/pyproject.toml" "$repo/requirements/nodeps.txt" "$reqs/"*.txt)
stamp_src="$(cat "${stamp_files[@]}" | sha256sum | cut -c1-16)"
stamp="$venv/.t2r-setup-$stack-$stamp_src"

case "$mode" in
  --print)
    printf 'stack=%s\nvenv=%s\npython=%s\nrequirements=%s\nwheels=%s\nstamp=%s\n' \
      "$stack" "$venv" "$python" "$reqs" "$wheels" "$stamp"
    exit 0
    ;;
  --check)
    if [[ -f "$stamp" ]]; then
      echo "setup: $stack stack is set up and current ($venv)"
      exit 0
    elif [[ -x "$venv/bin/python" ]]; then
      echo "setup: $stack stack in $venv is out of date (no stamp for the current requirement files)"
    else
      echo "setup: $stack stack is not set up ($venv does not exist)"
    fi
    exit 1
    ;;
esac

if [[ -f "$stamp" ]]; then
  log "environment up to date ($venv)"
  exit 0
fi
start=$SECONDS

if [[ ! -x "$venv/bin/python" ]]; then
  # A pyenv shim on PATH may exist and still refuse to run (that version not selected), so the
  # interpreter must run; without PYTHON, pyenv's own installs are tried next.
  if ! "$python" -c '' >/dev/null 2>&1; then
    found=""
    if [[ -z "${PYTHON:-}" ]]; then
      found="$(ls "$HOME"/.pyenv/versions/"$want_py".*/bin/"$python" 2>/dev/null | tail -n1 || true)"
    fi
    [[ -n "$found" ]] || die "$python does not run (the $stack stack needs Python $want_py; set PYTHON)"
    python="$found"
  fi
  got_py="$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  [[ "$got_py" == "$want_py" ]] || die "$python is Python $got_py; the $stack stack needs $want_py"
  log "creating $venv with $python (Python $got_py)"
  "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check)

log "installing torch (CPU) and build tools"
[[ -z "$torch_note" ]] || log "$torch_note"
if ((${#torch_nodeps[@]})); then
  "${pip[@]}" install -q --no-deps "${torch_nodeps[@]}"
fi
"${pip[@]}" install -q "${build[@]}"
"$venv/bin/python" -c "import torch; torch.nn.Conv2d(1, 1, 3)(torch.ones(1, 1, 4, 4)); \
print('torch', torch.__version__, 'runs on CPU')"

mkdir -p "$wheels"
mmcv_whl="$(ls "$wheels"/mmcv-2.1.0-*.whl 2>/dev/null | head -n1 || true)"
if [[ -z "$mmcv_whl" ]]; then
  log "building mmcv 2.1.0 with CPU ops (one time, ~12 min on 2 idle cores; cached in $wheels)"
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
"${pip[@]}" install -q "$mmcv_whl" -r "$reqs/stack.txt"
"${pip[@]}" install -q --no-deps -r "$repo/requirements/nodeps.txt"
log "installing t2r-plugin (editable)"
"${pip[@]}" install -q --no-deps --no-build-isolation -e "$repo"

log "checking the stack"
"$venv/bin/python" -c "import mmcv.ops, mmdet3d.models, spconv.pytorch, transformers; print('stack ready')"
rm -f "$venv"/.t2r-setup-*
touch "$stamp"
log "done in $((SECONDS - start)) s ($stack stack, $venv)"
