#!/usr/bin/env python3
"""Test of `hpano review`'s tables from Python and of the Ray driver (scripts/review_ray.py).

Records a few short synthetic walks with `hpano synth` (one of them miscalibrated, one as a rosbag2 bag
folder) and a truncated copy of one, then:
  1. `hpano review --list` finds them (a folder, searched recursively);
  2. `hpano review` (one machine) writes D1: runs.parquet and frames.parquet are read as they are by pyarrow,
     DuckDB and polars; row counts, column names, order and types (derived from the fields of RunRow and
     FrameRow in review/src/run.rs), nullability, zstd and the row order are checked; the example queries of
     docs/review.md ("Queries") give the same answers in DuckDB and polars, agree with the flags, and the
     miscalibrated walk is among the drifted runs;
  3. scripts/review_ray.py on a local Ray writes D2, equal to D1 row for row (all columns but review_seconds
     and hpano_version);
  4. through an hpano wrapper that fails once for one run and always for another: the driver retries the
     first, names the second on stderr and exits 1, and the tables of the others are still written; runs
     whose parts were already in the output folder are skipped (their review_seconds kept).

Usage: scripts/review_test.py HPANO_BINARY [--keep]
Run by scripts/test after cargo test; prints "N passed, M failed" and exits non-zero on any failure.
"""

import json
import math
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN_RS = os.path.join(REPO, "review", "src", "run.rs")
DOCS = os.path.join(REPO, "docs", "review.md")
DRIVER = os.path.join(REPO, "scripts", "review_ray.py")
TIMEOUT_S = 600

# The synthetic walks: short and small, so that recording and reviewing each takes a few seconds.
SYNTH = ["--pano-width", "256", "--bev-cells", "40", "--bev-res", "0.1", "--lidar-rate", "10000"]
WALKS = [  # (path under the runs folder, seed, extra synth flags)
    ("walk_1.mcap", 1, ["--seconds", "4"]),  # 2 chunks: its truncated copy keeps some frames
    ("walk_2.mcap", 2, ["--seconds", "2"]),
    ("more/miscalibrated.mcap", 3, ["--seconds", "2", "--miscalibrate", "2,-1,1 deg"]),
    ("bag/run_0.mcap", 4, ["--seconds", "2"]),  # the one part of a rosbag2 bag folder: the run is the folder
]
BAG_METADATA = """rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  relative_file_paths:
    - run_0.mcap
"""
TRUNCATED = ("truncated.mcap", "walk_1.mcap", 0.6)  # the first 60% of walk_1's bytes
REVIEW_ARGS = ["--calib-frames", "10"]  # passed to every `hpano review` (D1) and after `--` to the driver (D2, D3)
MAY_DIFFER = ("review_seconds", "hpano_version")

# The example queries of docs/review.md, "Queries" (the test checks the document shows them as they are).
# Run in DuckDB with the review folder named `review` in the current directory; the polars ones are
# evaluated with `pl`, `runs` and `frames` (the two tables, read by pl.read_parquet) defined.
DRIFTED_SQL = """SELECT run_id, path, extrinsic_offset_deg, refine_rotation_deg, drift_deg, flags
FROM 'review/runs.parquet'
WHERE extrinsic_offset_deg > 0.3 OR refine_rotation_deg > 0.3 OR drift_deg > 0.3
ORDER BY run_id;"""
DRIFTED_POLARS = """(
    runs.filter(
        (pl.col("extrinsic_offset_deg") > 0.3) | (pl.col("refine_rotation_deg") > 0.3) | (pl.col("drift_deg") > 0.3)
    )
    .select("run_id", "path", "extrinsic_offset_deg", "refine_rotation_deg", "drift_deg", "flags")
    .sort("run_id")
)"""
OFFSET_SQL = """SELECT f.run_id, r.path, f.frame, f.time_s, f.offset_ms
FROM 'review/frames.parquet' f JOIN 'review/runs.parquet' r USING (run_id)
WHERE abs(f.offset_ms) > 20
ORDER BY f.run_id, f.frame;"""
OFFSET_POLARS = """(
    frames.filter(pl.col("offset_ms").abs() > 20)
    .join(runs.select("run_id", "path"), on="run_id")
    .select("run_id", "path", "frame", "time_s", "offset_ms")
    .sort("run_id", "frame")
)"""

passed = 0
failed = 0


def check(ok, what, detail=""):
    global passed, failed
    if ok:
        passed += 1
        print(f"ok   {what}")
    else:
        failed += 1
        print(f"FAIL {what}" + (f": {detail}" if detail else ""))
    sys.stdout.flush()
    return ok


def run(cmd, **kw):
    t = time.time()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL, **kw)
    done.seconds = time.time() - t
    return done


def tail(text, n=15):
    return "\n".join(text.strip().splitlines()[-n:])


# ---------------------------------------------------------------------------------------------------------
# The schema, from review/src/run.rs.


def struct_fields(source, name):
    """[(field, rust type)] of `pub struct NAME { ... }`, in order."""
    m = re.search(r"pub struct %s\s*\{(.*?)\n\}" % name, source, re.S)
    if not m:
        raise SystemExit(f"review_test: no `pub struct {name}` in {RUN_RS}")
    body = re.sub(r"//[^\n]*", "", m.group(1))
    return re.findall(r"pub\s+(\w+)\s*:\s*([^,]+?)\s*,", body)


def expected_columns(rust_fields):
    """[(column, kind, nullable)]: kind one of int32, int64, double, string (docs/review.md, the plan)."""
    kinds = {"u32": "int32", "u64": "int64", "i32": "int32", "i64": "int64", "f64": "double", "String": "string"}
    cols = []
    for name, ty in rust_fields:
        ty = ty.replace(" ", "")
        nullable = ty.startswith("Option<")
        inner = ty[len("Option<") : -1] if nullable else ty
        kind = "string" if inner.startswith("Vec<") else kinds.get(inner)
        if kind is None:
            raise SystemExit(f"review_test: field {name}: type {ty} has no column type here; update the test")
        cols.append((name, kind, nullable))
    return cols


PARQUET = {  # kind -> (physical type, allowed logical types: none, or a signed INT, or STRING)
    "int32": ("INT32", {"NONE", "Int(bitWidth=32, isSigned=true)"}),
    "int64": ("INT64", {"NONE", "Int(bitWidth=64, isSigned=true)"}),
    "double": ("DOUBLE", {"NONE"}),
    "string": ("BYTE_ARRAY", {"STRING"}),
}


def logical(column):
    """A Parquet column's logical type: NONE, STRING, Int(bitWidth=.., isSigned=..), ..."""
    kind = column.logical_type.type
    return str(column.logical_type) if kind == "INT" else kind
DUCKDB = {"int32": "INTEGER", "int64": "BIGINT", "double": "DOUBLE", "string": "VARCHAR"}
POLARS = {"int32": "Int32", "int64": "Int64", "double": "Float64", "string": "String"}


def check_table(path, cols, what, duckdb, pl, pq):
    """The Parquet file at `path` has exactly `cols`; returns its rows (pyarrow) or None."""
    if not check(os.path.isfile(path), f"{what}: written"):
        return None
    pf = pq.ParquetFile(path)
    names = [pf.schema.column(i).name for i in range(len(pf.schema))]
    check(names == [c[0] for c in cols], f"{what}: columns and their order as in run.rs", f"{names}")
    bad = []
    for i, (name, kind, nullable) in enumerate(cols):
        if i >= len(pf.schema) or pf.schema.column(i).name != name:
            continue
        c = pf.schema.column(i)
        physical, allowed = PARQUET[kind]
        if c.physical_type != physical or logical(c) not in allowed:
            bad.append(f"{name}: {c.physical_type}/{logical(c)}, expected {physical}/{sorted(allowed)}")
        if (c.max_definition_level == 1) != nullable or c.max_repetition_level != 0:
            bad.append(f"{name}: {'optional' if c.max_definition_level else 'required'}, "
                       f"expected {'optional' if nullable else 'required'}")
    check(not bad, f"{what}: Parquet types (signed ints, doubles, UTF8 strings) and nullability", "; ".join(bad))
    md = pf.metadata
    codecs = {md.row_group(g).column(i).compression for g in range(md.num_row_groups) for i in range(md.num_columns)}
    check(codecs <= {"ZSTD"}, f"{what}: zstd compression", f"{codecs}")

    described = duckdb.sql(f"DESCRIBE SELECT * FROM read_parquet('{path}')").fetchall()
    got = [(r[0], r[1]) for r in described]
    want = [(n, DUCKDB[k]) for n, k, _ in cols]
    check(got == want, f"{what}: DuckDB reads it with the column types", f"{got}")
    schema = pl.read_parquet_schema(path) if hasattr(pl, "read_parquet_schema") else pl.read_parquet(path).schema
    got = [(n, str(t)) for n, t in schema.items()]
    want = [(n, POLARS[k]) for n, k, _ in cols]
    check(got == want, f"{what}: polars reads it with the column types", f"{got}")
    return pq.read_table(path)


# ---------------------------------------------------------------------------------------------------------
# Comparing tables.


def same_value(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def table_diff(t1, t2, skip=MAY_DIFFER):
    """None when the tables are equal row for row in every column but `skip`, else the first difference."""
    c1 = [c for c in t1.column_names if c not in skip]
    c2 = [c for c in t2.column_names if c not in skip]
    if c1 != c2:
        return f"columns {c1} vs {c2}"
    if t1.num_rows != t2.num_rows:
        return f"{t1.num_rows} vs {t2.num_rows} rows"
    for name in c1:
        v1, v2 = t1.column(name).to_pylist(), t2.column(name).to_pylist()
        for i, (a, b) in enumerate(zip(v1, v2)):
            if not same_value(a, b):
                return f"row {i}, {name}: {a!r} vs {b!r}"
    return None


def rows_of(table, key="run_id"):
    return {r[key]: r for r in table.to_pylist()}


def example_queries(review_dir, duckdb, pl):
    """The example queries on the review folder `review_dir` (named `review`): (drifted runs in DuckDB, in
    polars, frames over 20 ms in DuckDB, in polars), each a list of row tuples."""
    assert os.path.basename(review_dir) == "review"
    cwd = os.getcwd()
    os.chdir(os.path.dirname(review_dir))
    try:
        con = duckdb.connect()
        drifted_sql = con.sql(DRIFTED_SQL).fetchall()
        offset_sql = con.sql(OFFSET_SQL).fetchall()
        con.close()
        env = {"pl": pl, "runs": pl.read_parquet("review/runs.parquet"),
               "frames": pl.read_parquet("review/frames.parquet")}
        drifted_pl = [tuple(r) for r in eval(DRIFTED_POLARS, env).rows()]
        offset_pl = [tuple(r) for r in eval(OFFSET_POLARS, env).rows()]
    finally:
        os.chdir(cwd)
    return drifted_sql, drifted_pl, offset_sql, offset_pl


# Per run, in turn: (extrinsic_offset_deg, refine_rotation_deg, drift_deg) of the crafted copy.
CRAFTED_RUNS = [(None, None, 0.1), (None, 0.5, None), (0.2, 0.3, 0.29), (0.31, None, None), (0.0, 0.0, 0.0),
                (2.0, 2.1, 0.4)]


def craft_tables(runs, frames, out, pa, pq):
    """Copies of the tables into `out` with CRAFTED_RUNS and offsets of both signs (some null); returns their
    rows."""
    os.makedirs(out)
    runs_rows = runs.to_pylist()
    for i, r in enumerate(runs_rows):
        r["extrinsic_offset_deg"], r["refine_rotation_deg"], r["drift_deg"] = CRAFTED_RUNS[i % len(CRAFTED_RUNS)]
    frames_rows = frames.to_pylist()
    for i, f in enumerate(frames_rows):
        f["offset_ms"] = None if i % 7 == 3 else [-35.0, -20.0, -19.5, 0.0, 12.25, 20.0, 20.5, 48.0][i % 8]
    for rows, table, name in ((runs_rows, runs, "runs.parquet"), (frames_rows, frames, "frames.parquet")):
        pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), os.path.join(out, name), compression="zstd")
    return runs_rows, frames_rows


# ---------------------------------------------------------------------------------------------------------


def normalized(text):
    return " ".join(text.split())


def make_runs(hpano, runs_dir):
    procs = []
    for rel, seed, extra in WALKS:
        out = os.path.join(runs_dir, rel)
        os.makedirs(os.path.dirname(out), exist_ok=True)
        cmd = [hpano, "synth", "--out", out, "--seed", str(seed), *SYNTH, *extra]
        procs.append((rel, subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)))
    ok = True
    for rel, p in procs:
        _, err = p.communicate(timeout=TIMEOUT_S)
        ok &= check(p.returncode == 0, f"hpano synth {rel}", tail(err))
    with open(os.path.join(runs_dir, "bag", "metadata.yaml"), "w") as f:
        f.write(BAG_METADATA)
    name, source, fraction = TRUNCATED
    with open(os.path.join(runs_dir, source), "rb") as f:
        data = f.read()
    with open(os.path.join(runs_dir, name), "wb") as f:
        f.write(data[: int(len(data) * fraction)])
    return ok


def write_wrapper(path, hpano, flaky, broken, log):
    """An hpano that, for `review --parts-only`, logs the run, fails the first time for `flaky` and always for
    `broken`; otherwise it is `hpano`."""
    script = f"""#!/usr/bin/env bash
if [ "$1" = review ] && [[ " $* " == *" --parts-only "* ]]; then
  echo "$2" >> {shq(log)}
  if [ "$2" = {shq(broken)} ]; then echo "wrapper: refusing $2" >&2; exit 3; fi
  if [ "$2" = {shq(flaky)} ] && [ "$(grep -cxF -- {shq(flaky)} {shq(log)})" = 1 ]; then
    echo "wrapper: failing $2 once" >&2; exit 4
  fi
fi
exec {shq(hpano)} "$@"
"""
    with open(path, "w") as f:
        f.write(script)
    os.chmod(path, os.stat(path).st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)


def shq(s):
    return "'" + s.replace("'", "'\\''") + "'"


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    keep = "--keep" in sys.argv[1:]
    if len(args) != 1:
        sys.exit(__doc__)
    hpano = os.path.abspath(args[0])
    start = time.time()
    import duckdb
    import polars as pl
    import pyarrow as pa
    import pyarrow.parquet as pq

    with open(RUN_RS) as f:
        source = f.read()
    run_cols = expected_columns(struct_fields(source, "RunRow"))
    frame_cols = expected_columns(struct_fields(source, "FrameRow"))

    tmp = tempfile.mkdtemp(prefix="hpano-review-test-")
    try:
        runs_dir = os.path.join(tmp, "runs")
        os.makedirs(runs_dir)
        if not make_runs(hpano, runs_dir):
            return
        print(f"     recorded {len(WALKS)} walks (one a bag) and a truncated copy in {time.time() - start:.1f} s")
        inputs = sorted([os.path.join(runs_dir, os.path.dirname(rel) if rel.startswith("bag/") else rel)
                         for rel, _, _ in WALKS] + [os.path.join(runs_dir, TRUNCATED[0])])
        miscalibrated = os.path.join(runs_dir, "more/miscalibrated.mcap")

        # 1. --list
        listed = run([hpano, "review", runs_dir, "--list"])
        got = sorted(l for l in listed.stdout.splitlines() if l.strip())
        check(listed.returncode == 0 and got == inputs, "hpano review FOLDER --list: every run, absolute",
              f"rc {listed.returncode}, {got}, {tail(listed.stderr)}")

        # 2. One machine.
        d1 = os.path.join(tmp, "d1", "review")
        single = run([hpano, "review", runs_dir, "--out", d1, *REVIEW_ARGS])
        print(f"     hpano review (one machine): {single.seconds:.1f} s")
        if not check(single.returncode == 0, "hpano review exits 0 (a damaged file is a row)", tail(single.stderr)):
            return
        check(os.path.isfile(os.path.join(d1, "report.html")), "hpano review writes report.html")
        runs = check_table(os.path.join(d1, "runs.parquet"), run_cols, "runs.parquet", duckdb, pl, pq)
        frames = check_table(os.path.join(d1, "frames.parquet"), frame_cols, "frames.parquet", duckdb, pl, pq)
        if runs is None or frames is None:
            return
        by_path = {r["path"]: r for r in runs.to_pylist()}
        check(sorted(by_path) == inputs and runs.num_rows == len(inputs), "runs.parquet: one row per run",
              f"{runs.num_rows} rows, paths {sorted(by_path)}")
        run_ids = runs.column("run_id").to_pylist()
        check(run_ids == sorted(run_ids) and len(set(run_ids)) == len(run_ids),
              "runs.parquet: sorted by run_id, unique")
        keys = list(zip(frames.column("run_id").to_pylist(), frames.column("frame").to_pylist()))
        check(keys == sorted(keys) and len(set(keys)) == len(keys), "frames.parquet: sorted by (run_id, frame), unique")
        per_run = {}
        for rid, _ in keys:
            per_run[rid] = per_run.get(rid, 0) + 1
        want = {r["run_id"]: r["frames"] for r in runs.to_pylist() if r["frames"]}
        check(frames.num_rows == sum(runs.column("frames").to_pylist()) and per_run == want,
              "frames.parquet: one row per frame of every run", f"{frames.num_rows} rows, {per_run} vs {want}")
        check(all(r["frames"] > 0 for p, r in by_path.items() if p != os.path.join(runs_dir, TRUNCATED[0])),
              "every whole walk has frames", f"{[(p, r['frames']) for p, r in by_path.items()]}")
        trunc = by_path.get(os.path.join(runs_dir, TRUNCATED[0]), {})
        check("damaged" in (trunc.get("flags") or "").split(","), "the truncated copy is flagged damaged",
              f"flags {trunc.get('flags')!r}, damage {trunc.get('damage')!r}")
        check(bool(trunc.get("damage")), "the truncated copy's damage is stated", f"{trunc.get('damage')!r}")
        for p, r in sorted(by_path.items()):
            print(f"     {os.path.relpath(p, runs_dir)}: frames {r['frames']}, extrinsic_offset_deg "
                  f"{r['extrinsic_offset_deg']}, refine_rotation_deg {r['refine_rotation_deg']}, drift_deg "
                  f"{r['drift_deg']}, offset_ms_max_abs {r['offset_ms_max_abs']}, flags {r['flags']!r}")

        # The example queries, in DuckDB and in polars, as docs/review.md shows them.
        docs = normalized(open(DOCS).read()) if os.path.isfile(DOCS) else ""
        for name, text in [("drifted runs (SQL)", DRIFTED_SQL), ("drifted runs (polars)", DRIFTED_POLARS),
                           ("frames over 20 ms (SQL)", OFFSET_SQL), ("frames over 20 ms (polars)", OFFSET_POLARS)]:
            check(normalized(text) in docs, f"docs/review.md shows the query: {name}")
        drifted_sql, drifted_pl, offset_sql, offset_pl = example_queries(d1, duckdb, pl)
        check(drifted_sql == drifted_pl, "drifted runs: DuckDB and polars agree", f"{drifted_sql} vs {drifted_pl}")
        check(offset_sql == offset_pl, "frames over 20 ms: DuckDB and polars agree", f"{offset_sql} vs {offset_pl}")
        drifted = {r[1]: r for r in drifted_sql}
        print(f"     drifted runs: {sorted(os.path.relpath(p, runs_dir) for p in drifted)}; frames over 20 ms: "
              f"{len(offset_sql)}")
        check(miscalibrated in drifted, "the miscalibrated walk is among the drifted runs", f"{drifted_sql}")
        mis_flags = (by_path.get(miscalibrated, {}).get("flags") or "").split(",")
        check("miscalibrated" in mis_flags, "the miscalibrated walk is flagged miscalibrated", f"{mis_flags}")
        flagged = {p for p, r in by_path.items() if "drift" in (r["flags"] or "").split(",")}
        check(flagged <= set(drifted), "the runs flagged drift are among the drifted runs (default thresholds)",
              f"flagged {sorted(flagged)}, query {sorted(drifted)}")
        clean = sorted(set(drifted) - {miscalibrated, os.path.join(runs_dir, TRUNCATED[0])})
        if clean:  # the measures of these tiny walks are noisy (not a failure of the tables or the query)
            print(f"     note: correctly calibrated walks among the drifted runs: "
                  f"{[os.path.relpath(p, runs_dir) for p in clean]}")
        flagged_frames = {(r["run_id"], r["frame"]) for r in frames.to_pylist()
                          if "clock_offset" in (r["flags"] or "").split(",")}
        check(flagged_frames == {(r[0], r[2]) for r in offset_sql},
              "frames over 20 ms = the frames flagged clock_offset (default threshold)",
              f"flagged {sorted(flagged_frames)[:10]}, query {[(r[0], r[2]) for r in offset_sql][:10]}")

        # The same queries on a copy whose measures are set to cases the walks do not reach (offsets of either
        # sign, nulls, values at the thresholds): both engines give the answer computed here.
        crafted = os.path.join(tmp, "crafted", "review")
        runs_c, frames_c = craft_tables(runs, frames, crafted, pa, pq)
        want_drifted = sorted(
            (r["run_id"], r["path"], r["extrinsic_offset_deg"], r["refine_rotation_deg"], r["drift_deg"], r["flags"])
            for r in runs_c if any(v is not None and v > 0.3 for v in
                                   (r["extrinsic_offset_deg"], r["refine_rotation_deg"], r["drift_deg"])))
        paths = {r["run_id"]: r["path"] for r in runs_c}
        want_offset = sorted((f["run_id"], paths[f["run_id"]], f["frame"], f["time_s"], f["offset_ms"])
                             for f in frames_c if f["offset_ms"] is not None and abs(f["offset_ms"]) > 20)
        got = example_queries(crafted, duckdb, pl)
        check(got[0] == want_drifted and got[1] == want_drifted and 0 < len(want_drifted) < len(runs_c),
              "drifted runs (crafted measures, nulls): DuckDB and polars give the expected runs",
              f"{got[0]} / {got[1]} vs {want_drifted}")
        check(got[2] == want_offset and got[3] == want_offset and 0 < len(want_offset) < len(frames_c),
              "frames over 20 ms (crafted offsets, nulls): DuckDB and polars give the expected frames",
              f"{len(got[2])} / {len(got[3])} vs {len(want_offset)} rows")

        # What the drivers rely on: merging a review's own parts gives back its tables.
        remerged = os.path.join(tmp, "remerged")
        shutil.copytree(os.path.join(d1, "parts"), os.path.join(remerged, "parts"))
        merge = run([hpano, "review", "--merge", "--out", remerged])
        if check(merge.returncode == 0, "hpano review --merge of D1's parts exits 0", tail(merge.stderr)):
            for name in ("runs.parquet", "frames.parquet"):
                diff = table_diff(pq.read_table(os.path.join(d1, name)), pq.read_table(os.path.join(remerged, name)))
                check(diff is None, f"hpano review --merge of D1's parts gives D1's {name}", diff)

        # 3. The Ray driver, on a local Ray.
        d2 = os.path.join(tmp, "d2")
        driver = run([sys.executable, DRIVER, runs_dir, "--out", d2, "--hpano", hpano, "--num-cpus", "2",
                      "--", *REVIEW_ARGS], cwd=REPO)
        print(f"     review_ray.py (local Ray, 2 CPUs): {driver.seconds:.1f} s")
        check(driver.returncode == 0, "review_ray.py exits 0", tail(driver.stderr + driver.stdout))
        check(f"[{len(inputs)}/{len(inputs)}]" in driver.stderr, "review_ray.py shows its progress",
              tail(driver.stderr))
        for name in ("runs.parquet", "frames.parquet"):
            path = os.path.join(d2, name)
            if check(os.path.isfile(path), f"review_ray.py writes {name}"):
                diff = table_diff(pq.read_table(os.path.join(d1, name)), pq.read_table(path))
                check(diff is None, f"review_ray.py's {name} equals hpano review's (but {', '.join(MAY_DIFFER)})",
                      diff)
                if os.path.isfile(os.path.join(remerged, name)):
                    diff = table_diff(pq.read_table(os.path.join(remerged, name)), pq.read_table(path))
                    check(diff is None, f"review_ray.py's {name} equals the merge of D1's parts", diff)
        check(os.path.isfile(os.path.join(d2, "report.html")), "review_ray.py writes report.html")

        # 4. Retries and a failure: walk_2 fails once, walk_1 always; the others' parts are already there.
        d3 = os.path.join(tmp, "d3")
        flaky, broken = os.path.join(runs_dir, "walk_2.mcap"), os.path.join(runs_dir, "walk_1.mcap")
        os.makedirs(os.path.join(d3, "parts"))
        kept = set()
        for name in os.listdir(os.path.join(d1, "parts")):
            if name.endswith(".json"):
                with open(os.path.join(d1, "parts", name)) as f:
                    path = json.load(f)["review"]["run"]["path"]
                if path not in (flaky, broken):
                    shutil.copy(os.path.join(d1, "parts", name), os.path.join(d3, "parts", name))
                    kept.add(path)
        check(kept == set(inputs) - {flaky, broken}, "D1's parts name their runs' paths", f"{sorted(kept)}")
        wrapper, log = os.path.join(tmp, "hpano-wrapper"), os.path.join(tmp, "wrapper.log")
        write_wrapper(wrapper, hpano, flaky, broken, log)
        driver = run([sys.executable, DRIVER, runs_dir, "--out", d3, "--hpano", wrapper, "--num-cpus", "2",
                      "--retries", "1", "--", *REVIEW_ARGS], cwd=REPO)
        print(f"     review_ray.py with failures: {driver.seconds:.1f} s")
        calls = open(log).read().splitlines() if os.path.exists(log) else []
        check(driver.returncode == 1, "review_ray.py exits 1 when a run fails after its retries",
              f"rc {driver.returncode}: {tail(driver.stderr)}")
        failed_lines = [l for l in driver.stderr.splitlines() if "failed" in l.lower() and broken in l]
        check(bool(failed_lines), "review_ray.py names the failed run", tail(driver.stderr))
        check(not any(flaky in l or miscalibrated in l for l in driver.stderr.splitlines() if "failed after" in l),
              "review_ray.py names only the failed run", tail(driver.stderr))
        check(calls.count(flaky) == 2, "the run failing once is retried once", f"{calls}")
        check(calls.count(broken) == 2, "the run always failing is tried 1 + --retries times", f"{calls}")
        path3 = os.path.join(d3, "runs.parquet")
        if check(os.path.isfile(path3) and os.path.isfile(os.path.join(d3, "frames.parquet")),
                 "the others' tables are written despite the failure"):
            # Against the merge of D1's parts: what a merge can give (the previous checks compare it with D1).
            runs_m = pq.read_table(os.path.join(remerged, "runs.parquet"))
            frames_m = pq.read_table(os.path.join(remerged, "frames.parquet"))
            runs3 = pq.read_table(path3)
            want = runs_m.filter(pa.array([p != broken for p in runs_m.column("path").to_pylist()]))
            check(table_diff(want, runs3) is None, "runs.parquet: every run but the failed one, as in D1",
                  table_diff(want, runs3))
            frames3 = pq.read_table(os.path.join(d3, "frames.parquet"))
            gone = by_path[broken]["run_id"]
            want = frames_m.filter(pa.array([r != gone for r in frames_m.column("run_id").to_pylist()]))
            check(table_diff(want, frames3) is None, "frames.parquet: every frame but the failed run's",
                  table_diff(want, frames3))
            seconds3 = {r["path"]: r["review_seconds"] for r in runs3.to_pylist()}
            check(all(seconds3.get(p) == by_path[p]["review_seconds"] for p in kept),
                  "runs whose part was already there are not reviewed again (resume)",
                  f"{[(p, seconds3.get(p), by_path[p]['review_seconds']) for p in kept]}")
    finally:
        if keep:
            print(f"     kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
        print(f"     review_test.py: {time.time() - start:.1f} s")


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # a crash of the test itself is a failure, reported in the same form
        import traceback

        traceback.print_exc()
        check(False, "review_test.py ran to the end", f"{type(e).__name__}: {e}")
    print(f"{passed} passed, {failed} failed")
    sys.exit(1 if failed or not passed else 0)
