"""A cohort's summary: ``summary.csv`` (one row per manifest row) and ``summary.png`` (its plot)."""
from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path

#: Columns of summary.csv, in order.  Distances are fractions of the target's bounding-box
#: diagonal (as in the morph's JSON); seconds are wall-clock on the worker; memory in MB.
COLUMNS = ("id", "status", "error", "matched_fraction", "final_mean_distance", "final_hausdorff",
           "seconds", "peak_memory_mb", "estimated_memory_mb", "source", "target")


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def write_summary_csv(rows: list[dict], path: str | os.PathLike) -> None:
    """Write the summary atomically (a reader never sees half a file)."""
    path = Path(path)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in COLUMNS])
    fd, tmp = tempfile.mkstemp(suffix=".csv", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(buf.getvalue())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_summary_csv(path: str | os.PathLike) -> dict[str, dict]:
    """A previous summary by row id (empty when there is none)."""
    path = Path(path)
    if not path.is_file():
        return {}
    with path.open(newline="") as fh:
        return {r["id"]: r for r in csv.DictReader(fh) if r.get("id")}


def draw_summary(rows: list[dict], path: str | os.PathLike) -> None:
    """Two panels: each row's final mean and Hausdorff distance (failed rows marked), and seconds
    against peak memory per row."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.5), dpi=100)
    order = sorted(ok, key=lambda r: float(r["final_mean_distance"]))
    x = range(len(order))
    a.plot(x, [100 * float(r["final_mean_distance"]) for r in order], "o-", ms=3, label="mean distance")
    a.plot(x, [100 * float(r["final_hausdorff"]) for r in order], "s-", ms=3, label="Hausdorff")
    a.set_xlabel("row (sorted by final mean distance)")
    a.set_ylabel("final distance to target, % of its diagonal")
    a.set_title(f"{len(ok)} ok, {len(failed)} failed of {len(rows)}")
    a.legend()
    b.scatter([float(r["seconds"]) for r in ok], [float(r["peak_memory_mb"] or 0) for r in ok], s=12)
    b.set_xlabel("seconds per row")
    b.set_ylabel("peak memory of the worker, MB")
    b.set_title("cost per row")
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=Path(path).parent)
    os.close(fd)
    try:
        fig.savefig(tmp, format="png")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
