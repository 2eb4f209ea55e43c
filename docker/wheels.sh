#!/usr/bin/env bash
# The wheels docker/Dockerfile installs without an index: odfdist and every dependency, made here
# with this machine's pip (and its package index):  docker/wheels.sh [PYTHON]
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:-python3}
rm -f docker/wheels/*.whl
"$python" -m pip wheel --quiet --wheel-dir docker/wheels .
ls docker/wheels/*.whl | wc -l | xargs echo "wheels in docker/wheels:"
