#!/usr/bin/env bash
# Benchmark of `hpano export --rerun` against `rerun mcap convert` on the same recordings, same machine.
# Usage: scripts/bench_export.sh [FILE.mcap ...]   (default: the sample walks; made with `hpano synth`
# into target/bench_export/ when sample_logs/ lacks them). REPEAT=N runs each command N times (default 3)
# and reports the median wall time. `rerun` is the CLI of the `rerun-sdk` Python package of the version
# we build against (pip install rerun-sdk==0.36.3); RERUN=path overrides where it is looked for. Without
# it the comparison column is skipped with a message. Not part of CI. Opens no viewer and no connection
# (rerun's analytics are off under CI=1). PROFILE=dev times the debug build instead of a release one
# (dependencies are optimised in both; our crates only in release).
set -euo pipefail
cd "$(dirname "$0")/.."
repeat="${REPEAT:-3}"
work=target/bench_export
mkdir -p "$work"

if [ "${PROFILE:-release}" = dev ]; then
  cargo build -q -p hpano
  hpano=target/debug/hpano
else
  cargo build --release -q -p hpano
  hpano=target/release/hpano
fi

files=("$@")
if [ "${#files[@]}" -eq 0 ]; then
  for walk in walk_clean walk_miscalibrated; do
    if [ -e "sample_logs/$walk.mcap" ]; then
      files+=("sample_logs/$walk.mcap")
    else
      echo "bench_export: sample_logs/$walk.mcap is missing; synthesising a 10 s walk instead" >&2
      extra=()
      [ "$walk" = walk_miscalibrated ] && extra=(--miscalibrate "2,-1,0.5 deg")
      [ -e "$work/$walk.mcap" ] || "$hpano" synth --out "$work/$walk.mcap" --seed 7 --seconds 10 "${extra[@]}" >&2
      files+=("$work/$walk.mcap")
    fi
  done
fi

rerun_bin="${RERUN:-$(command -v rerun || true)}"
want_version=0.36.3
if [ -n "$rerun_bin" ]; then
  got_version="$(CI=1 "$rerun_bin" --version 2>/dev/null | awk '{print $2; exit}')"
  if [ "$got_version" != "$want_version" ]; then
    echo "bench_export: $rerun_bin is rerun $got_version, not $want_version; skipping the comparison" >&2
    rerun_bin=""
  fi
else
  echo "bench_export: no rerun CLI found (pip install rerun-sdk==$want_version, or set RERUN=); skipping the comparison" >&2
fi

# Median wall time in seconds of running "$@" $repeat times.
median_secs() {
  local times=()
  for _ in $(seq "$repeat"); do
    local t0 t1
    t0=$(date +%s.%N)
    "$@" >/dev/null 2>&1
    t1=$(date +%s.%N)
    times+=("$(echo "$t1 - $t0" | bc -l)")
  done
  printf '%s\n' "${times[@]}" | sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'
}

printf '%-40s %8s %10s %12s %10s %12s %10s\n' file MB frames "hpano s" "hpano MB" "rerun s" "rerun MB"
for file in "${files[@]}"; do
  name="$(basename "$file" .mcap)"
  size_mb=$(echo "$(stat -c %s "$file") / 1000000" | bc -l)
  frames=$("$hpano" info --json "$file" | python3 -c 'import json,sys; print(json.load(sys.stdin)["frame_count"])')
  ours="$work/$name.hpano.rrd"
  t_ours=$(median_secs "$hpano" export "$file" --rerun "$ours")
  mb_ours=$(echo "$(stat -c %s "$ours") / 1000000" | bc -l)
  t_theirs="-"; mb_theirs="-"
  if [ -n "$rerun_bin" ]; then
    theirs="$work/$name.rerun.rrd"
    t_theirs=$(median_secs env CI=1 "$rerun_bin" mcap convert "$file" -o "$theirs")
    mb_theirs=$(printf '%.1f' "$(echo "$(stat -c %s "$theirs") / 1000000" | bc -l)")
    t_theirs=$(printf '%.2f' "$t_theirs")
  fi
  printf '%-40s %8.1f %10s %12.2f %10.1f %12s %10s\n' "$file" "$size_mb" "$frames" "$t_ours" "$mb_ours" "$t_theirs" "$mb_theirs"
done
echo "(median of $repeat runs each; hpano ${PROFILE:-release} build; $(nproc) cores; $(uname -m))"
