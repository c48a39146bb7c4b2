#!/usr/bin/env bash
# The reproduction's finished cells live in git (config.json, log.jsonl, summary.json and, once
# grid-report has seen them, convergence.json; never checkpoints), so a suite that needs more hours
# than one session has grows across sessions:
#   bash docs/reproduction/cells.sh restore gymnasium runs/repro-gymnasium   # before: the suite skips them
#   bash docs/reproduction/cells.sh collect gymnasium runs/repro-gymnasium   # after: commit what finished
# The convergence suite's conditions B and E are the gymnasium suite's HalfCheetah cells: restore
# copies them in from there, collect puts them (or only their convergence.json) back there.
set -euo pipefail
usage="usage: cells.sh restore|collect NAME SUITE_DIR (NAME: gymnasium or convergence)"
action=${1:?$usage}; name=${2:?$usage}; suite=${3:?$usage}
root=$(cd "$(dirname "$0")" && pwd)
here=$root/$name
case $name in
  gymnasium) shared=() ;;
  convergence) shared=(HalfCheetah-v5/B HalfCheetah-v5/E) ;;
  *) echo "$usage" >&2; exit 2 ;;
esac
is_shared() {
  local dir
  for dir in "${shared[@]}"; do [[ $1 == "$dir"/* ]] && return 0; done
  return 1
}
case $action in
  restore)
    mkdir -p "$suite"
    [ -d "$here" ] && cp -r "$here/." "$suite/"
    for dir in "${shared[@]}"; do
      [ -d "$root/gymnasium/$dir" ] && mkdir -p "$suite/$dir" && cp -r "$root/gymnasium/$dir/." "$suite/$dir/"
    done
    echo "restored $(find "$suite" -name summary.json | wc -l) cells into $suite" ;;
  collect)
    count=0
    while IFS= read -r summary; do
      grep -q '"finished": true' "$summary" || continue
      cell=$(dirname "${summary#"$suite"/}")
      target=$here/$cell
      is_shared "$cell" && target=$root/gymnasium/$cell
      mkdir -p "$target"
      # a shared cell rerun for its checkpoints keeps the committed log (its timings would differ)
      [ -f "$target/log.jsonl" ] && is_shared "$cell" ||
        cp "$suite/$cell/config.json" "$suite/$cell/log.jsonl" "$suite/$cell/summary.json" "$target/"
      [ -f "$suite/$cell/convergence.json" ] && cp "$suite/$cell/convergence.json" "$target/"
      count=$((count + 1))
    done < <(find "$suite" -mindepth 2 -name summary.json | sort)
    [ -f "$suite/suite.json" ] && mkdir -p "$here" && cp "$suite/suite.json" "$here/suite.json"
    echo "collected $count finished cells into $here" ;;
  *) echo "$usage" >&2; exit 2 ;;
esac
