# Time-capped steps for benchmarks/run_peers.sh: the whole run has a time budget (the caller's
# `deadline`, a value of bash's $SECONDS); each step gets what it asks for or what is left of it, so
# that a step cut short still leaves time for the rest to write their files.
#   deadline=$((SECONDS + 420)); source benchmarks/timed_step.sh
#   timeout "$(capped 90)" cmd ...                     # only the limit
#   timed_step name 90 "$out/name.log" cmd ...         # limit, log, status lines; returns cmd's rc

capped() {  # wanted seconds -> the smaller of it and the seconds left before $deadline (may be <= 0)
  local left=$((deadline - SECONDS))
  if [ "$1" -lt "$left" ]; then echo "$1"; else echo "$left"; fi
}

timed_step() {  # name, seconds, log, command... : the command under `timeout -k 5` with the capped
  # limit, stdout and stderr appended to the log; "=== name (limit N s): command" before and
  # "--- name: rc=R in T s" after go to stdout and to the log; a step with <= TIMED_MIN s (default
  # 10) left is skipped
  local name=$1 secs log=$3
  secs=$(capped "$2")
  shift 3
  if [ "$secs" -le "${TIMED_MIN:-10}" ]; then
    echo "=== $name: SKIPPED (no time left)" | tee -a "$log"
    return 0
  fi
  echo "=== $name (limit ${secs} s): $*" | tee -a "$log"
  local t0=$SECONDS rc
  timeout -k 5 "$secs" "$@" >> "$log" 2>&1
  rc=$?
  echo "--- $name: rc=$rc in $((SECONDS - t0)) s$([ "$rc" = 124 ] && echo ' (TIMEOUT)')" | tee -a "$log"
  return "$rc"
}
