#!/usr/bin/env python3
"""`hpano review` over a Ray cluster: one Ray task per run, the tables and the report merged on the driver.

Usage: scripts/review_ray.py PATH... --out DIR [--hpano BIN] [--address ADDR] [--num-cpus N]
                             [--cpus-per-task N] [--retries N] [-- EXTRA ARGS FOR hpano review]

1. `hpano review PATH... --list` (on the driver) finds the runs: .mcap files and rosbag2 bag folders.
2. One Ray task per run runs `hpano review RUN --out TMP --parts-only EXTRA...` on a worker and returns the
   part files of TMP/parts/ as bytes: workers need not share the driver's disk, but every recording path must
   be readable at the same absolute path on every node (a shared mount), and hpano must be installed on every
   node (`hpano` on PATH, or --hpano with a path valid everywhere). A task whose hpano exits non-zero (or
   whose worker dies) is retried --retries times.
3. The parts are written to DIR/parts/, then `hpano review --merge --out DIR` (on the driver) writes
   DIR/runs.parquet, DIR/frames.parquet and DIR/report.html.
A part already in DIR/parts/ travels with its run's task, so hpano skips a run whose part is up to date (same
path, size, mtime, options; pass `-- --fresh` to review everything again): an interrupted review resumes.

Without --address (and without RAY_ADDRESS, which `ray job submit` sets) a local Ray is started with
--num-cpus CPUs. Exits 0 when every run was reviewed; 1 when some failed after their retries (they are named
on stderr; the tables of the others are still written); 2 on bad arguments or when listing or merging fails.
See docs/review.md, "Running on a Ray cluster".
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time


def split_extra(argv):
    """The arguments before the first `--` (the driver's) and after it (passed to every `hpano review`)."""
    if "--" in argv:
        i = argv.index("--")
        return argv[:i], argv[i + 1 :]
    return argv, []


def parse_args(argv):
    own, extra = split_extra(argv)
    p = argparse.ArgumentParser(
        prog="review_ray.py",
        description="hpano review with one Ray task per run (docs/review.md).",
        usage="%(prog)s PATH... --out DIR [options] [-- EXTRA ARGS FOR hpano review]",
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help=".mcap files, bag folders, or folders to search")
    p.add_argument("--out", required=True, help="output folder: parts/, runs.parquet, frames.parquet, report.html")
    p.add_argument("--hpano", help="the hpano binary (default: target/release/hpano, target/debug/hpano, hpano)")
    p.add_argument("--address", help="a Ray cluster to connect to (e.g. auto); default: $RAY_ADDRESS or a local Ray")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray (default: all)")
    p.add_argument("--cpus-per-task", type=float, default=1, help="CPUs Ray reserves for each run (default 1)")
    p.add_argument("--retries", type=int, default=2, help="retries of a failed task (default 2)")
    args = p.parse_args(own)
    if args.retries < 0:
        p.error("--retries must be >= 0")
    if args.cpus_per_task <= 0:
        p.error("--cpus-per-task must be > 0")
    for flag in ("--out", "--list", "--merge", "--parts-only"):
        if flag in extra or any(a.startswith(flag + "=") for a in extra):
            p.error(f"{flag} after `--`: the driver sets it itself")
    args.extra = extra
    return args


def resolve_hpano(given):
    """The binary for the driver's own calls, and the name the workers run (equal unless only on PATH)."""
    if given:
        path = shutil.which(given) if os.sep not in given else given
        if not path or not os.access(path, os.X_OK):
            sys.exit(f"review_ray: --hpano {given}: not an executable")
        # A bare name is looked up on each worker's PATH; a path is used as given (made absolute).
        return (path, given) if os.sep not in given else (os.path.abspath(path),) * 2
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    candidates = [os.path.join(base, "target", p, "hpano") for base in (".", repo) for p in ("release", "debug")]
    for candidate in candidates:
        if os.access(candidate, os.X_OK):
            return (os.path.abspath(candidate),) * 2
    path = shutil.which("hpano")
    if not path:
        sys.exit("review_ray: no hpano binary: pass --hpano, build target/release/hpano, or put hpano on PATH")
    return path, "hpano"


class ReviewFailed(RuntimeError):
    """`hpano review` of one run exited non-zero or wrote no part."""


def review_one(hpano, run, extra, previous):
    """Reviews one run on a worker; returns [(part file name, bytes)]. `previous`: the run's part from an
    earlier review, if any, put in place first so hpano skips the run when it is up to date."""
    with tempfile.TemporaryDirectory(prefix="hpano-review-") as tmp:
        parts = os.path.join(tmp, "parts")
        os.makedirs(parts)
        for name, data in previous:
            with open(os.path.join(parts, name), "wb") as f:
                f.write(data)
        cmd = [hpano, "review", run, "--out", tmp, "--parts-only", *extra]
        try:
            done = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True, errors="replace")
        except OSError as e:
            raise ReviewFailed(f"{hpano}: {e}") from None
        if done.returncode != 0:
            tail = done.stderr.strip().splitlines()[-5:]
            raise ReviewFailed(f"hpano review exited with status {done.returncode}: " + " | ".join(tail))
        out = []
        for name in sorted(os.listdir(parts)):
            if name.endswith(".json"):
                with open(os.path.join(parts, name), "rb") as f:
                    out.append((name, f.read()))
        if not out:
            raise ReviewFailed("hpano review exited 0 but wrote no part file")
        return out


def previous_parts(parts_dir):
    """Part files already in DIR/parts/, by the run path they review: {path: [(name, bytes)]}."""
    import json

    found = {}
    if not os.path.isdir(parts_dir):
        return found
    for name in sorted(os.listdir(parts_dir)):
        if not name.endswith(".json"):
            continue
        try:
            with open(os.path.join(parts_dir, name), "rb") as f:
                data = f.read()
            path = json.loads(data)["review"]["run"]["path"]
        except (OSError, ValueError, KeyError, TypeError):
            continue  # not a part this driver can place; hpano's merge decides what to do with it
        found.setdefault(path, []).append((name, data))
    return found


def write_part(parts_dir, name, data):
    if os.path.basename(name) != name or name.startswith("."):
        raise ValueError(f"unexpected part file name {name!r}")
    fd, tmp = tempfile.mkstemp(dir=parts_dir, prefix=".tmp-", suffix=".json")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, os.path.join(parts_dir, name))
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def failure_message(err):
    """The worker's own exception message, without Ray's traceback wrapping."""
    cause = getattr(err, "cause", None)
    if isinstance(cause, BaseException):
        return str(cause) or type(cause).__name__
    text = str(err).strip().splitlines()
    return text[-1] if text else type(err).__name__


def main(argv):
    args = parse_args(argv)
    hpano, worker_hpano = resolve_hpano(args.hpano)

    listed = subprocess.run(
        [hpano, "review", *args.paths, "--list"], stdin=subprocess.DEVNULL, capture_output=True, text=True
    )
    if listed.returncode != 0:
        sys.stderr.write(listed.stderr)
        print(f"review_ray: `hpano review --list` exited with status {listed.returncode}", file=sys.stderr)
        return 2
    runs = [line for line in listed.stdout.splitlines() if line.strip()]

    out = os.path.abspath(args.out)
    parts_dir = os.path.join(out, "parts")
    os.makedirs(parts_dir, exist_ok=True)
    previous = previous_parts(parts_dir)

    # Quiet Ray: no dashboard, no worker log forwarding, only errors from its Python logger.
    import logging

    import ray

    address = args.address or os.environ.get("RAY_ADDRESS")
    init = dict(log_to_driver=False, logging_level=logging.ERROR, configure_logging=True)
    if address:
        if args.num_cpus is not None:
            print("review_ray: --num-cpus is for a local Ray; the cluster's CPUs are used", file=sys.stderr)
        ray.init(address=address, **init)
    else:
        ray.init(num_cpus=args.num_cpus, include_dashboard=False, **init)

    task = ray.remote(review_one).options(
        num_cpus=args.cpus_per_task, max_retries=args.retries, retry_exceptions=True
    )
    start = time.time()
    pending = {}
    for run in runs:
        pending[task.remote(worker_hpano, run, args.extra, previous.get(run, []))] = run
    total, done, failed = len(runs), 0, []
    print(f"review_ray: {total} runs, {args.retries} retries each", file=sys.stderr)
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            run = pending.pop(ref)
            done += 1
            try:
                for name, data in ray.get(ref):
                    write_part(parts_dir, name, data)
                status = "ok"
            except Exception as err:  # the task's exception after its retries, or a lost worker
                failed.append((run, failure_message(err)))
                status = "FAILED"
            print(f"review_ray: [{done}/{total}] {status} {run} ({time.time() - start:.1f} s)", file=sys.stderr)
    ray.shutdown()

    if any(name.endswith(".json") for name in os.listdir(parts_dir)):
        merged = subprocess.run([hpano, "review", "--merge", "--out", out], stdin=subprocess.DEVNULL)
        if merged.returncode != 0:
            print(f"review_ray: `hpano review --merge` exited with status {merged.returncode}", file=sys.stderr)
            return 2
    else:
        print(f"review_ray: no part to merge in {parts_dir}", file=sys.stderr)
    for run, why in failed:
        print(f"review_ray: failed after {args.retries} retries: {run}: {why}", file=sys.stderr)
    reviewed = total - len(failed)
    print(f"review_ray: {reviewed} of {total} runs reviewed into {out}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
