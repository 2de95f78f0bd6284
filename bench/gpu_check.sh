#!/usr/bin/env bash
# The device check in one command, for a GPU machine whose image has torch (CUDA), numba, numpy, scipy and
# matplotlib but no package index: installs evo-ued and its missing pure-Python dependencies from a
# wheels folder, prints bench/gpu_check.py's tables, then runs the gpu-marked tests.
#   bench/gpu_check.sh [WHEELS_DIR]     (default: .whl; bench/README.md says how to fill it)
# About 5-8 minutes on one H100 with 16 CPU cores at the defaults; GPU_CHECK_ARGS passes options to
# gpu_check.py (e.g. GPU_CHECK_ARGS="--concurrent 1,4 --learn-updates 30" for a shorter check).
set -euo pipefail
cd "$(dirname "$0")/.."
wheels=${1:-.whl}
site=${GPU_CHECK_SITE:-/tmp/evo-ued-site}
ls "$wheels"/*.whl >/dev/null 2>&1 || { echo "gpu_check.sh: no wheels in $wheels (see bench/README.md)" >&2; exit 2; }
# evo-ued itself from this tree: a wheel, so that operators/ and fitness/ install as evo_ued.operators/.fitness.
python3 -m pip wheel -q --no-deps --no-build-isolation --no-index -w /tmp/evo-ued-wheel . >/dev/null
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" \
  "$wheels"/*.whl /tmp/evo-ued-wheel/evo_ued-*.whl
export PYTHONPATH=$site${PYTHONPATH:+:$PYTHONPATH} PYTHONUNBUFFERED=1
python3 -c 'import torch, evo_ued; assert torch.cuda.is_available(), "no CUDA"; print("evo-ued", evo_ued.__version__, "torch", torch.__version__, torch.cuda.get_device_name(0))'
mkdir -p "${OUT:-/tmp}"
python3 bench/gpu_check.py --json "${OUT:-/tmp}/gpu_check.json" ${GPU_CHECK_ARGS:-}
python3 -m pytest -q -p no:cacheprovider -m gpu tests/test_device.py
