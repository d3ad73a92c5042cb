#!/usr/bin/env bash
# Re-run every `default` headline test row once (BENCHMARKS.md, "Protocol"), from a clean git worktree of
# HEAD, as two processes of one thread each (a 2-core machine): UNIV's Table II row, the longest, in one,
# every other row in the other. Records go to benchmarks/results/ as they finish, one row at a time.
#
#   GFTD_DATA_ROOT=/path/to/eth_ucy benchmarks/headline.sh
#
# Afterwards add `test_runs: 1` and a `test_runs_note` to each record, then `cd benchmarks && python report.py`.
set -euo pipefail
repo=$(git rev-parse --show-toplevel)
cd "$repo"
if ! git diff --quiet HEAD; then
    echo "headline.sh: the working tree has uncommitted changes; test rows run from committed code only" >&2
    exit 1
fi
worktree=$(mktemp -d /tmp/gftd-headline.XXXXXX)
git worktree add --detach "$worktree" HEAD >/dev/null
out="$repo/benchmarks/results"
export PYTHONPATH="$worktree:$worktree/plugins/gftd-keepout:$worktree/plugins/gftd-speedlimit"
conditions=pred,repaint,noise0.05,noise0.15,missing0.25,missing0.5,missing0.75
bench() {
    (cd "$worktree" && python -c "from gftd_core.cli.app import main; main()" \
        bench paper --policy default --part test --threads 1 --out "$out" "$@")
}
bench --conditions goal --splits univ --name paper_test_default_goal_univ >/tmp/gftd-headline-goal-univ.log 2>&1 &
{
    bench --conditions "$conditions,goal" --splits eth,hotel,zara1,zara2 --name paper_test_default
    bench --conditions "$conditions" --splits univ --name paper_test_default_univ
} >/tmp/gftd-headline.log 2>&1 &
wait
git worktree remove --force "$worktree"
echo "headline.sh: done at $(git rev-parse --short HEAD); logs in /tmp/gftd-headline*.log"
