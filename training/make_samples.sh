#!/usr/bin/env bash
# The commands that made samples/models/ (see samples/models/README.md for what they reached).
# Needs a virtualenv with training/requirements.txt outside the repository (TORCH_VENV) and a
# built cbl. Takes about an hour on 2 cores.
#   v1: less data (8 000 images), 12 epochs, the paper's learning rate 0.001
#   v2: all of it (35 000 / 21 000 images, less 6 validation corridors), mirror + brightness
#       augmentation, 12 / 10 epochs, learning rate 0.005 divided by 5 twice near the end
# Every run keeps the epoch that is best on 6 training corridors held out for validation.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${TORCH_VENV:?set TORCH_VENV to a virtualenv with training/requirements.txt}"
data="${DATA:-$root/out/sim-nitr}"
out="${OUT:-$root/samples/models}"
cbl="${CBL:-$root/target/release/cbl}"
[[ -d "$data" ]] || "$cbl" sim dataset --out "$data"
train() { "$venv/bin/python" "$root/training/train.py" --data "$data" --threads 2 --seed 0 "$@"; }
train --target angle    --backbone small-16 --augment --lr 0.005 --max-epochs 12 --lr-drops 8,11 --out "$out/angle_v2.onnx"
train --target distance --backbone small-16 --augment --lr 0.005 --max-epochs 10 --lr-drops 7,9 --out "$out/distance_v2.onnx"
train --target angle    --backbone small-16 --train-limit 8000 --max-epochs 12 --out "$out/angle_v1.onnx"
train --target distance --backbone small-16 --train-limit 8000 --max-epochs 12 --out "$out/distance_v1.onnx"
