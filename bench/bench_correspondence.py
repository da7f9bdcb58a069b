"""Correspondence against ground truth on real anatomy: ModalMorph and the registration peers.

    sh bench/setup.sh                                     # once: bench/.venv with the peers
    bench/.venv/bin/python bench/bench_correspondence.py [--cases NAME ...] [--jobs 3]
        [--budget 40] [--large] [--json out/bench_correspondence.json]

For every case of bench/cases.py (real shapes, truth carried through independent resampling, a
smooth warp and a similarity) and every method, one run: precision (share of matched source
vertices whose matched target point lies within 1.5 median target spacings of the truth), matched
share, median error over the target's bounding-box diagonal, and the CPU seconds of the call
(after import; every method single-threaded, each in its own forked process under a CPU budget
and a memory cap, so one slow peer cannot hang the bench; wall seconds go to the JSON).
ModalMorph runs on the shapes as given (paper-only and refined with its default element, and
refined with the bar truss, ``element='axial'``); the peers after centring and scaling both sides,
and their registered source points are projected onto the target surface (ModalMorph's paper-only
matches are target vertices; its refined matches are points of the target surface).  ``--large``
adds the Conte69 series 10k -> 100k vertices for ModalMorph (CPU and wall time, peak memory,
median error; the 100k pair also with a 20-frame morph) and the peers that scale to it.
``--reuse-peers A.json B.json`` takes the peer rows of earlier runs (marked †) and runs the rest.
Prints markdown tables; writes JSON.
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

# Every method single-threaded, so its CPU time is its cost on an otherwise idle core (the machine
# is shared; spinning BLAS/OpenMP threads would count as work).  Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import cases as C  # noqa: E402
import peers as P  # noqa: E402

import modalmorph as mm  # noqa: E402
from modalmorph.geometry import frame_of  # noqa: E402

PAPER, REFINED = "ModalMorph paper-only", "ModalMorph refined"
#: The refined matcher with the bar truss (element='axial'), the other element.
REFINED_BARS = "ModalMorph refined, bars"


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

def modalmorph_positions(case: C.Case, refine: str | None, morph_frames: int = 0,
                         element: str | None = None) -> tuple[np.ndarray, dict]:
    """ModalMorph's matched target point per source vertex (NaN where unmatched).

    ``refine=None`` calls the matcher with its defaults; otherwise ``refine=...`` is passed;
    ``element`` likewise (None: the engine's default element).
    ``morph_frames`` > 0 runs :func:`modalmorph.morph` for that many frames (engine option
    ``frames``; on older commits ``steps``, all of them) and reads the match from it.
    """
    kw = {} if refine is None else {"refine": refine}
    if element is not None:
        kw["element"] = element
    info: dict = {}
    if morph_frames:
        if "frames" in mm.Options.__dataclass_fields__:
            kw["frames"] = morph_frames
        else:
            kw.update(steps=morph_frames - 1, tol=0.0)
        r = mm.morph(case.source, case.target, **kw)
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


def peer_positions(case: C.Case, name: str, budget: float | None = None) -> tuple[np.ndarray, dict]:
    """A peer's registered source, after centring and scaling both sides, on the target surface.

    With ``budget`` (CPU s) the peer stops after the iteration that spends it, and that state is
    scored (``info['stopped']``)."""
    f1, f2 = frame_of(case.source.points), frame_of(case.target.points)
    Y, X = f1.apply(case.source.points), f2.apply(case.target.points)
    tris = C._triangles(case.target) if case.dim == 3 else None
    info: dict = {}
    try:
        moved = P.PEERS[name](Y, X, target_triangles=tris, budget=budget)
    except P.BudgetReached as stop:
        moved, info = stop.state, {"stopped": f"at the {budget:g} CPU-s budget, state then scored"}
    if not np.all(np.isfinite(moved)):
        return np.full_like(case.truth, np.nan), {"note": "non-finite output"}
    return case.project(f2.undo(moved)), info


def _cpu_seconds(pid: int | str = "self") -> float:
    """User + system CPU seconds of a process, all its threads (from /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _child(conn, fn, args, repeat: int, repeat_below: float) -> None:
    import warnings

    warnings.simplefilter("ignore")  # the peers' numerical warnings; their results are scored
    try:
        rss0 = _rss_bytes()
        walls, cpus = [], []
        while True:
            t0, c0 = time.perf_counter(), time.process_time()
            pos, info = fn(*args)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            if len(cpus) >= repeat or sum(cpus) > repeat_below or info.get("stopped"):
                break
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
        conn.send(("ok", pos, info, min(cpus), min(walls), peak, rss0))
    except BaseException as e:  # report every failure, the parent scores it
        conn.send(("error", f"{type(e).__name__}: {e}".splitlines()[0][:200], traceback.format_exc()))
    finally:
        conn.close()


def run_limited(fn, args, budget: float, mem_gb: float, repeat: int = 1, repeat_below: float = 0.0) -> dict:
    """Run ``fn(*args)`` in a forked process; stop it past ``budget`` CPU seconds (or 6 x that in
    wall time) or ``mem_gb`` GB resident.

    The machine is shared and oversubscribed, so cost is measured as the CPU time of the call
    (every thread of the process; on 2 cores the wall time is at least half of it when idle).
    The call is repeated (up to ``repeat`` times, while the runs so far took under
    ``repeat_below`` CPU s in all) and the fastest run is reported.
    """
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_child, args=(child, fn, args, repeat, repeat_below), daemon=True)
    wall0 = time.perf_counter()
    p.start()
    child.close()
    cpu0 = _cpu_seconds(p.pid)
    hard = repeat_below + 1.5 * budget + 5.0  # a peer stops itself at ``budget`` after its iteration
    status, msg = None, None
    while status is None:
        if parent.poll(0.25):
            try:
                msg = parent.recv()
                status = msg[0]
            except EOFError:
                status = "error"
                msg = ("error", f"worker died (exit code {p.exitcode})", "")
        elif _cpu_seconds(p.pid) - cpu0 > hard or time.perf_counter() - wall0 > 10 * hard:
            status = "timeout"
        elif _rss_bytes(p.pid) > mem_gb * 2 ** 30:
            status = "memory"
        elif not p.is_alive() and not parent.poll(0):
            status, msg = "error", ("error", f"worker died (exit code {p.exitcode})", "")
    if p.is_alive():
        p.kill()
    p.join()
    if status == "ok":
        _, pos, info, cpu, wall, peak, rss0 = msg
        return {"status": "ok", "positions": pos, "info": info, "seconds": cpu, "wall_seconds": wall,
                "peak_rss_gb": peak / 2 ** 30, "peak_above_start_gb": max(peak - rss0, 0) / 2 ** 30}
    if status == "timeout":
        return {"status": "timeout", "note": f"killed past {hard:g} CPU s", "seconds": hard}
    if status == "memory":
        return {"status": "memory", "note": f"stopped above {mem_gb:g} GB resident",
                "seconds": time.perf_counter() - wall0}
    return {"status": "error", "note": msg[1], "trace": msg[2]}


def methods() -> list[tuple[str, object, tuple]]:
    """(label, function, extra args) of every method, ModalMorph first."""
    out = []
    if has_refiner():
        out += [(PAPER, modalmorph_positions, ("none",)), (REFINED, modalmorph_positions, (None,)),
                (REFINED_BARS, modalmorph_positions, (None, 0, "axial"))]
    else:
        out += [(PAPER + " (default; no refiner on this commit)", modalmorph_positions, (None,))]
    out += [(name, peer_positions, (name,)) for name in P.PEERS]
    return out


def plan_case(case: C.Case, args, reused: dict) -> list[dict]:
    """The runs of every method on one case (peer rows found in ``reused`` are taken from there)."""
    plan = []
    for label, fn, extra in methods():
        mine = label.startswith("ModalMorph")
        named = args.methods is not None and label in args.methods
        if (mine or not named) and (case.name, label) in reused:
            plan.append({"row": dict(reused[case.name, label], reused=True)})
            continue
        if args.only == "none" or (args.only == "peers" and mine):
            continue
        if not mine and not named and (args.only == "modalmorph" or args.methods is not None):
            continue
        budget = max(args.budget, args.modalmorph_budget) if mine else args.budget
        fargs = (case, *extra) if mine else (case, *extra, budget)
        plan.append({"case": case, "label": label, "fn": fn, "args": fargs, "budget": budget})
    return plan


def execute(plan: list[dict], args, repeat: int | None = None) -> list[dict]:
    """Run the planned calls, ``args.jobs`` at a time, and score them; rows in plan order."""
    from concurrent.futures import ThreadPoolExecutor

    def one(job: dict) -> dict:
        if "row" in job:
            return job["row"]
        c = job["case"]
        r = run_limited(job["fn"], job["args"], job["budget"], args.mem_gb,
                        args.repeat if repeat is None else repeat, args.repeat_below)
        row = {"case": c.name, "nodes": [c.source.n, c.target.n], "method": job["label"],
               "status": r["status"], "seconds": r.get("seconds"), "note": r.get("note", "")}
        if r["status"] == "ok":
            row.update(c.score(r["positions"]))
            row.update(wall_seconds=r["wall_seconds"], peak_rss_gb=r["peak_rss_gb"],
                       peak_above_start_gb=r["peak_above_start_gb"], info=r["info"])
        print(f"  {c.name:24s} {job['label']:44s} {_cell(row)}", flush=True)
        return row

    done: list[dict] = []

    def checkpoint(job: dict) -> dict:
        row = one(job)
        done.append(row)  # list.append is atomic under the GIL
        partial = args.json.with_suffix(".partial.json")
        partial.parent.mkdir(parents=True, exist_ok=True)
        partial.write_text(json.dumps({"rows": [{k: v for k, v in r.items() if k != "trace"} for r in done]},
                                      default=float))
        return row

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        return list(pool.map(checkpoint, plan))


def reusable_peer_rows(paths: list[Path] | None, cases: list[C.Case], key: str = "rows",
                       modalmorph: bool = False) -> tuple[dict, str]:
    """Peer rows (with ``modalmorph``: every row) of earlier runs of this script (JSON files), for
    the same cases (same node counts)."""
    if not paths:
        return {}, ""
    out, whence = {}, []
    nodes = {c.name: [c.source.n, c.target.n] for c in cases}
    for path in paths:
        old = json.loads(path.read_text())
        found = old.get(key, []) if "machine" in old else old.get("rows", [])  # partial: rows only
        rows = {(r["case"], r["method"]): r for r in found
                if (modalmorph or not r["method"].startswith("ModalMorph"))
                and (key != "rows" or nodes.get(r["case"]) == r.get("nodes"))}
        if rows:
            out.update(rows)
            m = old.get("machine")
            if m is None:  # a partial file: rows only
                whence.append(f"{path.name} (partial)")
            else:
                load = ", ".join(f"{x:.1f}" for x in m["load_average"])
                whence.append(f"{m['date_utc']} UTC (commit {m['commit']}, load average {load})")
    return out, ("† peer rows taken from the run(s) of " + "; ".join(whence)) if whence else ""


def _cell(row: dict) -> str:
    if row["status"] != "ok":
        return f"{row['status']}: {row['note']}"
    return (f"precision {row['precision']:.3f}  matched {row['matched']:.3f}  "
            f"error {100 * row['median_error']:.2f} %  {row['seconds']:.2f} CPU s")


def case_table(cases: list[C.Case], rows: list[dict]) -> str:
    lines = ["| case | nodes | method | precision | matched | median error (% diag) | CPU s | wall s |",
             "|---|---|---|---|---|---|---|---|"]
    by = {c.name: c for c in cases}
    for r in rows:
        c = by[r["case"]]
        nodes = f"{c.source.n} → {c.target.n}"
        method = (r["method"] + (" ‡" if r.get("info", {}).get("stopped") else "")
                  + (" †" if r.get("reused") else ""))
        if r["status"] == "ok":
            lines.append(f"| {c.name} | {nodes} | {method} | {r['precision']:.3f} | "
                         f"{r['matched']:.3f} | {100 * r['median_error']:.2f} | {r['seconds']:.2f} | "
                         f"{r.get('wall_seconds', float('nan')):.2f} |")
        else:
            lines.append(f"| {c.name} | {nodes} | {method} | {r['status']} | | | {r['note']} | |")
    return "\n".join(lines)


def _as_precise(row: dict, best: dict) -> bool:
    """Issue 9's bar for a ModalMorph row against the best peer's: at least its precision, with
    at least 95 % of the vertices matched."""
    return row["precision"] >= best["precision"] and row["matched"] >= 0.95


def summary_table(cases: list[C.Case], rows: list[dict]) -> str:
    """Per case: ModalMorph (refined when present) against the most precise peer, and the
    refined matcher with bars when it ran."""
    lines = ["| case | nodes | ModalMorph precision / matched / CPU s | best peer | its precision / CPU s | "
             "ModalMorph at least as precise | speed-up vs best peer (CPU) | with bars: precision / "
             "CPU s, at least as precise |",
             "|---|---|---|---|---|---|---|---|"]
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
        ok = _as_precise(me, best)
        bars = [r for r in rows if r["case"] == c.name and r["method"] == REFINED_BARS
                and r["status"] == "ok"]
        bars_cell = "" if not bars else (f"{bars[0]['precision']:.3f} / {bars[0]['seconds']:.2f}, "
                                         f"{'yes' if _as_precise(bars[0], best) else '**no**'}")
        lines.append(f"| {c.name} | {c.source.n} → {c.target.n} | {me['precision']:.3f} / "
                     f"{me['matched']:.2f} / {me['seconds']:.2f} | {best['method']} | "
                     f"{best['precision']:.3f} / {best['seconds']:.2f} | {'yes' if ok else '**no**'} | "
                     f"{best['seconds'] / max(me['seconds'], 1e-9):.1f}× | {bars_cell} |")
    return "\n".join(lines)


def growth_table(rows: list[dict]) -> str:
    nodes = lambda r: f"{r['nodes'][0]:,} → {r['nodes'][1]:,}"  # noqa: E731
    lines = ["| pair | vertices | method | precision | matched | median error (% diag) | CPU s | wall s | "
             "peak resident GB |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "ok":
            lines.append(f"| {r['case']} | {nodes(r)} | {r['method']} | {r['precision']:.3f} | "
                         f"{r['matched']:.3f} | {100 * r['median_error']:.2f} | {r['seconds']:.2f} | "
                         f"{r['wall_seconds']:.2f} | {r['peak_rss_gb']:.2f} |")
        else:
            lines.append(f"| {r['case']} | {nodes(r)} | {r['method']} | {r['status']} | | | "
                         f"{r['note']} | | |")
    return "\n".join(lines)


def run_large(args, reused: dict) -> list[dict]:
    """The Conte69 growth series: ModalMorph at every size; at the largest also a 20-frame morph
    and the peers that scale (reused from an earlier run when given)."""
    plan = []
    for n in args.sizes:
        t0 = time.perf_counter()
        c = C.case(f"conte69-{n // 1000}k")
        print(f"  built {c.name} ({c.source.n} -> {c.target.n}) in {time.perf_counter() - t0:.1f} s",
              flush=True)
        runs = []
        if args.only not in ("peers",):
            if has_refiner():
                runs += [(PAPER, modalmorph_positions, (c, "none")), (REFINED, modalmorph_positions, (c, None))]
            else:
                runs += [(PAPER + " (default; no refiner on this commit)", modalmorph_positions, (c, None))]
            if n == max(args.sizes):
                runs += [(runs[-1][0] + ", match + 20-frame morph", modalmorph_positions,
                          (*runs[-1][2], 20))]
        if n == max(args.sizes):
            runs += [(name, peer_positions, (c, name, args.large_budget)) for name in P.SCALABLE]
        for label, fn, fargs in runs:
            if (c.name, label) in reused:
                plan.append({"row": dict(reused[c.name, label], reused=True)})
            elif args.only != "none":
                plan.append({"case": c, "label": label, "fn": fn, "args": fargs, "budget": args.large_budget})
    return execute(plan, args, repeat=1)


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
    ap.add_argument("--budget", type=float, default=60.0, help="CPU seconds per peer and case")
    ap.add_argument("--modalmorph-budget", type=float, default=300.0, help="CPU seconds per ModalMorph run")
    ap.add_argument("--jobs", type=int, default=1, help="methods run at once (each in its own process)")
    ap.add_argument("--only", choices=("all", "modalmorph", "peers", "none"), default="all",
                    help="what to run ('none': only put together the rows of --reuse/--reuse-peers)")
    ap.add_argument("--reuse-peers", type=Path, nargs="*", help="JSON of earlier runs: take their peer rows")
    ap.add_argument("--reuse", type=Path, nargs="*", help="JSON of earlier runs: take all their rows")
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
    rows, cases, skipped, reused_from, reused = [], [], {}, "", {}
    if not args.large_only:
        cases, skipped = C.available_cases(args.cases)
        reused, reused_from = reusable_peer_rows(args.reuse_peers, cases)
        if args.reuse:
            mine, mine_from = reusable_peer_rows(args.reuse, cases, modalmorph=True)
            reused.update(mine)
            reused_from = "; ".join(x for x in (reused_from, mine_from.replace("† peer rows", "† rows")) if x)
        if reused_from:
            print(reused_from)
        for name, why in skipped.items():
            print(f"skipped {name}: {why}")
        rows = execute([job for c in cases for job in plan_case(c, args, reused)], args)
    large = []
    if args.large or args.large_only:
        reused_large, _ = reusable_peer_rows(args.reuse_peers, [], key="large")
        reused_large.update(reusable_peer_rows(args.reuse, [], key="large", modalmorph=True)[0])
        large = run_large(args, reused_large)

    out = []
    anchor = [(r["seconds"], reused[r["case"], r["method"]]["seconds"]) for r in rows
              if args.methods and r["method"] in args.methods and not r.get("reused")
              and r["status"] == "ok" and (r["case"], r["method"]) in reused
              and reused[r["case"], r["method"]]["status"] == "ok"] if rows else []
    if anchor:
        ratio = float(np.median([a / max(b, 1e-9) for a, b in anchor]))
        reused_from += (f"; the timing anchor ({', '.join(args.methods)}), rerun in this run, took "
                        f"{ratio:.2f}× its time there (median over {len(anchor)} cases)")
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
