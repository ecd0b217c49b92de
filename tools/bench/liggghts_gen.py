#!/usr/bin/env python3
"""LIGGGHTS peer for the canetwin benchmark: case definitions, initial-state
generator, runner and log/dump analysis.  Python 3.11, standard library only.

Sub-commands:
  write CASE DIR    write the data file (box cases) and input script into DIR
  run CASE          run LIGGGHTS once in a temporary directory and print one JSON line
                    shaped like `canetwin bench --json` output (plus peer-only fields)

The input scripts live next to this file in liggghts/ (in.box, in.clump).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
INPUT_DIR = HERE / "liggghts"

# ---------------------------------------------------------------------------
# Case definitions (the benchmark spec)
# ---------------------------------------------------------------------------

LATTICE_SPACING = 0.032  # m
LATTICE_JITTER = 0.0009  # m, uniform in [-j, +j] on each coordinate
D_MIN, D_MAX = 0.025, 0.030  # m, single-sphere diameters uniform in [D_MIN, D_MAX]
DENSITY = 1000.0  # kg/m3


@dataclass(frozen=True)
class Case:
    name: str
    kind: str  # "box" (single spheres from a data file) or "clump" (multisphere)
    lx: float
    ly: float
    lz: float
    n_spheres: int  # spheres in the simulation (clumps: 3 per clump)
    n_clumps: int = 0
    settle_steps: int = 25_000
    timed_steps: int = 50_000
    ranks: tuple[int, ...] = (1, 2)
    seed: int = 20240611
    clump_start: str = "lattice"  # clumps: "lattice" (canetwin's start) or "random" (insert/pack at random)

    @property
    def input_name(self) -> str:
        return "in.box" if self.kind == "box" else "in.clump"


CASES: dict[str, Case] = {
    "box600": Case("box600", "box", 0.4, 0.3, 0.3, 600),
    # Enlarged box keeping the bed height of box600.  Full 25k+50k steps take
    # ~4.5 min per run at one rank, so the timed phase is reduced to 10k steps by
    # default (settling stays 25k: a shorter settle leaves the bed still moving).
    "box20k": Case("box20k", "box", 2.309, 1.732, 0.3, 20_000,
                   settle_steps=25_000, timed_steps=10_000),
    # Multisphere is serial only in LIGGGHTS-PUBLIC.
    "clump200": Case("clump200", "clump", 0.4, 0.3, 0.3, 600, n_clumps=200, ranks=(1,)),
}


def lattice_positions(case: Case, rng: random.Random) -> list[tuple[float, float, float]]:
    """First N sites of the cubic lattice, i fastest, then j, then k, jittered."""
    a = LATTICE_SPACING
    nx = math.floor(case.lx / a)
    ny = math.floor(case.ly / a)
    nz = math.floor(case.lz / a)
    if case.n_spheres > nx * ny * nz:
        raise ValueError(f"{case.name}: {case.n_spheres} spheres do not fit the lattice")
    out = []
    for s in range(case.n_spheres):
        i = s % nx
        j = (s // nx) % ny
        k = s // (nx * ny)
        x = a / 2 + a * i + rng.uniform(-LATTICE_JITTER, LATTICE_JITTER)
        y = a / 2 + a * j + rng.uniform(-LATTICE_JITTER, LATTICE_JITTER)
        z = a / 2 + a * k + rng.uniform(-LATTICE_JITTER, LATTICE_JITTER)
        out.append((x, y, z))
    return out


# canetwin's clump200 start (crates/dem/src/bench.rs): clumps along x on a 7 x 8 x 4 lattice, the first
# site at (27.5, 26, 26) mm, spacing (55, 32, 32) mm, every centre at least one bounding radius (25 mm)
# from the walls, which is where LIGGGHTS's fix insert/pack places a multisphere body.
CLUMP_LATTICE_FIRST = (0.0275, 0.026, 0.026)  # m
CLUMP_LATTICE_SPACING = (0.055, 0.032, 0.032)  # m
CLUMP_LATTICE_N = (7, 8)  # sites along x and y per layer
CLUMP_START_CHOICES = ("lattice", "random")


def primes_from(start: int, n: int) -> list[int]:
    """The first n primes >= start (LIGGGHTS wants prime seeds above 10000)."""
    out: list[int] = []
    k = start
    while len(out) < n:
        if k > 1 and all(k % p for p in range(2, math.isqrt(k) + 1)):
            out.append(k)
        k += 1
    return out


def clump_lattice_sites(case: Case) -> list[tuple[float, float, float]]:
    """Sites of canetwin's clump lattice, i fastest, then j, then k (no jitter: the peer draws each
    centre in a cube of +-LATTICE_JITTER around its site)."""
    (x0, y0, z0), (ax, ay, az), (nx, ny) = CLUMP_LATTICE_FIRST, CLUMP_LATTICE_SPACING, CLUMP_LATTICE_N
    out = []
    for s in range(case.n_clumps):
        i, j, k = s % nx, (s // nx) % ny, s // (nx * ny)
        out.append((x0 + ax * i, y0 + ay * j, z0 + az * k))
    margin = 0.025 + LATTICE_JITTER
    for (x, y, z) in out:
        if min(x, y, z) < margin or x > case.lx - margin or y > case.ly - margin or z > case.lz - margin:
            raise ValueError(f"{case.name}: clump site {(x, y, z)} closer than {margin} m to a wall")
    return out


def write_clump_insert(case: Case, workdir: Path) -> None:
    """clump_insert.in and clump_uninsert.in, included by in.clump: the insertion of the clumps, from
    canetwin's lattice (one fix insert/pack per site, the clump along x) or at random."""
    if case.clump_start == "lattice":
        j = LATTICE_JITTER
        ins, unins = [], []
        seeds = primes_from(10007, case.n_clumps)
        for s, ((x, y, z), seed) in enumerate(zip(clump_lattice_sites(case), seeds)):
            ins.append(f"region s{s} block {x - j:.6f} {x + j:.6f} {y - j:.6f} {y + j:.6f} "
                       f"{z - j:.6f} {z + j:.6f} units box")
            ins.append(f"fix ins{s} all insert/pack seed {seed} distributiontemplate pdd1 maxattempt 500 "
                       f"insert_every once overlapcheck yes orientation constant 1.0 0.0 0.0 0.0 "
                       f"vel constant 0. 0. 0. region s{s} particles_in_region 1 ntry_mc 10000")
            unins.append(f"unfix ins{s}")
    elif case.clump_start == "random":
        # Clump centres at least one bounding radius (25 mm) + 1 mm from every wall.
        m = 0.026
        ins = [f"region ins block {m} {case.lx - m!r} {m} {case.ly - m!r} {m} {case.lz - m!r} units box",
               "fix ins all insert/pack seed 49979687 distributiontemplate pdd1 maxattempt 500 "
               "insert_every once overlapcheck yes orientation random vel constant 0. 0. 0. "
               f"region ins particles_in_region {case.n_clumps} ntry_mc 100000"]
        unins = ["unfix ins"]
    else:
        raise ValueError(f"clump start {case.clump_start!r}: expected one of {CLUMP_START_CHOICES}")
    (workdir / "clump_insert.in").write_text("\n".join(ins) + "\n")
    (workdir / "clump_uninsert.in").write_text("\n".join(unins) + "\n")


def write_box_data(case: Case, path: Path) -> None:
    """LIGGGHTS data file, atom_style sphere: id type diameter density x y z."""
    rng = random.Random(case.seed)
    pos = lattice_positions(case, rng)
    diams = [rng.uniform(D_MIN, D_MAX) for _ in pos]
    lines = [
        f"canetwin benchmark case {case.name}: {case.n_spheres} spheres on a "
        f"{LATTICE_SPACING} m lattice, jitter {LATTICE_JITTER} m, seed {case.seed}",
        "",
        f"{case.n_spheres} atoms",
        "1 atom types",
        "",
        f"0.0 {case.lx!r} xlo xhi",
        f"0.0 {case.ly!r} ylo yhi",
        f"0.0 {case.lz!r} zlo zhi",
        "",
        "Atoms",
        "",
    ]
    for n, ((x, y, z), d) in enumerate(zip(pos, diams), start=1):
        lines.append(f"{n} 1 {d:.10g} {DENSITY:g} {x:.10g} {y:.10g} {z:.10g}")
    lines.append("")
    lines.append("Velocities")
    lines.append("")
    for n in range(1, case.n_spheres + 1):
        lines.append(f"{n} 0 0 0 0 0 0")
    lines.append("")
    path.write_text("\n".join(lines))


def prepare(case: Case, workdir: Path) -> list[str]:
    """Write everything LIGGGHTS needs into workdir; return the liggghts arguments."""
    workdir.mkdir(parents=True, exist_ok=True)
    shutil.copy(INPUT_DIR / case.input_name, workdir / case.input_name)
    args = ["-in", case.input_name, "-echo", "none",
            "-var", "lx", repr(case.lx), "-var", "ly", repr(case.ly), "-var", "lz", repr(case.lz),
            "-var", "settle", str(case.settle_steps), "-var", "timed", str(case.timed_steps)]
    if case.kind == "box":
        write_box_data(case, workdir / f"{case.name}.data")
        args += ["-var", "datafile", f"{case.name}.data"]
    else:
        write_clump_insert(case, workdir)
    return args


# ---------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------

LOOP_RE = re.compile(
    r"Loop time of\s+([0-9.eE+-]+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms")


def find_liggghts() -> str:
    for name in ("liggghts", "lmp_liggghts", "lmp_auto", "lmp"):
        p = shutil.which(name)
        if p:
            return p
    raise FileNotFoundError("LIGGGHTS binary not found (apt-get install -y liggghts)")


def peer_command(binary: str, ranks: int, oversubscribe: bool = False) -> list[str]:
    if ranks == 1:
        return [binary]
    cmd = ["mpirun", "--allow-run-as-root"]
    if oversubscribe:
        cmd.append("--oversubscribe")
    return cmd + ["-np", str(ranks), binary]


def parse_log(text: str) -> dict:
    """Loop time of the timed phase (the run after the CANETWIN_TIMED_PHASE_BEGIN mark)."""
    mark = text.rfind("CANETWIN_TIMED_PHASE_BEGIN")
    if mark < 0:
        raise RuntimeError("timed phase marker not found in LIGGGHTS output")
    m = LOOP_RE.search(text, mark)
    if not m:
        raise RuntimeError("no 'Loop time' line after the timed phase marker")
    loop, procs, steps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    out = {"loop_s": loop, "procs": procs, "steps": steps, "atoms": atoms}
    # settle-phase diagnostics: last thermo row of the settle run (step atoms ke cnavg zmax)
    settle_part = text[:mark]
    rows = re.findall(r"^\s*(\d+)\s+(\d+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s+([0-9.eE+-]+)\s*$",
                      settle_part, re.M)
    if rows:
        out["settle_contact_atom_avg"] = float(rows[-1][3])
    return out


def read_dump(path: Path) -> list[dict]:
    lines = path.read_text().splitlines()
    i = 0
    atoms: list[dict] = []
    while i < len(lines):
        if lines[i].startswith("ITEM: ATOMS"):
            cols = lines[i].split()[2:]
            for ln in lines[i + 1:]:
                if ln.startswith("ITEM:"):
                    break
                vals = ln.split()
                atoms.append({c: float(v) for c, v in zip(cols, vals)})
            break
        i += 1
    atoms.sort(key=lambda a: a["id"])
    return atoms


def analyse(case: Case, atoms: list[dict]) -> dict:
    """Contacts and bed height from a dump.

    contacts_per_sphere       = (2 * sphere-sphere contacts + wall contacts) / N
    pp_contacts_per_sphere    = 2 * sphere-sphere contacts / N
    wall_contacts_per_sphere  = wall contacts / N
    A contact is a geometric overlap (centre distance < r_i + r_j; wall: distance < r).
    For clumps the pairs inside one body are excluded (bodies are the consecutive id
    triples written by fix insert/pack; this is checked).
    """
    n = len(atoms)
    if n == 0:
        return {}
    body = None
    bodies_ok = None
    if case.kind == "clump":
        bodies_ok = n % 3 == 0
        if bodies_ok:
            for b in range(n // 3):
                a0, a1, a2 = atoms[3 * b:3 * b + 3]
                if not (abs(_dist(a0, a1) - 0.0125) < 2e-4 and abs(_dist(a1, a2) - 0.0125) < 2e-4
                        and abs(_dist(a0, a2) - 0.025) < 2e-4):
                    bodies_ok = False
                    break
        body = [k // 3 for k in range(n)] if bodies_ok else None
    cell = 2 * max(a["radius"] for a in atoms)
    grid: dict[tuple[int, int, int], list[int]] = {}
    for k, a in enumerate(atoms):
        key = (int(a["x"] // cell), int(a["y"] // cell), int(a["z"] // cell))
        grid.setdefault(key, []).append(k)
    pairs = 0
    intra_overlaps = 0
    for (cx, cy, cz), members in grid.items():
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    other = grid.get((cx + dx, cy + dy, cz + dz))
                    if not other:
                        continue
                    for i in members:
                        ai = atoms[i]
                        for j in other:
                            if j <= i:
                                continue
                            aj = atoms[j]
                            if _dist(ai, aj) < ai["radius"] + aj["radius"]:
                                if body is not None and body[i] == body[j]:
                                    intra_overlaps += 1
                                else:
                                    pairs += 1
    walls = 0
    for a in atoms:
        r = a["radius"]
        walls += (a["x"] < r) + (a["x"] > case.lx - r) + (a["y"] < r) + (a["y"] > case.ly - r) \
            + (a["z"] < r) + (a["z"] > case.lz - r)
    tops = sorted(a["z"] + a["radius"] for a in atoms)
    speeds = [math.sqrt(a.get("vx", 0) ** 2 + a.get("vy", 0) ** 2 + a.get("vz", 0) ** 2) for a in atoms]
    out = {
        "contacts_per_sphere": (2 * pairs + walls) / n,
        "pp_contacts_per_sphere": 2 * pairs / n,
        "wall_contacts_per_sphere": walls / n,
        "bed_top_max_m": tops[-1],
        "bed_top_p95_m": tops[int(0.95 * (n - 1))],
        "mean_z_m": sum(a["z"] for a in atoms) / n,
        # height of a uniform bed with the same centroid height
        "bed_height_2meanz_m": 2 * sum(a["z"] for a in atoms) / n,
        "max_speed_m_s": max(speeds),
    }
    if case.kind == "clump":
        out["clump_bodies_verified"] = bool(bodies_ok)
    return out


def _dist(a: dict, b: dict) -> float:
    return math.sqrt((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2 + (a["z"] - b["z"]) ** 2)


def run_peer(case: Case, ranks: int, binary: str | None = None, keep: Path | None = None,
             timeout: float | None = None, analyse_dumps: bool = True,
             prefix: list[str] | None = None) -> dict:
    """Run LIGGGHTS once; return a dict shaped like canetwin's bench JSON plus extras. `prefix` is put
    before the command (e.g. `taskset -c 1` to pin it to a core)."""
    binary = binary or find_liggghts()
    if case.kind == "clump" and ranks != 1:
        raise ValueError("LIGGGHTS-PUBLIC multisphere is serial only")
    tmp = Path(tempfile.mkdtemp(prefix=f"liggghts_{case.name}_{ranks}_"))
    try:
        args = prepare(case, tmp)
        oversub = False
        while True:
            cmd = (prefix or []) + peer_command(binary, ranks, oversub) + args
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=timeout)
            wall = time.perf_counter() - t0
            if (proc.returncode != 0 and ranks > 1 and not oversub
                    and "not enough slots" in (proc.stdout + proc.stderr).lower()):
                oversub = True
                continue
            break
        (tmp / "stdout.txt").write_text(proc.stdout)
        (tmp / "stderr.txt").write_text(proc.stderr)
        if proc.returncode != 0:
            raise RuntimeError(f"LIGGGHTS failed (rc={proc.returncode}) in {tmp}:\n"
                               + (proc.stdout[-2000:] + proc.stderr[-2000:]))
        log = parse_log(proc.stdout)
        if log["atoms"] != case.n_spheres:
            raise RuntimeError(f"timed run has {log['atoms']} spheres, expected {case.n_spheres}")
        if log["steps"] != case.timed_steps:
            raise RuntimeError(f"timed run has {log['steps']} steps, expected {case.timed_steps}")
        res = {
            "case": case.name,
            "threads": ranks,
            "spheres": log["atoms"],
            "steps": log["steps"],
            "sphere_steps_per_s": log["atoms"] * log["steps"] / log["loop_s"],
            "wall_s": wall,
            "loop_s": log["loop_s"],
            "settle_steps": case.settle_steps,
            "command": " ".join(cmd),
        }
        if case.kind == "clump":
            res["clump_start"] = case.clump_start
        if "settle_contact_atom_avg" in log:
            res["settle_contact_atom_avg"] = log["settle_contact_atom_avg"]
        if analyse_dumps:
            for phase in ("settled", "final"):
                f = tmp / f"{phase}.dump"
                if f.exists():
                    res[phase] = analyse(case, read_dump(f))
            if "settled" in res:
                res["contacts_per_sphere"] = res["settled"]["contacts_per_sphere"]
        return res
    finally:
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            dest = keep / tmp.name
            shutil.copytree(tmp, dest, dirs_exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)


def case_with_steps(name: str, settle: int | None = None, timed: int | None = None,
                    clump_start: str | None = None) -> Case:
    c = CASES[name]
    if clump_start is not None:
        c = replace(c, clump_start=clump_start)
    if settle is not None:
        c = replace(c, settle_steps=settle)
    if timed is not None:
        c = replace(c, timed_steps=timed)
    return c


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write", help="write data file + input for a case into a directory")
    w.add_argument("case", choices=sorted(CASES))
    w.add_argument("dir", type=Path)
    r = sub.add_parser("run", help="run LIGGGHTS once and print a JSON line")
    r.add_argument("case", choices=sorted(CASES))
    r.add_argument("--ranks", type=int, default=1)
    r.add_argument("--keep", type=Path, help="copy the run directory here")
    r.add_argument("--liggghts", help="LIGGGHTS binary (default: found on PATH)")
    for p in (w, r):
        p.add_argument("--settle", type=int, help="settle-phase steps (default: case value)")
        p.add_argument("--timed", type=int, help="timed-phase steps (default: case value)")
        p.add_argument("--clump-start", choices=CLUMP_START_CHOICES, default=None,
                       help="clump200: canetwin's lattice (default) or random insertion")
    a = ap.parse_args(argv)
    case = case_with_steps(a.case, a.settle, a.timed, a.clump_start)
    if a.cmd == "write":
        args = prepare(case, a.dir)
        print("liggghts " + " ".join(args))
        return 0
    print(json.dumps(run_peer(case, a.ranks, a.liggghts, a.keep)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
