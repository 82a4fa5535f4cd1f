#!/usr/bin/env bash
# E8 (first part): the shipped policies and pursuit guidance with and without the safety
# filter, on the test seeds (1,000,000+): the clean final task, the field set, and rows past
# the training ranges. Writes docs/results/e8/raw/*.json. About 40 minutes of one core.
#   bash docs/results/e8/run.sh [EPISODES]      (default 200 per agent; pursuit: 5 x as many)
set -euo pipefail
cd "$(dirname "$0")/../../.."
U=${UAVTRACK:-.venv/bin/uavtrack}
E=${1:-200}
OUT=docs/results/e8/raw
mkdir -p "$OUT"
fly() {  # name policy episodes [evaluate options...]
  local name=$1 policy=$2 episodes=$3; shift 3
  for shield in "" "--shield"; do
    local tag="$name${shield:+-shield}"
    [ -f "$OUT/$tag.json" ] && continue
    $U evaluate "$policy" --episodes "$episodes" --json $shield "$@" > "$OUT/$tag.json.tmp"
    mv "$OUT/$tag.json.tmp" "$OUT/$tag.json"
    echo "$tag done"
  done
}
for policy in pretrained:final pretrained:field pursuit; do
  p=${policy#pretrained:}
  n=$E; [ "$policy" = pursuit ] && n=$((5 * E))
  fly "$p-clean" "$policy" "$n" --task obstacles
  fly "$p-field" "$policy" "$n" --task obstacles --config field
  for c in target24 target28 target32 wind8 lag05 occlusion2s obstacles6 obstacles8; do
    fly "$p-$c" "$policy" "$n" --task obstacles --config "docs/results/e8/conditions/$c.toml"
  done
done
for c in field_estimated target28_estimated; do  # pursuit guidance on the target estimate
  fly "pursuit-$c" pursuit $((5 * E)) --task obstacles --config "docs/results/e8/conditions/$c.toml"
done
# E5's grid through the filter (5 x 100 episodes per condition)
[ -f "$OUT/field-grid-shield.json" ] || $U evaluate pretrained:field --grid --shield \
  --episodes 100 --json > "$OUT/field-grid-shield.json"
# 3D, zero-shot: pretrained:flight in the PyFlyt fixed-wing (needs .venv-flight: make test-flight)
if [ -x .venv-flight/bin/uavtrack ]; then
  for s in "" "--shield --config docs/results/e8/conditions/airframe3d.toml"; do
    tag="flight3d-test${s:+-shield}"
    [ -f "$OUT/$tag.json" ] && continue
    .venv-flight/bin/uavtrack evaluate pretrained:flight --task obstacles --flight3d \
      --episodes 20 --json $s > "$OUT/$tag.json.tmp"
    mv "$OUT/$tag.json.tmp" "$OUT/$tag.json"
  done
fi
