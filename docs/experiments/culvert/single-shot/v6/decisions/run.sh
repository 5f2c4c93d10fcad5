#!/usr/bin/env bash
# run.sh [NIGHTHAWK]: this folder's four runs of seed 1's first 700 single-shot frames (outside and the
# portal), the optimiser logged at debug level, then tools/experiment/decisions.py's table of each.
# Lockstep with wait_for_decision: the same binary gives the same frames on any machine.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../../../.." && pwd)
bin=${1:-$root/target/release/nighthawk}
export NIGHTHAWK_HOME=$root
run() {
  local name=$1; shift
  # The camera stops after 700 frames; the graph is then stopped from here.
  RUST_LOG=info,nighthawk_optimize=debug timeout -s INT 150 "$bin" run "$here/graph.yaml" --set name="decisions-$name" \
    --set "camera.params.trace=\"$here/$name.csv\"" --set camera.params.stop_after_frames=700 "$@" 2>&1 >/dev/null \
    | sed 's/\x1b\[[0-9;]*m//g' | grep -a "decision decision=\|single-shot mode" > "$here/$name.log"
}
[ "${TABLES_ONLY:-}" ] || {
  run base                                                    # the mode's defaults (v5's design)
  run floor --set optimize.params.apply_min_rel=0.04         # v6: the 4 % floor
  run floor-nowarm --set optimize.params.apply_min_rel=0.04 --set optimize.params.warm_start_noise=1000
  run floor-noblur --set optimize.params.apply_min_rel=0.04 --set -optimize.params.motion_blur
}
for name in base floor floor-nowarm floor-noblur; do
  echo "## $name"
  "$root/.venv/bin/python" "$root/tools/experiment/decisions.py" "$here/$name.csv" "$here/$name.log"
  echo
done
