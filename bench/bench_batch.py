"""Cohort throughput: a batch of synthetic pairs on a local Dask cluster of 1 and 2 worker
processes against the same pairs in one Python loop (same per-row work and files, no Dask).

    python bench/bench_batch.py [--pairs 40] [--kind 2d|3d] [--repeats 1]

Prints a table: wall-clock seconds, pairs per minute, seconds per pair, and the overhead per pair
against the loop (cluster start-up included, and without it).  Every process uses one BLAS
thread (Dask's nanny sets that for its workers; this script sets it for the loop), so the
comparison is per core.  Timings on a shared machine are noisy: the minimum of ``--repeats`` runs
is reported.
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402 -- after the thread settings, which must precede numpy
import csv  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "python"))

from modalmorph import synthetic  # noqa: E402
from modalmorph.frontends.cohort import read_manifest, run_batch, run_row  # noqa: E402
from modalmorph.io.vtkio import polydata_from_shape, write_polydata  # noqa: E402


def write_cohort(folder: Path, pairs: int, kind: str) -> Path:
    """``pairs`` synthetic pairs (different seeds) and their manifest (engine defaults)."""
    rows = [("id", "source", "target")]
    for i in range(pairs):
        pair = synthetic.contour_pair(seed=i) if kind == "2d" else synthetic.surface_pair(seed=i)
        src, tgt = folder / f"s{i:03d}.vtp", folder / f"t{i:03d}.vtp"
        write_polydata(polydata_from_shape(pair.source), src)
        write_polydata(polydata_from_shape(pair.target), tgt)
        rows.append((f"pair{i:03d}", src.name, tgt.name))
    manifest = folder / "manifest.csv"
    with manifest.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return manifest


def loop(manifest: Path, out: Path) -> float:
    """Every row by :func:`run_row` in this process; wall seconds."""
    rows = read_manifest(manifest)
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    for row in rows:
        record = run_row(row, str(out))
        if record["status"] != "ok":
            raise SystemExit(f"{row.id} failed: {record['error']}")
    return time.perf_counter() - t0


def batch(manifest: Path, out: Path, workers: int) -> float:
    t0 = time.perf_counter()
    result = run_batch(manifest, out, workers=workers)
    seconds = time.perf_counter() - t0
    if result.failed:
        raise SystemExit(f"{result.failed} rows failed; see {out}/summary.csv")
    return seconds


def startup(workers: int) -> float:
    """Seconds to start and stop a local cluster of ``workers`` processes (no work)."""
    from distributed import Client, LocalCluster
    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        client.wait_for_workers(workers)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=40)
    parser.add_argument("--kind", choices=("2d", "3d"), default="2d",
                        help="synthetic contour pairs (60/48 nodes) or surface pairs (150/120 nodes)")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    try:
        manifest = write_cohort(work, args.pairs, args.kind)
        best: dict = {}
        for r in range(args.repeats):
            runs = {"loop": lambda o: loop(manifest, o), "dask 1 worker": lambda o: batch(manifest, o, 1),
                    "dask 2 workers": lambda o: batch(manifest, o, 2)}
            for name, run in runs.items():
                seconds = run(work / f"out_{r}_{name.replace(' ', '_')}")
                best[name] = min(best.get(name, float("inf")), seconds)
            for n in (1, 2):
                key = f"start-up {n}"
                best[key] = min(best.get(key, float("inf")), startup(n))
        n = args.pairs
        print(f"{n} {args.kind} pairs, engine defaults, min of {args.repeats} run(s), {os.cpu_count()} cores\n")
        print("| run | wall s | pairs/min | s per pair | overhead per pair vs loop, s | same without cluster start-up, s |")
        print("|---|---|---|---|---|---|")
        base = best["loop"]
        for name, workers in (("loop", 0), ("dask 1 worker", 1), ("dask 2 workers", 2)):
            s = best[name]
            if workers == 0:
                print(f"| {name} | {s:.1f} | {60 * n / s:.1f} | {s / n:.3f} | – | – |")
                continue
            # Overhead per pair: the extra core-seconds each pair costs over the loop.
            over = (s * workers - base) / n
            warm = ((s - best[f'start-up {workers}']) * workers - base) / n
            print(f"| {name} | {s:.1f} | {60 * n / s:.1f} | {s / n:.3f} | {over:.3f} | {warm:.3f} |")
        print(f"\ncluster start-up and shut-down: {best['start-up 1']:.1f} s (1 worker), "
              f"{best['start-up 2']:.1f} s (2 workers)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
