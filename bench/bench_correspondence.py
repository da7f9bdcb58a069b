"""Correspondence against ground truth on real anatomy: ModalMorph and the registration peers.

    sh bench/setup.sh                                     # once: bench/.venv with the peers
    bench/.venv/bin/python bench/bench_correspondence.py [--cases NAME ...] [--budget 60]
        [--large] [--json out/bench_correspondence.json]

For every case of bench/cases.py (real shapes, truth carried through independent resampling, a
smooth warp and a similarity) and every method, one run: precision (share of matched source
vertices whose matched target point lies within 1.5 median target spacings of the truth), matched
share, median error over the target's bounding-box diagonal, and seconds (the call only, after
import; each method runs in its own forked process under a time budget and a memory cap, so one
slow peer cannot hang the bench).  ModalMorph runs on the shapes as given; the peers after
centring and scaling both sides, and their registered source points are projected onto the
target surface (ModalMorph's paper-only matches are target vertices; its refined matches are
points of the target surface).  ``--large`` adds the Conte69 series 10k -> 100k vertices for
ModalMorph (time, peak memory, median error; the 100k pair also with a 20-frame morph) and the
peers that scale to it.  Prints markdown tables; writes JSON.
"""
from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing as mp
import os
import platform
import resource
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases as C  # noqa: E402
import peers as P  # noqa: E402

import modalmorph as mm  # noqa: E402
from modalmorph.geometry import frame_of  # noqa: E402

PAPER, REFINED = "ModalMorph paper-only", "ModalMorph refined"


def has_refiner() -> bool:
    """True once the matcher takes ``refine`` (the modal-CPD refinement has landed)."""
    return "refine" in getattr(mm.Options, "__dataclass_fields__", {})


def _rss_bytes(pid: int | str = "self") -> int:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return 0


# --------------------------------------------------------------------------------------------
# The methods: each returns (positions (n1, dim) with NaN rows for unmatched, extra info)
# --------------------------------------------------------------------------------------------

def modalmorph_positions(case: C.Case, refine: str | None, morph_steps: int = 0) -> tuple[np.ndarray, dict]:
    """ModalMorph's matched target point per source vertex (NaN where unmatched).

    ``refine=None`` calls the matcher with its defaults; otherwise ``refine=...`` is passed.
    ``morph_steps`` > 0 runs :func:`modalmorph.morph` with that many steps (tol 0: all of them) and
    reads the match from it.
    """
    kw = {} if refine is None else {"refine": refine}
    info: dict = {}
    if morph_steps:
        r = mm.morph(case.source, case.target, steps=morph_steps, tol=0.0, **kw)
        m = r.match
        info["frames"] = int(len(r.frames))
        info["final_mean_distance"] = float(r.metrics["mean_distance"][-1])
    else:
        m = mm.match(case.source, case.target, **kw)
    idx = np.asarray(m.target_index)
    pos = getattr(m, "positions", None)
    pos = case.target.points[np.maximum(idx, 0)] if pos is None else np.array(pos, dtype=np.float64)
    pos = pos.astype(np.float64)
    pos[idx < 0] = np.nan
    conf = getattr(m, "confidence", None)
    if conf is not None:
        info["median_confidence"] = float(np.median(conf))
    return pos, info


def peer_positions(case: C.Case, name: str) -> tuple[np.ndarray, dict]:
    """A peer's registered source, after centring and scaling both sides, on the target surface."""
    f1, f2 = frame_of(case.source.points), frame_of(case.target.points)
    Y, X = f1.apply(case.source.points), f2.apply(case.target.points)
    tris = C._triangles(case.target) if case.dim == 3 else None
    moved = P.PEERS[name](Y, X, target_triangles=tris)
    if not np.all(np.isfinite(moved)):
        return np.full_like(case.truth, np.nan), {"note": "non-finite output"}
    return case.project(f2.undo(moved)), {}


def _child(conn, fn, args, repeat: int, repeat_below: float) -> None:
    import warnings

    warnings.simplefilter("ignore")  # the peers' numerical warnings; their results are scored
    try:
        rss0 = _rss_bytes()
        times = []
        while True:
            t0 = time.perf_counter()
            pos, info = fn(*args)
            times.append(time.perf_counter() - t0)
            if len(times) >= repeat or sum(times) > repeat_below:
                break
        seconds = min(times)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        conn.send(("ok", pos, info, seconds, peak, rss0))
    except BaseException as e:  # report every failure, the parent scores it
        conn.send(("error", f"{type(e).__name__}: {e}".splitlines()[0][:200], traceback.format_exc()))
    finally:
        conn.close()


def run_limited(fn, args, budget: float, mem_gb: float, repeat: int = 1, repeat_below: float = 0.0) -> dict:
    """Run ``fn(*args)`` in a forked process; stop it past ``budget`` s or ``mem_gb`` GB resident.

    The call is repeated (up to ``repeat`` times, while the runs so far took under ``repeat_below``
    s in all) and the fastest run's seconds are reported: the machine is shared and noisy.
    """
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(child, fn, args, repeat, repeat_below), daemon=True)
    wall0 = time.perf_counter()
    p.start()
    child.close()
    status, msg = None, None
    while status is None:
        if parent.poll(0.25):
            try:
                msg = parent.recv()
                status = msg[0]
            except EOFError:
                status = "error"
                msg = ("error", f"worker died (exit code {p.exitcode})", "")
        elif time.perf_counter() - wall0 > budget:
            status = "timeout"
        elif _rss_bytes(p.pid) > mem_gb * 2 ** 30:
            status = "memory"
        elif not p.is_alive() and not parent.poll(0):
            status, msg = "error", ("error", f"worker died (exit code {p.exitcode})", "")
    if p.is_alive():
        p.kill()
    p.join()
    if status == "ok":
        _, pos, info, seconds, peak, rss0 = msg
        return {"status": "ok", "positions": pos, "info": info, "seconds": seconds,
                "peak_rss_gb": peak / 2 ** 30, "peak_above_start_gb": max(peak - rss0, 0) / 2 ** 30}
    if status == "timeout":
        return {"status": "timeout", "note": f"stopped at the {budget:g} s budget", "seconds": budget}
    if status == "memory":
        return {"status": "memory", "note": f"stopped above {mem_gb:g} GB resident",
                "seconds": time.perf_counter() - wall0}
    return {"status": "error", "note": msg[1], "trace": msg[2]}


def methods() -> list[tuple[str, object, tuple]]:
    """(label, function, extra args) of every method, ModalMorph first."""
    out = []
    if has_refiner():
        out += [(PAPER, modalmorph_positions, ("none",)), (REFINED, modalmorph_positions, (None,))]
    else:
        out += [(PAPER + " (default; no refiner on this commit)", modalmorph_positions, (None,))]
    out += [(name, peer_positions, (name,)) for name in P.PEERS]
    return out


def run_case(case: C.Case, args, reused: dict) -> list[dict]:
    """Every method on one case (peer rows found in ``reused`` are taken from there)."""
    rows = []
    for label, fn, extra in methods():
        mine = label.startswith("ModalMorph")
        if not mine and (case.name, label) in reused:
            rows.append(reused[case.name, label])
            print(f"  {case.name:24s} {label:44s} {_cell(rows[-1])} (reused)", flush=True)
            continue
        if (args.only == "modalmorph" and not mine) or (args.only == "peers" and mine):
            continue
        if not mine and args.methods is not None and label not in args.methods:
            continue
        budget = max(args.budget, args.modalmorph_budget) if mine else args.budget
        r = run_limited(fn, (case, *extra), budget, args.mem_gb, args.repeat, args.repeat_below)
        row = {"case": case.name, "nodes": [case.source.n, case.target.n], "method": label,
               "status": r["status"], "seconds": r.get("seconds"), "note": r.get("note", "")}
        if r["status"] == "ok":
            row.update(case.score(r["positions"]))
            row.update(peak_rss_gb=r["peak_rss_gb"], peak_above_start_gb=r["peak_above_start_gb"],
                       info=r["info"])
        rows.append(row)
        print(f"  {case.name:24s} {label:44s} {_cell(row)}", flush=True)
    return rows


def reusable_peer_rows(path: Path | None, cases: list[C.Case]) -> tuple[dict, str]:
    """Peer rows of an earlier run of this script, for the same cases (same node counts)."""
    if path is None:
        return {}, ""
    old = json.loads(path.read_text())
    nodes = {c.name: [c.source.n, c.target.n] for c in cases}
    out = {(r["case"], r["method"]): r for r in old["rows"]
           if not r["method"].startswith("ModalMorph") and nodes.get(r["case"]) == r.get("nodes")}
    m = old["machine"]
    return out, f"peer rows from the run of {m['date_utc']} UTC (commit {m['commit']}, load {m['load_average']})"


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------

def _cell(row: dict) -> str:
    if row["status"] != "ok":
        return f"{row['status']}: {row['note']}"
    return (f"precision {row['precision']:.3f}  matched {row['matched']:.3f}  "
            f"error {100 * row['median_error']:.2f} %  {row['seconds']:.2f} s")


def case_table(cases: list[C.Case], rows: list[dict]) -> str:
    lines = ["| case | nodes | method | precision | matched | median error (% diag) | seconds |",
             "|---|---|---|---|---|---|---|"]
    by = {c.name: c for c in cases}
    for r in rows:
        c = by[r["case"]]
        nodes = f"{c.source.n} → {c.target.n}"
        if r["status"] == "ok":
            lines.append(f"| {c.name} | {nodes} | {r['method']} | {r['precision']:.3f} | "
                         f"{r['matched']:.3f} | {100 * r['median_error']:.2f} | {r['seconds']:.2f} |")
        else:
            lines.append(f"| {c.name} | {nodes} | {r['method']} | {r['status']} | | | {r['note']} |")
    return "\n".join(lines)


def summary_table(cases: list[C.Case], rows: list[dict]) -> str:
    """Per case: ModalMorph (refined when present) against the most precise peer."""
    lines = ["| case | nodes | ModalMorph precision / matched / s | best peer | its precision / s | "
             "ModalMorph at least as precise | speed-up vs best peer |",
             "|---|---|---|---|---|---|---|"]
    for c in cases:
        mine = [r for r in rows if r["case"] == c.name and r["method"].startswith("ModalMorph")
                and r["status"] == "ok"]
        mine = [r for r in mine if r["method"] == REFINED] or mine
        peer = [r for r in rows if r["case"] == c.name and not r["method"].startswith("ModalMorph")
                and r["status"] == "ok"]
        if not mine or not peer:
            continue
        me = mine[0]
        best = max(peer, key=lambda r: (r["precision"] * r["matched"], -r["median_error"]))
        ok = me["precision"] >= best["precision"] and me["matched"] >= 0.95
        lines.append(f"| {c.name} | {c.source.n} → {c.target.n} | {me['precision']:.3f} / "
                     f"{me['matched']:.2f} / {me['seconds']:.2f} | {best['method']} | "
                     f"{best['precision']:.3f} / {best['seconds']:.2f} | {'yes' if ok else '**no**'} | "
                     f"{best['seconds'] / max(me['seconds'], 1e-9):.1f}× |")
    return "\n".join(lines)


def growth_table(rows: list[dict]) -> str:
    nodes = lambda r: f"{r['nodes'][0]:,} → {r['nodes'][1]:,}"  # noqa: E731
    lines = ["| pair | vertices | method | precision | matched | median error (% diag) | seconds | "
             "peak resident GB |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "ok":
            lines.append(f"| {r['case']} | {nodes(r)} | {r['method']} | {r['precision']:.3f} | "
                         f"{r['matched']:.3f} | {100 * r['median_error']:.2f} | {r['seconds']:.2f} | "
                         f"{r['peak_rss_gb']:.2f} |")
        else:
            lines.append(f"| {r['case']} | {nodes(r)} | {r['method']} | {r['status']} | | | "
                         f"{r['note']} | |")
    return "\n".join(lines)


def run_large(args, reused: dict) -> list[dict]:
    """The Conte69 growth series: ModalMorph at every size; at the largest also a 20-frame morph
    and the peers that scale (reused from an earlier run when given)."""
    rows = []
    for n in args.sizes:
        t0 = time.perf_counter()
        c = C.case(f"conte69-{n // 1000}k")
        print(f"  built {c.name} ({c.source.n} -> {c.target.n}) in {time.perf_counter() - t0:.1f} s",
              flush=True)
        runs = []
        if args.only != "peers":
            if has_refiner():
                runs += [(PAPER, modalmorph_positions, (c, "none")), (REFINED, modalmorph_positions, (c, None))]
            else:
                runs += [(PAPER + " (default; no refiner on this commit)", modalmorph_positions, (c, None))]
            if n == max(args.sizes):
                runs += [(runs[-1][0] + ", match + 20-frame morph", modalmorph_positions,
                          (*runs[-1][2], 20))]
        if n == max(args.sizes) and args.only != "modalmorph":
            runs += [(name, peer_positions, (c, name)) for name in P.SCALABLE]
        for label, fn, fargs in runs:
            if (c.name, label) in reused:
                rows.append(reused[c.name, label])
                print(f"  {c.name:24s} {label:44s} {_cell(rows[-1])} (reused)", flush=True)
                continue
            r = run_limited(fn, fargs, args.large_budget, args.mem_gb)
            row = {"case": c.name, "nodes": [c.source.n, c.target.n], "method": label,
                   "status": r["status"], "seconds": r.get("seconds"), "note": r.get("note", "")}
            if r["status"] == "ok":
                row.update(c.score(r["positions"]))
                row.update(peak_rss_gb=r["peak_rss_gb"], peak_above_start_gb=r["peak_above_start_gb"],
                           info=r["info"])
            rows.append(row)
            print(f"  {c.name:24s} {label:44s} {_cell(row)}", flush=True)
    return rows


def machine() -> dict:
    cpu = ""
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = {}
    for mod in ("numpy", "scipy", "vtk", "pycpd", "probreg", "open3d"):
        try:
            from importlib.metadata import version

            versions[mod] = version(mod)
        except Exception:  # not installed: the peer rows say so
            versions[mod] = None
    try:
        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = ""
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "versions": versions, "commit": commit,
            "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M"),
            "load_average": os.getloadavg(), "refiner": has_refiner()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", help="case names (default: every available case)")
    ap.add_argument("--methods", nargs="*", help="peer labels to run (ModalMorph always runs)")
    ap.add_argument("--budget", type=float, default=60.0, help="seconds per peer and case")
    ap.add_argument("--modalmorph-budget", type=float, default=300.0, help="seconds per ModalMorph run")
    ap.add_argument("--only", choices=("all", "modalmorph", "peers"), default="all")
    ap.add_argument("--reuse-peers", type=Path, help="JSON of an earlier run: take its peer rows")
    ap.add_argument("--mem-gb", type=float, default=6.0, help="resident memory cap per method, GB")
    ap.add_argument("--repeat", type=int, default=3, help="runs per method (fastest reported) ...")
    ap.add_argument("--repeat-below", type=float, default=10.0, help="... while they took under this, s")
    ap.add_argument("--large", action="store_true", help="also the 10k -> 100k growth series")
    ap.add_argument("--large-only", action="store_true", help="only the growth series")
    ap.add_argument("--sizes", type=int, nargs="*", default=[10_000, 20_000, 50_000, 100_000])
    ap.add_argument("--large-budget", type=float, default=300.0)
    ap.add_argument("--json", type=Path, default=HERE.parent / "out" / "bench_correspondence.json")
    args = ap.parse_args()

    P.preimport()
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, "
          f"commit {info['commit']}, {info['date_utc']} UTC, load {info['load_average']}", flush=True)
    rows, cases, skipped, reused_from = [], [], {}, ""
    if not args.large_only:
        cases, skipped = C.available_cases(args.cases)
        reused, reused_from = reusable_peer_rows(args.reuse_peers, cases)
        if reused_from:
            print(reused_from)
        for name, why in skipped.items():
            print(f"skipped {name}: {why}")
        for c in cases:
            rows += run_case(c, args, reused)
    large = []
    if args.large or args.large_only:
        reused_large = {}
        if args.reuse_peers is not None:
            reused_large = {(r["case"], r["method"]): r for r in json.loads(args.reuse_peers.read_text())["large"]
                            if r["method"] in P.SCALABLE}
        large = run_large(args, reused_large)

    out = []
    if rows:
        out += ["## Cases", "", "| case | dim | nodes | symmetric | what |", "|---|---|---|---|---|"]
        out += [f"| {c.name} | {c.dim}D | {c.source.n} → {c.target.n} | {'yes' if c.symmetric else ''} | "
                f"{c.notes} |" for c in cases]
        out += ["", "## Every method", ""] + ([reused_from, ""] if reused_from else []) + [
                case_table(cases, rows), "",
                "## ModalMorph against the most precise peer", "", summary_table(cases, rows)]
    if large:
        out += ["", "## Growth 10k → 100k (Conte69, Loop-subdivided)", "", growth_table(large)]
    text = "\n".join(out)
    print("\n" + text)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    clean = lambda rs: [{k: v for k, v in r.items() if k != "trace"} for r in rs]  # noqa: E731
    args.json.write_text(json.dumps({"machine": info, "command": " ".join(sys.argv),
                                     "cases": [{"name": c.name, "dim": c.dim, "source": c.source.n,
                                                "target": c.target.n, "notes": c.notes, "data": c.data,
                                                "symmetric": c.symmetric} for c in cases],
                                     "skipped": skipped, "reused_peers": reused_from, "rows": clean(rows), "large": clean(large),
                                     "markdown": text}, indent=1, default=float))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
