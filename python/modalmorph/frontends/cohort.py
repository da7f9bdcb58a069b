"""Cohorts: ``modalmorph batch MANIFEST.csv -o DIR`` runs every manifest row's morph on Dask
distributed (a local cluster of worker processes, or an existing scheduler).

Each row that succeeds appears as ``DIR/<id>/`` at once: the worker writes the morph (with the
project's writers, :func:`modalmorph.frontends.commands.run_morph`, or ``run_sequence`` for a
keyframe row) and ``row.json`` into a staging folder ``DIR/.staging/<id>.<random>/`` and renames
it into place, so a killed worker leaves no half-written row folder (only a staging folder,
removed at the end of the batch).
``DIR/summary.csv`` has one line per manifest row; it is rewritten as results arrive.

A rerun skips rows whose folder exists, keeps earlier failures (``--retry-failed`` runs them
again) and runs the rest.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shutil
import threading
import time
import typing
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from ..errors import ModalMorphError
from ..options import CHOICES, OPTION_NAMES, Options
from ..scale import AXIAL_MODES, DEFAULT_NODES, DENSE_COPIES, dense_estimate, plan
from ..io.summary import COLUMNS, draw_summary, read_summary_csv, write_summary_csv

#: Columns every manifest has.
REQUIRED = ("id", "source", "target")
#: Keyframe-sequence columns: ``sequence`` holds the keyframe paths separated by ';' (the row's
#: source and target cells then stay empty); see :func:`modalmorph.sequence`.
SEQUENCE_COLUMNS = {"sequence": str, "periodic": bool, "frames_per_segment": int}
#: Label-image columns and their types (see :func:`modalmorph.io.labels.surface_from_labels`).
LABEL_COLUMNS = {"label": int, "target_vertices": int, "smoothing_iterations": int, "pass_band": float,
                 "largest_component": bool, "extractor": str}
#: The staging folder under DIR.
STAGING = ".staging"
#: Memory of a worker process with modalmorph, VTK and Dask loaded, before any model (bytes;
#: measured 150-200 MB resident), added to each task's estimate.
BASE_BYTES = 256 * 1024 ** 2
#: Dask resource name workers declare (``dask worker --resources MEMORY=8e9``) to have tasks
#: placed by their estimated memory.
RESOURCE = "MEMORY"
#: Rewrite summary.csv at most this often while a batch runs (seconds).
SUMMARY_INTERVAL = 2.0
_ID = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]*$")
_TRUE, _FALSE = ("1", "true", "yes", "y"), ("0", "false", "no", "n")


@dataclass(frozen=True)
class Row:
    """One manifest row, ready for a worker.

    Attributes
    ----------
    id : str
        Row id (its output folder's name).
    source, target : str
        Absolute paths (relative ones are taken from the manifest's folder).
    options : dict
        Engine options given in the row (the rest keep the engine's defaults).
    labels : dict
        Label-image options given in the row.
    sequence : tuple of str
        A keyframe row's keyframe paths (absolute), K0 first; empty for a source/target row, whose
        ``source`` and ``target`` then are the first two keyframes.
    sequence_options : dict
        ``periodic`` and ``frames_per_segment`` when the row gives them.
    error : str or None
        Why the row cannot run (a bad value in one of its cells), found before any work.
    """

    id: str
    source: str
    target: str
    options: dict = field(default_factory=dict)
    labels: dict = field(default_factory=dict)
    sequence: tuple = ()
    sequence_options: dict = field(default_factory=dict)
    error: Optional[str] = None


def _engine_type(name: str):
    hints = typing.get_type_hints(Options)
    text = str(hints[name])
    if name == "damping":
        return "pair"
    if "int" in text and "float" not in text:
        return int
    if "float" in text:
        return float
    return str


def _convert(name: str, text: str, kind):
    try:
        if kind == "pair":
            parts = text.replace(",", " ").split()
            if len(parts) != 2:
                raise ValueError
            return tuple(float(p) for p in parts)
        if kind is bool:
            if text.lower() in _TRUE:
                return True
            if text.lower() in _FALSE:
                return False
            raise ValueError
        if kind is int:
            value = float(text)
            if value != int(value):
                raise ValueError
            return int(value)
        return kind(text)
    except ValueError:
        want = {"pair": "two numbers", bool: "true or false", int: "a whole number", float: "a number"}.get(kind, "text")
        raise ModalMorphError(f"column {name!r}: {text!r} is not {want}") from None


def read_manifest(path: str | os.PathLike) -> list[Row]:
    """The rows of a manifest CSV: ``id,source,target`` plus optional label-image and engine-option
    columns (named as the engine's options, e.g. ``element``, ``steps``, ``damping`` as "0.7 1.0").

    Raises
    ------
    ModalMorphError
        For problems with the manifest as a whole: no such file, a missing or unknown column, an
        empty, unsafe or repeated id.  A bad value in a cell only marks its row (``Row.error``).
    """
    path = Path(path)
    if not path.is_file():
        raise ModalMorphError(f"{path}: no such manifest")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        columns = [c.strip() for c in (reader.fieldnames or [])]
        records = [{(k or "").strip(): (v or "").strip() for k, v in rec.items()} for rec in reader]
    required = ("id",) if "sequence" in columns else REQUIRED
    missing = [c for c in required if c not in columns]
    if missing:
        raise ModalMorphError(f"{path}: the manifest has no {', '.join(missing)} column; its first line "
                              "must name the columns id,source,target or id,sequence (then any options)")
    valid = set(REQUIRED) | set(LABEL_COLUMNS) | set(SEQUENCE_COLUMNS) | set(OPTION_NAMES)
    unknown = [c for c in columns if c not in valid]
    if unknown:
        raise ModalMorphError(f"{path}: unknown column{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}; "
                              f"columns are id, source, target, {', '.join(LABEL_COLUMNS)} or engine options "
                              f"({', '.join(OPTION_NAMES)})")
    rows, seen = [], set()
    for line, rec in enumerate(records, start=2):
        rid = rec.get("id", "")
        if not rid and not any(rec.values()):
            continue
        if not _ID.match(rid):
            raise ModalMorphError(f"{path}, line {line}: id {rid!r} cannot name a folder; use letters, digits, "
                                  "'.', '_' and '-' (not starting with '.' or '-')")
        if rid in seen:
            raise ModalMorphError(f"{path}, line {line}: id {rid!r} appears twice; ids must be unique")
        seen.add(rid)
        options, labels, sequence_options, error = {}, {}, {}, None
        try:
            for name, text in rec.items():
                if not text or name in REQUIRED or name == "sequence":
                    continue
                if name in LABEL_COLUMNS:
                    labels[name] = _convert(name, text, LABEL_COLUMNS[name])
                elif name in SEQUENCE_COLUMNS:
                    sequence_options[name] = _convert(name, text, SEQUENCE_COLUMNS[name])
                elif name in CHOICES:
                    options[name] = text
                else:
                    options[name] = _convert(name, text, _engine_type(name))
        except ModalMorphError as exc:
            error = str(exc)
        keyframes = tuple(_resolved(path, k.strip()) for k in rec.get("sequence", "").split(";") if k.strip())
        if keyframes:
            if (rec.get("source") or rec.get("target")) and error is None:
                error = "the row gives both a sequence and a source or target; give one of them"
            elif len(keyframes) < 2 and error is None:
                error = "a sequence needs at least two keyframes, separated by ';'"
            elif labels and error is None:
                error = "label-image columns apply to source,target rows, not to keyframe sequences"
            paths = [keyframes[0], keyframes[min(1, len(keyframes) - 1)]]
        else:
            paths = [_resolved(path, rec.get(name, "")) for name in ("source", "target")]
            for name in ("source", "target"):
                if not rec.get(name) and error is None:
                    error = f"the row has no {name}"
            if sequence_options and error is None:
                error = "periodic and frames_per_segment apply to keyframe sequences (a sequence column)"
        rows.append(Row(rid, paths[0], paths[1], options, labels, keyframes, sequence_options, error))
    if not rows:
        raise ModalMorphError(f"{path}: the manifest has no rows")
    return rows


def _resolved(manifest: Path, text: str) -> str:
    """A manifest cell's path, absolute (relative ones are taken from the manifest's folder)."""
    p = Path(text)
    return str(p if p.is_absolute() else (manifest.parent / p).resolve())


def _point_count(path: str, labels: dict) -> tuple[int, int]:
    """Vertex count and dimension a row's input will have (label images: the extraction target,
    assuming a 3D volume; surfaces: read)."""
    from ..io.labels import is_label_image
    if is_label_image(path):
        return int(labels.get("target_vertices") or DEFAULT_NODES[3]), 3
    from ..io.vtkio import polydata_points, read_polydata
    pts = polydata_points(read_polydata(path))
    flat = pts.shape[0] > 0 and float(pts[:, 2].max() - pts[:, 2].min()) == 0.0
    return int(pts.shape[0]), 2 if flat else 3


def estimate_bytes(row: Row) -> int:
    """Peak memory of one row's task, from the engine's own plan (:func:`modalmorph.scale.plan`):
    the dense eigensolves' matrices on the dense path, the sampled nodes' on the reduced Sclaroff
    path, the truss's retained modes on the reduced bar path; plus the frames and
    :data:`BASE_BYTES`.

    Raises
    ------
    ModalMorphError
        When an input cannot be read, or the options are invalid.
    """
    from ..options import make_options
    opts = make_options(**row.options)
    (n1, d1), (n2, _) = _point_count(row.source, row.labels), _point_count(row.target, row.labels)
    frame_count = opts.frames
    if row.sequence:   # K0's mesh morphed to every keyframe: the largest segment, all frames kept
        n2 = max(_point_count(k, {})[0] for k in row.sequence[1:])
        segments = len(row.sequence) - 1 + int(bool(row.sequence_options.get("periodic")))
        frame_count = segments * (row.sequence_options.get("frames_per_segment") or opts.frames)
    dim = opts.dim or d1
    p = plan(n1, n2, dim, opts.element, opts.scale, opts.nodes)
    if p.path == "dense":
        model = p.dense_bytes
    elif p.nodes is not None:
        model = dense_estimate((p.nodes, p.nodes), dim)[1]
    else:
        model = 8.0 * DENSE_COPIES * max(n1, n2) * dim * (AXIAL_MODES + 1)
    frames = 8.0 * frame_count * n1 * dim * 3  # frames, and the interpolation around them
    return int(BASE_BYTES + model + frames)


class _PeakMemory:
    """Largest resident memory of this process while it runs (sampled every 10 ms by a thread)."""

    def __init__(self) -> None:
        self.peak = 0
        self._stop = threading.Event()
        try:
            import psutil
            self._process = psutil.Process()
        except ImportError:  # psutil comes with distributed; without it no figure is given
            self._process = None
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self) -> None:
        while True:
            self.peak = max(self.peak, self._process.memory_info().rss)
            if self._stop.wait(0.01):
                return

    def __enter__(self) -> "_PeakMemory":
        if self._process is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._process is not None:
            self._thread.join()


def _record(row: Row, status: str, error: str = "", estimated: Optional[int] = None, **values) -> dict:
    out = {c: None for c in COLUMNS}
    out.update(id=row.id, status=status, error=error, source=row.source, target=row.target,
               estimated_memory_mb=None if estimated is None else round(estimated / 2 ** 20, 1))
    out.update(values)
    return out


def _message(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if isinstance(exc, ModalMorphError) else f"{type(exc).__name__}: {text}"


def run_row(row: Row, out_dir: str, estimated: Optional[int] = None) -> dict:
    """Morph one row into ``out_dir/<id>/`` (staged, then renamed); its summary record.

    Never raises for a problem of the row itself: a failed row's record has status ``failed`` and
    the error message.  Runs on a Dask worker (or anywhere).
    """
    from .commands import run_morph, run_sequence
    from ..io.report import write_json
    final = Path(out_dir) / row.id
    staging = Path(out_dir) / STAGING / f"{row.id}.{uuid.uuid4().hex[:12]}"
    t0 = time.perf_counter()
    try:
        with _PeakMemory() as memory:
            staging.mkdir(parents=True)
            if row.sequence:
                result, shapes = run_sequence([Path(k) for k in row.sequence], staging / "morph.pvd",
                                              row.options, None, **row.sequence_options)
                matched = min(result.metrics["matched"]) / shapes[0].n
            else:
                result, S, _ = run_morph(Path(row.source), Path(row.target), staging / "morph.pvd",
                                         row.options, None, row.labels)
                matched = result.match.n_matched / S.n
        m = result.metrics
        record = _record(row, "ok", estimated=estimated, matched_fraction=matched,
                         final_mean_distance=float(m["mean_distance"][-1]),
                         final_hausdorff=float(m["hausdorff"][-1]), seconds=time.perf_counter() - t0,
                         peak_memory_mb=round(memory.peak / 2 ** 20, 1) if memory.peak else None)
        write_json(dict(record, options=row.options, labels=row.labels, sequence=list(row.sequence),
                        **row.sequence_options), staging / "row.json")
        try:
            os.rename(staging, final)
        except OSError:
            # Dask ran this task twice (a worker thought lost finished after all): keep the first.
            if not (final / "row.json").is_file():
                raise
        return record
    except Exception as exc:  # one bad row never stops the batch: its error goes in the summary
        return _record(row, "failed", _message(exc), estimated=estimated, seconds=time.perf_counter() - t0)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def done_record(row: Row, out_dir: Path) -> Optional[dict]:
    """The record of a row already done (its folder holds row.json), else None."""
    path = out_dir / row.id / "row.json"
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return {c: saved.get(c) for c in COLUMNS}


@dataclass
class BatchResult:
    """What a batch did.

    Attributes
    ----------
    records : list of dict
        One summary record per manifest row, in manifest order (columns :data:`COLUMNS`).
    ran, skipped : int
        Rows attempted in this run, and rows already done (or failed before) that were not rerun.
    """

    records: list
    ran: int
    skipped: int

    @property
    def failed(self) -> int:
        """Rows whose status is not ok."""
        return sum(r["status"] != "ok" for r in self.records)


def _worker_limits(client) -> tuple[float, bool]:
    """The largest worker memory limit (bytes, inf when unknown) and whether every worker declares
    the :data:`RESOURCE` resource."""
    workers = client.scheduler_info().get("workers", {}) if hasattr(client, "scheduler_info") else {}
    limits = [w.get("memory_limit") or math.inf for w in workers.values()]
    declared = bool(workers) and all(RESOURCE in (w.get("resources") or {}) for w in workers.values())
    return (max(limits) if limits else math.inf), declared


def _connect(workers: Optional[int], scheduler: Optional[str], scheduler_file: Optional[str]):
    """A client, and the local cluster it owns (None for an existing scheduler)."""
    from distributed import Client, LocalCluster
    if scheduler or scheduler_file:
        return Client(scheduler, scheduler_file=scheduler_file, timeout="30s"), None
    n = int(workers or os.cpu_count() or 1)
    if n < 1:
        raise ModalMorphError(f"--workers must be at least 1, got {workers}")
    import psutil
    memory = psutil.virtual_memory().total // n
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", memory_limit=memory, resources={RESOURCE: memory})
    return Client(cluster), cluster


def run_batch(manifest: str | os.PathLike, out_dir: str | os.PathLike, workers: Optional[int] = None,
              scheduler: Optional[str] = None, scheduler_file: Optional[str] = None,
              retry_failed: bool = False, progress: Optional[Callable[[float, str], None]] = None,
              client=None) -> BatchResult:
    """Run a manifest's rows on Dask; write ``out_dir/<id>/``, ``summary.csv`` and ``summary.png``.

    Parameters
    ----------
    manifest : path
        The manifest CSV (see :func:`read_manifest`).
    out_dir : path
        Output folder (created).
    workers : int, optional
        Worker processes of the local cluster (default: one per core), each one thread.
    scheduler, scheduler_file : str, optional
        Address (``tcp://host:8786``) or scheduler file of an existing Dask scheduler instead.
    retry_failed : bool
        Run rows that failed in an earlier run again (by default they keep their failure).
    progress : callable, optional
        ``progress(fraction, message)`` after every finished row.
    client : distributed.Client, optional
        Use this client (its cluster is left running).

    Returns
    -------
    BatchResult
    """
    rows = read_manifest(manifest)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    previous = read_summary_csv(out / "summary.csv")
    records: dict[str, dict] = {}
    todo: list[Row] = []
    skipped = 0
    for row in rows:
        done = done_record(row, out)
        before = previous.get(row.id)
        if done is not None:
            records[row.id] = done
            skipped += 1
        elif before is not None and before.get("status") == "failed" and not retry_failed:
            records[row.id] = _record(row, "failed", before.get("error") or "failed in an earlier run")
            skipped += 1
        elif row.error is not None:
            records[row.id] = _record(row, "failed", row.error)
        else:
            todo.append(row)
    estimates = {}
    for row in todo:
        try:
            estimates[row.id] = estimate_bytes(row)
        except Exception as exc:  # a row whose inputs cannot even be read fails alone
            records[row.id] = _record(row, "failed", _message(exc))
    todo = [r for r in todo if r.id in estimates]
    total, finished = len(rows), len(rows) - len(todo)

    def tick() -> None:
        if progress is not None:
            bad = sum(r["status"] != "ok" for r in records.values())
            progress(finished / total, f"{finished}/{total} pairs, {bad} failed")

    def summary() -> list[dict]:
        return [records.get(r.id) or _record(r, "pending") for r in rows]

    if todo:
        own_client, own_cluster = client is None, None
        if own_client:
            client, own_cluster = _connect(workers, scheduler, scheduler_file)
        try:
            limit, declared = _worker_limits(client)
            futures = {}
            for row in todo:
                need = estimates[row.id]
                if need > limit:
                    records[row.id] = _record(row, "failed", f"estimated {need / 2 ** 30:.1f} GB of memory, more "
                                              f"than the largest worker's {limit / 2 ** 30:.1f} GB; use scale="
                                              "reduced or fewer target_vertices", estimated=need)
                    finished += 1
                    continue
                key = f"modalmorph-row-{row.id}-{uuid.uuid4().hex[:8]}"
                resources = {RESOURCE: need} if declared else None
                futures[client.submit(run_row, row, str(out), need, key=key, pure=False,
                                      resources=resources)] = row
            from distributed import as_completed
            tick()
            last = 0.0
            for future in as_completed(list(futures)):
                row = futures[future]
                try:
                    records[row.id] = future.result()
                except Exception as exc:  # the task itself died (e.g. its worker was killed too often)
                    records[row.id] = _record(row, "failed", _message(exc), estimated=estimates[row.id])
                finished += 1
                tick()
                if time.monotonic() - last > SUMMARY_INTERVAL:
                    write_summary_csv(summary(), out / "summary.csv")
                    last = time.monotonic()
        finally:
            if own_client:
                client.close()
            if own_cluster is not None:
                own_cluster.close()
    else:
        tick()
    final = summary()
    write_summary_csv(final, out / "summary.csv")
    if any(r["status"] == "ok" for r in final):
        try:
            draw_summary(final, out / "summary.png")
        except ImportError:
            pass  # matplotlib is an optional extra; summary.csv holds everything
    shutil.rmtree(out / STAGING, ignore_errors=True)
    return BatchResult(final, len(rows) - skipped, skipped)


def add_batch_parser(sub) -> None:
    """The ``batch`` sub-command's arguments."""
    p = sub.add_parser("batch", help="morph every row of a manifest on Dask (a local cluster or a scheduler)",
                       description="Morph every row of MANIFEST.csv (columns id,source,target, optional "
                                   "label-image and engine-option columns; or id,sequence with keyframe paths "
                                   "separated by ';') into DIR/<id>/, with DIR/summary.csv.")
    p.add_argument("manifest", type=Path, help="manifest CSV")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder DIR")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="worker processes of a local cluster [default: one per core]")
    where.add_argument("--scheduler", default=None, help="address of a running Dask scheduler (tcp://host:8786)")
    where.add_argument("--scheduler-file", default=None, help="scheduler file of a running Dask scheduler")
    p.add_argument("--retry-failed", action="store_true", help="run rows that failed in an earlier run again")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run_batch_command(args: argparse.Namespace, progress) -> int:
    """``modalmorph batch``: 0 when every row is ok, 1 when some failed (see summary.csv)."""
    if args.workers is not None and args.workers < 1:
        raise ModalMorphError(f"--workers must be at least 1, got {args.workers}")
    try:
        import distributed  # noqa: F401 -- only whether it is installed
    except ImportError:
        raise ModalMorphError("modalmorph batch runs on Dask distributed; pip install 'modalmorph[cohort]'") from None
    result = run_batch(args.manifest, args.output, workers=args.workers, scheduler=args.scheduler,
                       scheduler_file=args.scheduler_file, retry_failed=args.retry_failed, progress=progress)
    if not args.quiet:
        print(f"{len(result.records) - result.failed} ok, {result.failed} failed of {len(result.records)} rows "
              f"({result.ran} run now, {result.skipped} skipped: done or failed before); {args.output}/summary.csv")
    return 1 if result.failed else 0
