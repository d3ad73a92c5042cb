#!/usr/bin/env bash
# Re-run every `default` headline test row once (BENCHMARKS.md, "Protocol"), from a clean git worktree of
# HEAD, on two processes of one thread each (a 2-core machine): each samples every other batch of every row
# (`--shard 0/2`, `--shard 1/2`) into the rows' journals (benchmarks/results/journal/), then one plain run
# writes the record, with the numbers one process would give. Stopped, it resumes where it stopped when run
# again at the same commit (each row keeps its finished batches until the row is written): name it as REV to
# resume after later commits.
#
#   GFTD_DATA_ROOT=/path/to/eth_ucy benchmarks/headline.sh [REV]   # REV: a commit, default HEAD
#
# Afterwards add `test_runs: 1` and a `test_runs_note` to the record, then `cd benchmarks && python report.py`.
set -euo pipefail
repo=$(git rev-parse --show-toplevel)
cd "$repo"
rev=$(git rev-parse --short "${1:-HEAD}")
if [ -z "${1:-}" ] && ! git diff --quiet HEAD; then
    echo "headline.sh: the working tree has uncommitted changes; test rows run from committed code only" >&2
    exit 1
fi
worktree=$(mktemp -d /tmp/gftd-headline.XXXXXX)
git worktree add --detach "$worktree" "$rev" >/dev/null
out="$repo/benchmarks/results"
export PYTHONPATH="$worktree:$worktree/plugins/gftd-keepout:$worktree/plugins/gftd-speedlimit"
conditions=pred,repaint,noise0.05,noise0.15,missing0.25,missing0.5,missing0.75
bench() {
    (cd "$worktree" && python -c "from gftd_core.cli.app import main; main()" \
        bench paper --policy default --part test --threads 1 --out "$out" "$@")
}
rows=(--conditions "$conditions,goal" --name paper_test_default)
bench "${rows[@]}" --shard 0/2 >/tmp/gftd-headline-0.log 2>&1 &
first=$!
bench "${rows[@]}" --shard 1/2 >/tmp/gftd-headline-1.log 2>&1 &
second=$!
wait "$first"
wait "$second"
bench "${rows[@]}" >/tmp/gftd-headline.log 2>&1
git worktree remove --force "$worktree"
echo "headline.sh: done at $rev; logs in /tmp/gftd-headline*.log"
