#!/usr/bin/env bash
# Sweeps one value of a virtual-cell file through `pegctl demo`: how Table I moves with
# an assumed parameter (issue 15: every assumed value gets its sweep).
#
#   tools/sweep.sh CELL KEY "V1 V2 …" OUT [pegctl-demo arguments …]
#
# For each value it writes OUT/KEY=V/cell.toml, a copy of CELL with the line
# `KEY = …` set to V (the key must occur exactly once; `TABLE.KEY`, e.g.
# `structure.lateral_n_m`, names it within one table), runs
# `pegctl-demo --cell OUT/KEY=V/cell.toml --out OUT/KEY=V …`, and then writes
# OUT/summary.md: one row per condition and controller, one column of success % per
# value. Example (docs/figures.md):
#
#   tools/sweep.sh tools/cells/paper.toml ki_linear_n_m "1 100 1000 10000" out/sweep-ki \
#       --seed 1 --trials 2 --jobs 1
set -euo pipefail

if [ $# -lt 4 ]; then
    sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
cell=$1 key=$2 values=$3 out=$4
shift 4
here=$(cd "$(dirname "$0")/.." && pwd)
demo=$here/target/release/pegctl-demo

# `TABLE.KEY`: the key within `[TABLE]` only; a bare KEY anywhere in the file.
table=
name=$key
case $key in *.*) table=${key%%.*} name=${key#*.} ;; esac
# Prints CELL with the value of the chosen key set to $2 (or, with no $2, only the
# lines that set it).
set_key() {
    awk -v table="$table" -v name="$name" -v value="${1-}" -v show="${2-}" '
        /^\[/ { current = substr($0, 2, index($0, "]") - 2) }
        {
            hit = $0 ~ ("^" name "[[:space:]]*=") && (table == "" || current == table)
            if (show != "") { if (hit) print; next }
            if (hit) { sub(/=[^#]*/, "= " value "   ") }
            print
        }' "$cell"
}
count=$(set_key "" show | wc -l)
if [ "$count" != 1 ]; then
    echo "sweep: $cell has $count lines setting \`$key\` (need exactly one; TABLE.KEY names one table's)" >&2
    exit 2
fi
(cd "$here" && cargo build --release -q -p tools --bin pegctl-demo)
mkdir -p "$out"

for v in $values; do
    dir=$out/$key=$v
    mkdir -p "$dir"
    set_key "$v" >"$dir/cell.toml"
    echo "=== $key = $v ($dir)"
    "$demo" --cell "$dir/cell.toml" --out "$dir" "$@" >"$dir/demo.log" 2>&1 || {
        echo "sweep: pegctl-demo failed for $key = $v; see $dir/demo.log" >&2
        exit 1
    }
    grep -E "^Feeds:|^teaching" "$dir/demo.log" || true
done

python3 - "$out" "$key" $values <<'EOF'
import json, sys
out, key, values = sys.argv[1], sys.argv[2], sys.argv[3:]
tables = [json.load(open(f"{out}/{key}={v}/table1.json")) for v in values]
lines = [f"Success % (true depth) by `{key}`; {tables[0]['trials_per_row']} trials a row, "
         f"seed {tables[0]['seed']}, robot {tables[0]['robot']}.", "",
         "| cond. | controller | " + " | ".join(f"{key} = {v}" for v in values) + " |",
         "|---|---|" + "---:|" * len(values)]
for i, row in enumerate(tables[0]["rows"]):
    cells = []
    for t in tables:
        r = t["rows"][i]
        fails = ", ".join(f"{n} {k}" for k, n in sorted(r["failures"].items()))
        cells.append(f"{r['success_rate']:.0f}" + (f" ({fails})" if fails else ""))
    lines.append(f"| {row['condition']} | {row['controller']} | " + " | ".join(cells) + " |")
open(f"{out}/summary.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
