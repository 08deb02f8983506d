#!/usr/bin/env bash
# Throughput of jaxsph on a GPU: the same code as on the CPU, N = 1e5 ... 1e7, float64 and
# float32, plus an 8-member ensemble. Run from anywhere on a machine whose JAX sees a GPU
# (jax with its CUDA plugin installed); jaxsph is taken from this checkout, not installed.
#
#     bash benchmarks/gpu.sh            # prints the tables; exits 1 if JAX sees no GPU
#
# About 3 minutes on one H100 (compile included). Nothing is written besides stdout.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
PY="${PYTHON:-python3}"
"$PY" -c "import jax; print('#', jax.__version__, jax.devices())"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || true
"$PY" benchmarks/throughput.py --gpu --schemes wb fv --sizes 100000 1000000 10000000 \
    --ensemble-n 100000 --members 8 --repeats 3
"$PY" benchmarks/throughput.py --gpu --schemes wb --sizes 100000 1000000 10000000 \
    --dtype float32 --skip ensembles --repeats 3
