#!/usr/bin/env bash
# The trial bench (`cargo bench -p tools --bench trials`) beside the same bench at an
# older commit, in one run: both are built (the old one in a temporary worktree), then
# run in turn, old then new, ROUNDS times, so that both see the same machine.
#
#   tools/bench-vs.sh [REV] [ROUNDS] [CASE ...]
#
# REV defaults to 84cdb19 (the physics before issue 24's speed-up), ROUNDS to 3; CASE
# filters the cases by name, as the bench does. Prints each run's table.
set -euo pipefail
cd "$(dirname "$0")/.."
rev=${1:-84cdb19}
rounds=${2:-3}
shift 2 || shift $# || true
work=$(mktemp -d)
trap 'git worktree remove --force "$work/tree" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git worktree add --detach "$work/tree" "$rev" >/dev/null

# The bench binary a build leaves, by the line cargo prints for it.
bench_binary() {
    (cd "$1" && CARGO_TARGET_DIR=$2 cargo bench -p tools --bench trials --no-run 2>&1) |
        sed -n 's/.*Executable benches\/trials.rs (\(.*\))/\1/p' | tail -1
}
old=$(bench_binary "$work/tree" "$work/target")
new=$(bench_binary . target)
[ -x "$work/tree/$old" ] && old="$work/tree/$old"
[ -x "$old" ] || { echo "!!! no bench binary at $rev" >&2; exit 2; }
[ -x "$new" ] || { echo "!!! no bench binary here" >&2; exit 2; }
for round in $(seq "$rounds"); do
    echo "== round $round: $rev"
    "$old" "$@"
    echo "== round $round: $(git rev-parse --short HEAD)$(git diff --quiet || echo ' + changes')"
    "$new" "$@"
done
