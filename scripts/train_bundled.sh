#!/usr/bin/env bash
# Train the bundled models, one split after another, resuming where a run stopped.
# Usage: scripts/train_bundled.sh SPLIT [SPLIT ...]   (runs/<split>/ holds logs and checkpoints)
# Two copies with different splits use both cores of a 2-core machine (threads = 1 each).
set -euo pipefail
cd "$(dirname "$0")/.."
for split in "$@"; do
  OMP_NUM_THREADS=1 gftd train --split "$split" --config configs/bundled.toml \
    --out "runs/$split" --resume --no-progress
done
