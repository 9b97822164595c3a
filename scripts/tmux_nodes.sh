#!/usr/bin/env bash
# Open the three nodes of an experiment in three tmux panes, for a person at a keyboard:
#
#   scripts/tmux_nodes.sh CONFIG OUT_DIR [--set key=value ...]
#
# Each pane runs `dualtele node <name> CONFIG --out OUT_DIR ...`; start order does not matter
# (each node waits for the other two). Ctrl-C in any pane stops that node, which asks the
# other two to stop as well; every node writes its outputs. When all three have finished,
# run `dualtele report OUT_DIR` for metrics.json and the figures. Set DUALTELE to the command
# to use (default: the `dualtele` next to the Python in $VIRTUAL_ENV, else on PATH) and
# TMUX_SESSION to name the tmux session (default dualtele).
set -euo pipefail
if [ $# -lt 2 ]; then
  sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
config=$(realpath -- "$1"); out=$(realpath -m -- "$2"); shift 2
extra=$(printf ' %q' "$@")
if [ -z "${DUALTELE:-}" ]; then
  if [ -n "${VIRTUAL_ENV:-}" ] && [ -x "$VIRTUAL_ENV/bin/dualtele" ]; then DUALTELE="$VIRTUAL_ENV/bin/dualtele"
  else DUALTELE=$(command -v dualtele || true); fi
fi
[ -n "$DUALTELE" ] || { echo "tmux_nodes.sh: no dualtele command (activate the venv or set DUALTELE)" >&2; exit 2; }
command -v tmux >/dev/null || { echo "tmux_nodes.sh: tmux is not installed" >&2; exit 2; }
session=${TMUX_SESSION:-dualtele}
run() {  # the pane stays open after the node exits, showing its exit status
  printf '%q node %s %q --out %q%s; echo "[exit $?] press Enter"; read -r' "$DUALTELE" "$1" "$config" "$out" "$extra"
}
tmux new-session -d -s "$session" -n nodes "$(run slave)"
tmux split-window -t "$session:nodes" -h "$(run master1)"
tmux split-window -t "$session:nodes" -v "$(run master2)"
tmux select-layout -t "$session:nodes" tiled >/dev/null
if [ -n "${TMUX_NO_ATTACH:-}" ]; then echo "tmux session $session started"; elif [ -n "${TMUX:-}" ]; then tmux switch-client -t "$session"; else tmux attach -t "$session"; fi
