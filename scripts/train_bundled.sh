#!/usr/bin/env bash
# Train the bundled models, one split after another, resuming where a run stopped.
# Usage: scripts/train_bundled.sh SPLIT [SPLIT ...]   (runs/<split>/ holds logs and checkpoints)
# Two copies with different splits use both cores of a 2-core machine (threads = 1 each).
# ETH and ZARA1 are trained with the speed augmentation (their model cards; docs/choices.md).
set -euo pipefail
cd "$(dirname "$0")/.."
for split in "$@"; do
  extra=()
  case "$split" in
    eth | zara1) extra=(--set "speed_scale=[0.667,1.5]" --set "speed_ramp=0.2") ;;
  esac
  OMP_NUM_THREADS=1 gftd train --split "$split" --config configs/bundled.toml "${extra[@]}" \
    --out "runs/$split" --resume --no-progress
done
