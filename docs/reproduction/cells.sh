#!/usr/bin/env bash
# The reproduction's finished cells live in git (config.json, log.jsonl, summary.json; never
# checkpoints), so a suite that needs more hours than one session has grows across sessions:
#   bash docs/reproduction/cells.sh restore gymnasium runs/repro-gymnasium   # before: the suite skips them
#   bash docs/reproduction/cells.sh collect gymnasium runs/repro-gymnasium   # after: commit what finished
set -euo pipefail
usage="usage: cells.sh restore|collect NAME SUITE_DIR (NAME: gymnasium or convergence)"
action=${1:?$usage}; name=${2:?$usage}; suite=${3:?$usage}
here=$(cd "$(dirname "$0")" && pwd)/$name
case $action in
  restore)
    mkdir -p "$suite"
    [ -d "$here" ] && cp -r "$here/." "$suite/"
    echo "restored $(find "$suite" -name summary.json | wc -l) cells into $suite" ;;
  collect)
    count=0
    while IFS= read -r summary; do
      grep -q '"finished": true' "$summary" || continue
      cell=$(dirname "${summary#"$suite"/}")
      mkdir -p "$here/$cell"
      cp "$suite/$cell/config.json" "$suite/$cell/log.jsonl" "$suite/$cell/summary.json" "$here/$cell/"
      count=$((count + 1))
    done < <(find "$suite" -mindepth 2 -name summary.json | sort)
    [ -f "$suite/suite.json" ] && cp "$suite/suite.json" "$here/suite.json"
    echo "collected $count finished cells into $here" ;;
  *) echo "$usage" >&2; exit 2 ;;
esac
