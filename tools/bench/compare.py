#!/usr/bin/env python3
"""Benchmark canetwin against the LIGGGHTS peer (Python 3.11, standard library only).

For every case and thread/rank count it runs ours and the peer alternately
(ours, peer, ours, peer, ...) --pairs times and prints the medians:

  box600   at 1 and 2 threads/ranks
  clump200 at 1 (LIGGGHTS-PUBLIC multisphere is serial only; the peer starts from our clump
           lattice, one fix insert/pack per site; --clump-start random for its old random start)
  box20k   at 1 and 2

Ours:  <ours> bench --case CASE --threads N --json   (one JSON line on stdout)
Peer:  liggghts -in ... (1 rank), mpirun --allow-run-as-root -np 2 liggghts -in ... (2 ranks),
       prepared in a temporary directory by liggghts_gen.py.

Examples:
  python3 tools/bench/compare.py                       # everything, 3 pairs
  python3 tools/bench/compare.py --peer-only --pairs 1 --cases box600,clump200
  python3 tools/bench/compare.py --json bench.json --steps box20k=25000,50000
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import concurrent.futures
import subprocess
import sys
import time
from pathlib import Path

sys.dont_write_bytecode = True  # keep tools/bench free of __pycache__
sys.path.insert(0, str(Path(__file__).resolve().parent))
import liggghts_gen as lg  # noqa: E402

PLAN: list[tuple[str, int]] = [
    ("box600", 1), ("box600", 2),
    ("clump200", 1),
    ("box20k", 1), ("box20k", 2),
]


def run_ours(binary: str, case: str, threads: int, timeout: float | None,
             settle: int | None = None, timed: int | None = None, prefix: list[str] | None = None) -> dict:
    """Ours, with the same settling and timed step counts as the peer when given; `prefix` is put
    before the command (e.g. `taskset -c 0`)."""
    cmd = (prefix or []) + [binary, "bench", "--case", case, "--threads", str(threads), "--json"]
    if settle is not None:
        cmd += ["--settle", str(settle)]
    if timed is not None:
        cmd += ["--steps", str(timed)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (rc={proc.returncode}):\n"
                           + proc.stdout[-2000:] + proc.stderr[-2000:])
    for line in reversed(proc.stdout.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                d = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "sphere_steps_per_s" in d:
                return d
    raise RuntimeError(f"no JSON result line from {' '.join(cmd)}:\n{proc.stdout[-2000:]}")


def busy_cores(interval: float = 1.0) -> float | None:
    """CPU cores busy with other work, sampled from /proc/stat just before a run."""
    def sample():
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        idle = v[3] + (v[4] if len(v) > 4 else 0)
        return sum(v[:8]), idle
    try:
        t0, i0 = sample()
        time.sleep(interval)
        t1, i1 = sample()
    except OSError:
        return None
    dt = t1 - t0
    return (os.cpu_count() or 1) * (1 - (i1 - i0) / dt) if dt > 0 else None


def _stat() -> tuple[float, float]:
    """(busy, total) CPU seconds over all cores since boot, from /proc/stat."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    hz = os.sysconf("SC_CLK_TCK")
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    return (sum(v[:8]) - idle) / hz, sum(v[:8]) / hz


def _children_cpu() -> float:
    """CPU seconds used by this process and its (finished) children."""
    tot = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        ru = resource.getrusage(who)
        tot += ru.ru_utime + ru.ru_stime
    return tot


def watched(fn, *args):
    """Run fn(*args); also return how many cores other processes kept busy meanwhile."""
    try:
        b0, _ = _stat()
    except OSError:
        return fn(*args), None
    c0, t0 = _children_cpu(), time.perf_counter()
    res = fn(*args)
    b1, _ = _stat()
    c1, t1 = _children_cpu(), time.perf_counter()
    return res, max(0.0, ((b1 - b0) - (c1 - c0)) / (t1 - t0))


def busy_note(before: float | None, during: float | None = None) -> str:
    parts = []
    if before is not None and before > 0.25:
        parts.append(f"{before:.2f} cores busy before the run")
    if during is not None and during > 0.25:
        parts.append(f"{during:.2f} cores used by other processes during it")
    return f" [WARNING: {'; '.join(parts)}]" if parts else ""


def median(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def fmt(x: float | None, scale: float = 1.0, nd: int = 2) -> str:
    return "-" if x is None else f"{x / scale:.{nd}f}"


def parse_steps(items: list[str]) -> dict[str, tuple[int, int]]:
    out = {}
    for it in items:
        name, _, val = it.partition("=")
        settle, _, timed = val.partition(",")
        if name not in lg.CASES or not settle or not timed:
            raise SystemExit(f"bad --steps {it!r}; expected CASE=SETTLE,TIMED")
        out[name] = (int(settle), int(timed))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ours", default="target/release/canetwin", help="canetwin binary (default: %(default)s)")
    ap.add_argument("--pairs", type=int, default=3, help="ours/peer pairs per case and count (default: 3)")
    ap.add_argument("--cases", default=",".join(dict.fromkeys(c for c, _ in PLAN)),
                    help="comma-separated cases (default: %(default)s)")
    ap.add_argument("--threads", default=None,
                    help="comma-separated thread/rank counts to keep (default: all in the plan)")
    ap.add_argument("--peer-only", action="store_true", help="run only LIGGGHTS")
    ap.add_argument("--ours-only", action="store_true", help="run only canetwin")
    ap.add_argument("--liggghts", default=None, help="LIGGGHTS binary (default: liggghts on PATH)")
    ap.add_argument("--steps", action="append", default=[], metavar="CASE=SETTLE,TIMED",
                    help="override the peer's settle/timed step counts for a case (repeatable)")
    ap.add_argument("--clump-start", choices=lg.CLUMP_START_CHOICES, default="lattice",
                    help="the peer's clump200 start: canetwin's lattice (default, the same start as ours) or "
                         "random insertion (the peer's start before 2026-12-23; ours stays on the lattice)")
    ap.add_argument("--timeout", type=float, default=None, help="per-run timeout in seconds")
    ap.add_argument("--keep", type=Path, default=None, help="copy each peer run directory here")
    ap.add_argument("--concurrent", action="store_true",
                    help="one-thread/one-rank cases: run ours and the peer at the same time, each pinned to its own "
                         "core (swapped every pair), so that both see the same machine; for noisy (shared) machines")
    ap.add_argument("--json", type=Path, default=None, help="write all runs and medians to this file")
    a = ap.parse_args(argv)

    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    for c in cases:
        if c not in lg.CASES:
            raise SystemExit(f"unknown case {c!r}; known: {', '.join(lg.CASES)}")
    keep_n = {int(t) for t in a.threads.split(",")} if a.threads else None
    steps = parse_steps(a.steps)
    plan = [(c, n) for c, n in PLAN if c in cases and (keep_n is None or n in keep_n)]
    do_ours, do_peer = not a.peer_only, not a.ours_only
    binary = (a.liggghts or lg.find_liggghts()) if do_peer else None
    if do_ours and not Path(a.ours).exists():
        raise SystemExit(f"our binary {a.ours} not found (build it, pass --ours, or use --peer-only)")

    results = []
    for case_name, n in plan:
        case = lg.case_with_steps(case_name, *steps.get(case_name, (None, None)), a.clump_start)
        ours_runs, peer_runs = [], []
        for p in range(a.pairs):
            if a.concurrent and n == 1 and do_ours and do_peer:
                cores = (0, 1) if p % 2 == 0 else (1, 0)
                with concurrent.futures.ThreadPoolExecutor(2) as ex:
                    fo = ex.submit(run_ours, a.ours, case_name, n, a.timeout, case.settle_steps,
                                   case.timed_steps, ["taskset", "-c", str(cores[0])])
                    fp = ex.submit(lg.run_peer, case, n, binary, a.keep, a.timeout, True,
                                   ["taskset", "-c", str(cores[1])])
                    ro, rp = fo.result(), fp.result()
                ro["concurrent_core"], rp["concurrent_core"] = cores
                ours_runs.append(ro)
                peer_runs.append(rp)
                print(f"[{case_name} n={n} pair {p + 1}/{a.pairs}] concurrent: ours {ro['sphere_steps_per_s'] / 1e6:.3f} M "
                      f"(core {cores[0]}), peer {rp['sphere_steps_per_s'] / 1e6:.3f} M (core {cores[1]})",
                      file=sys.stderr, flush=True)
                continue
            if do_ours:
                busy = busy_cores()
                r, other = watched(run_ours, a.ours, case_name, n, a.timeout,
                                   case.settle_steps, case.timed_steps)
                note = busy_note(busy, other)
                r["busy_cores_before"], r["other_cores_during"] = busy, other
                ours_runs.append(r)
                rt = r.get("core_round_trip_ns")
                # The two cores' cache-line round trip (ours measures it with more than one thread):
                # ~0.1 µs where the host keeps the vCPUs close, 0.4-0.6 µs where it places them far apart.
                rt_note = f" (core round trip {rt:.0f} ns)" if isinstance(rt, (int, float)) else ""
                print(f"[{case_name} n={n} pair {p + 1}/{a.pairs}] ours {r['sphere_steps_per_s'] / 1e6:.3f} M{rt_note}{note}",
                      file=sys.stderr, flush=True)
            if do_peer:
                busy = busy_cores()
                r, other = watched(lg.run_peer, case, n, binary, a.keep, a.timeout)
                note = busy_note(busy, other)
                r["busy_cores_before"], r["other_cores_during"] = busy, other
                peer_runs.append(r)
                print(f"[{case_name} n={n} pair {p + 1}/{a.pairs}] peer {r['sphere_steps_per_s'] / 1e6:.3f} M "
                      f"(loop {r['loop_s']:.2f} s, {r['steps']} steps, contacts/sphere "
                      f"{r.get('contacts_per_sphere', float('nan')):.2f}){note}", file=sys.stderr, flush=True)
        pair_ratios = [o["sphere_steps_per_s"] / q["sphere_steps_per_s"] for o, q in zip(ours_runs, peer_runs)]
        om = median([r["sphere_steps_per_s"] for r in ours_runs])
        pm = median([r["sphere_steps_per_s"] for r in peer_runs])
        results.append({
            "case": case_name, "threads": n,
            "ours_median": om, "peer_median": pm,
            "ratio": (om / pm) if (om and pm) else None,
            # The ratio within each pair (run back to back, or at once with --concurrent), then its
            # median: steadier than the ratio of medians when the machine's speed drifts.
            "pair_ratios": pair_ratios, "pair_ratio_median": median(pair_ratios),
            "concurrent": bool(a.concurrent and n == 1),
            "ours_contacts_per_sphere": median([r["contacts_per_sphere"] for r in ours_runs
                                                if r.get("contacts_per_sphere") is not None]),
            "peer_contacts_per_sphere": median([r["contacts_per_sphere"] for r in peer_runs
                                                if r.get("contacts_per_sphere") is not None]),
            "peer_settle_steps": case.settle_steps, "peer_timed_steps": case.timed_steps,
            "ours_runs": ours_runs, "peer_runs": peer_runs,
        })

    hdr = (f"{'case':<10} {'n':>2} {'ours M/s':>9} {'peer M/s':>9} {'ours/peer':>9} {'pairwise':>9} "
           f"{'ours c/s':>8} {'peer c/s':>8}")
    print(hdr)
    print("-" * len(hdr))
    for r in results:
        print(f"{r['case']:<10} {r['threads']:>2} {fmt(r['ours_median'], 1e6):>9} {fmt(r['peer_median'], 1e6):>9} "
              f"{fmt(r['ratio']):>9} {fmt(r['pair_ratio_median']):>9} {fmt(r['ours_contacts_per_sphere']):>8} {fmt(r['peer_contacts_per_sphere']):>8}")
    print("(M/s = median million sphere-steps per second; n = threads (ours) / MPI ranks (peer); "
          "pairwise = median of the ratio within each pair; c/s = contacts per sphere incl. walls after settling)")
    if a.json:
        a.json.write_text(json.dumps({
            "generated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "pairs": a.pairs, "ours": None if a.peer_only else a.ours,
            "peer": "LIGGGHTS-PUBLIC 3.8.0 (Debian liggghts)" if do_peer else None,
            "results": results,
        }, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
