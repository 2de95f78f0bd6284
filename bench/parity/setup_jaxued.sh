#!/usr/bin/env bash
# JaxUED in its own virtual environment, from a checkout the user gives (nothing of it is copied here).
#   bench/parity/setup_jaxued.sh JAXUED_CHECKOUT [VENV]      (VENV default: JAXUED_CHECKOUT/.venv-parity)
# The parity numbers in docs/parity.md were measured at JaxUED 0f8f128 with jax 0.10.2. JaxUED's PyPI
# release 0.0.1 calls jax.tree_map, which current JAX removed: install the repository.
set -euo pipefail
src=${1:?usage: setup_jaxued.sh JAXUED_CHECKOUT [VENV]}
venv=${2:-$src/.venv-parity}
[ -f "$src/examples/maze_plr.py" ] || { echo "setup_jaxued.sh: $src has no examples/maze_plr.py (not a JaxUED checkout)" >&2; exit 2; }
python3 -m venv "$venv"
# The examples' imports; wandb, orbax's checkpointing and video encoding are not needed (the driver
# records what the examples log, and the bench turns checkpointing off).
"$venv/bin/pip" install -q jax flax chex gymnax distrax optax pillow "orbax-checkpoint"
"$venv/bin/pip" install -q --no-deps -e "$src"
"$venv/bin/python" -c "import jax, jaxued; print('jaxued ready, jax', jax.__version__)"
