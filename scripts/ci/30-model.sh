#!/usr/bin/env bash
# Cross-check the shipped model from Python: a throw-away venv with
# safetensors + numpy from PyPI loads fixtures/model/*.safetensors and checks
# the shapes against model.json (scripts/check_model.py).
set -euo pipefail
cd "$(dirname "$0")/../.."
venv="$(mktemp -d)/venv"
trap 'rm -rf "$(dirname "$venv")"' EXIT
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check safetensors numpy
"$venv/bin/python" scripts/check_model.py fixtures/model
