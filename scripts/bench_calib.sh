#!/usr/bin/env bash
# Benchmark of `hpano calib` on --realistic synthetic walks: seconds per refinement and the error against
# hpano.truth at 5, 10 and 20 frames, each seed starting up to 3 deg, 10 cm and 50 ms off.
#   bash scripts/bench_calib.sh [SEEDS] [FRAME_COUNTS] [EXTRA_SYNTH_FLAGS...]
#   e.g. bash scripts/bench_calib.sh 10 "5 10 20"           (realistic)
#        bash scripts/bench_calib.sh 10 "10" --no-realistic   (the ideal world, for comparison)
# PANO_WIDTH sets the panoramas' width (default 1024); CALIB_FLAGS adds flags to every hpano calib (e.g.
# CALIB_FLAGS="--regions 1x1").
# Writes the recordings and JSON under $BENCH_DIR (default target/bench_calib; BENCH_REUSE=1 keeps recordings
# already there) and prints one line per run
# and the distribution per frame count. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${1:-10}"
counts="${2:-5 10 20}"
shift $(( $# < 2 ? $# : 2 ))
realistic=(--realistic)
if [ "${1:-}" = "--no-realistic" ]; then
  realistic=()
  shift
fi
cargo build --release -q -p hpano
hpano="${CARGO_TARGET_DIR:-target}/release/hpano"
dir="${BENCH_DIR:-target/bench_calib}"
mkdir -p "$dir"
results="$dir/results.tsv"
: >"$results"
for seed in $(seq 1 "$seeds"); do
  # The start: a seeded error of up to 3 deg (each axis within +-1.7) and 10 cm (each axis within +-5.7 cm),
  # and a true camera time offset of 5 to 50 ms (calib starts at 0).
  read -r yaw pitch roll x y z dt <<<"$(python3 -c "
import random; r = random.Random($seed)
a = [r.uniform(-1, 1) for _ in range(3)]; n = sum(v * v for v in a) ** 0.5
t = [r.uniform(-1, 1) for _ in range(3)]; m = sum(v * v for v in t) ** 0.5
deg, cm = r.uniform(1.5, 3.0), r.uniform(5.0, 10.0)
print(*[deg * v / n for v in a], *[cm / 100 * v / m for v in t], r.uniform(5, 50))")"
  mcap="$dir/seed$seed.mcap"
  # The camera's true time offset (what the start of 0 is off by).
  [ -n "${BENCH_REUSE:-}" ] && [ -e "$mcap" ] || "$hpano" synth --seed "$seed" --seconds 6 --pano-width "${PANO_WIDTH:-1024}" "${realistic[@]}" --time-offset-ms "$dt" "$@" \
    --miscalibrate "$yaw,$pitch,$roll deg; $x,$y,$z m" --out "$mcap" >/dev/null
  for frames in $counts; do
    "$hpano" calib "$mcap" --frames "$frames" ${CALIB_FLAGS:-} --json >"$dir/seed$seed.f$frames.json"
    python3 - "$dir/seed$seed.f$frames.json" "$seed" "$frames" >>"$results" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1])); e = d["truth_error"]; u = d.get("uncertainty") or {}
su = max((x for x in u.get("rotation_deg") or [] if x is not None), default=float("nan"))
st = max((x for x in u.get("translation_m") or [] if x is not None), default=float("nan"))
print(sys.argv[2], sys.argv[3], f"{d['seconds']:.2f}", f"{e['initial_deg']:.3f}", f"{100 * e['initial_m']:.2f}",
      f"{e['final_deg']:.3f}", f"{100 * e['final_m']:.2f}", f"{e.get('time_offset_error_ms', float('nan')):+.2f}",
      f"{su:.3f}", f"{100 * st:.2f}", f"{(u.get('time_offset_ms') or float('nan')):.2f}", d["verdict"], sep="\t")
EOF
    tail -1 "$results"
  done
done
python3 - "$results" <<'EOF'
import sys
rows = [l.split("\t") for l in open(sys.argv[1]) if l.strip()]
print("frames  runs  seconds(median, max)  deg(median, max)  cm(median, max)  |ms|(median, max)  trustworthy")
for frames in sorted({int(r[1]) for r in rows}):
    rs = [r for r in rows if int(r[1]) == frames]
    def col(k, f=float): return sorted(abs(f(r[k])) for r in rs)
    med = lambda v: v[len(v) // 2]
    s, d, m, t = col(2), col(5), col(6), col(7)
    ok = sum(r[11].strip() == "trustworthy" for r in rs)
    print(f"{frames:6}  {len(rs):4}  {med(s):7.2f} {s[-1]:7.2f}  {med(d):7.3f} {d[-1]:7.3f}  "
          f"{med(m):6.2f} {m[-1]:6.2f}  {med(t):6.2f} {t[-1]:6.2f}  {ok}/{len(rs)}")
EOF
