#!/usr/bin/env bash
# The installed package, not the clone: build the wheel, install it non-editable into a fresh venv, and
# from a folder outside the clone run `evo-ued --help`, a tiny `evo-ued run` and `evo-ued eval` of it.
#   bench/wheel_check.sh [PYTHON_WITH_DEPS]     (default: .venv/bin/python, the README's test venv)
# The fresh venv reuses the dependencies already installed beside PYTHON_WITH_DEPS through a .pth line
# (no download, no build of torch); that venv's own editable evo-ued is not visible, because .pth files
# inside a path named by another .pth are not processed.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
py=${1:-$repo/.venv/bin/python}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$py" -m pip wheel -q --no-deps --no-build-isolation -w "$work/dist" "$repo" >/dev/null
"$py" -m venv "$work/venv"
site=$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
fresh_site=$("$work/venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo "$site" > "$fresh_site/deps.pth"
"$work/venv/bin/python" -m pip install -q --no-deps --no-index "$work"/dist/evo_ued-*.whl
cd "$work"
where=$("$work/venv/bin/python" -c 'import evo_ued, os; print(os.path.dirname(evo_ued.__file__))')
case $where in "$repo"*) echo "wheel_check: evo_ued imported from the clone ($where), not the wheel" >&2; exit 1 ;; esac
"$work/venv/bin/evo-ued" --help >/dev/null
"$work/venv/bin/evo-ued" run --preset dr --updates 2 --num-envs 4 --num-steps 32 --grid-size 7 --max-steps 20 \
  --eval-interval 0 --image-interval 0 --threads 1 --act-threads 1 --no-progress --status-every 0 \
  --tracking-uri "sqlite:///$work/runs/mlflow.db" --run-name wheel 2> "$work/run.log" || { cat "$work/run.log" >&2; exit 1; }
run_id=$(grep -o 'evo-ued run [0-9a-f]\{32\}' "$work/run.log" | head -1 | cut -d' ' -f3)
"$work/venv/bin/evo-ued" eval "$run_id" --mazes SixteenRooms --episodes 2 --tracking-uri "sqlite:///$work/runs/mlflow.db" >/dev/null
echo "wheel_check: the wheel installs non-editable and trains, evaluates (package at $where)"
