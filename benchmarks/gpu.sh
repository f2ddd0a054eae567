#!/usr/bin/env bash
# Sweep and dynamics benchmarks on a GPU, when JAX sees one (nothing here requires it).
#
# Needs a CUDA build of jaxlib in the environment (pip install "jax[cuda12]").
# Usage: benchmarks/gpu.sh [PYTHON]   (default: .venv/bin/python, else python3)
# Prints the device, then each benchmark's own output; exits 0 without a GPU.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${1:-}"
if [[ -z "$PY" ]]; then
  if [[ -x .venv/bin/python ]]; then PY=.venv/bin/python; else PY=python3; fi
fi
backend="$("$PY" -c 'import jax; print(jax.default_backend())' 2>/dev/null || echo none)"
if [[ "$backend" != "gpu" && "$backend" != "cuda" ]]; then
  echo "gpu.sh: JAX backend is '$backend', no GPU: nothing to run"
  exit 0
fi
"$PY" -c 'import jax, jaxlib; print("devices:", jax.devices(), "jax", jax.__version__, "jaxlib", jaxlib.__version__)'
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
set -x
# Forward dynamics throughput (states/s) of the shipped systems.
"$PY" benchmarks/dynamics.py --reps 5
# Sweep throughput against the CPU peers (their rows run on the host CPU).
"$PY" benchmarks/sweeps.py --reps 3
# A checkpointed 10^7-rollout sweep in float32 and float64: rate, peak host memory.
"$PY" benchmarks/sweep_memory.py --rollouts 10000000 --chunk-size 1048576 --dtype float32
"$PY" benchmarks/sweep_memory.py --rollouts 10000000 --chunk-size 1048576 --dtype float64
