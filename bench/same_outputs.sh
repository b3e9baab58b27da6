#!/usr/bin/env bash
# The same outputs from two source trees: the five configs' runs, a figure, a compare and a
# small sweep, written by each tree (this venv's Python, PYTHONPATH at the tree), then every
# file's SHA-256 compared (timing.json / timing.jsonl, which hold wall-clock times, excepted).
#
#   git worktree add --detach /tmp/trapctl-before <commit>
#   bench/same_outputs.sh /tmp/trapctl-before .        # prints "identical: N files" or the diff
set -euo pipefail
py="${PYTHON:-$(command -v python3)}"
[ -x "$(dirname "$0")/../.venv/bin/python" ] && py="$(cd "$(dirname "$0")/.." && pwd)/.venv/bin/python"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

outputs() {  # TREE OUT
    local tree out
    tree="$(cd "$1" && pwd)"; out="$2"; mkdir -p "$out"
    (
        cd "$out"; export PYTHONPATH="$tree"
        for c in circle circle-r2 circle-r2.5 eight square; do
            "$py" -m trapctl run "$tree/configs/$c.yaml" --out "run-$c" --set duration=20 -q >/dev/null
        done
        "$py" -m trapctl plot run-circle --out figs-circle >/dev/null
        "$py" -m trapctl compare "$tree/configs/eight.yaml" --controllers c1,c2,c3,c4 --set duration=15 --out cmp -q >/dev/null
        cp "$tree/configs/eight.yaml" base.yaml
        printf 'name: tiny\nbase: base.yaml\ncontrollers: [c1, c2]\ngrid:\n  limits.w_max: [0.5, 0.8]\nseeds: 2\nseed: 7\n' > sw.yaml
        "$py" -m trapctl sweep sw.yaml --out sweep --workers 2 >/dev/null 2>&1
    )
}

digests() { (cd "$1" && find . -type f ! -name timing.json ! -name timing.jsonl | sort | xargs sha256sum); }

outputs "$1" "$work/a"
outputs "$2" "$work/b"
if diff <(digests "$work/a") <(digests "$work/b"); then
    echo "identical: $(digests "$work/a" | wc -l) files"
else
    echo "the outputs differ (above: < $1, > $2)"; exit 1
fi
