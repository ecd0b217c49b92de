#!/usr/bin/env python3
"""The angle-of-repose test (spec/seed-meter.md, experiment 2) in LIGGGHTS, measured by canetwin's own
measuring code, so that only the DEM differs from `canetwin repose`.  Python 3.11, standard library.

    python3 tools/bench/repose_peer.py --seeds 1,2,3 [--rolling cdt|off] [--measure PATH] [--keep DIR]

Each seed: 800 three-sphere billets (Table 1 of Wang et al. 2022) inserted at once at random
positions and orientations in the cylinder (D 0.40 m, H 1.2 m; LIGGGHTS has no rate insertion of
multisphere bodies into a region that fills as ours does), settled for 2.5 s, the cylinder lifted at
0.033 m/s for 14 s (0.46 m, above the 0.27 m bed), then 2 s at rest; time step 40 us (20 % of the
Rayleigh time of the smallest sphere, as ours).  The final state goes through
`cargo run --release -p canetwin-meter --example measure_dump` (the repose verb's `measure_pile`
with the default [measure] settings).  Prints one JSON line per seed.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
# LIGGGHTS wants distinct prime seeds for every random fix; the templates and the distribution use
# the first six, the insertion one of the others per seed.
TEMPLATE_SEEDS = [15485863, 15485867, 32452843, 32452867, 49979687]
DIST_SEED = 86028121
INSERT_SEEDS = [67867967, 67867979, 86028157, 49979693, 104395301, 104395303]
DIAMETERS_MM = [25.5, 26.5, 27.5, 28.5, 29.5]
LENGTH_M = 0.050
DT = 4e-5


def cylinder_stl(radius: float = 0.2, height: float = 1.2, n: int = 128) -> str:
    out = ["solid cylinder"]
    for k in range(n):
        a0, a1 = 2 * math.pi * k / n, 2 * math.pi * (k + 1) / n
        p0 = (radius * math.cos(a0), radius * math.sin(a0))
        p1 = (radius * math.cos(a1), radius * math.sin(a1))
        am = 0.5 * (a0 + a1)
        for tri in (((p0, 0.0), (p1, 0.0), (p1, height)), ((p0, 0.0), (p1, height), (p0, height))):
            out.append(f" facet normal {-math.cos(am)} {-math.sin(am)} 0")
            out.append("  outer loop")
            out += [f"   vertex {p[0]} {p[1]} {z}" for p, z in tri]
            out += ["  endloop", " endfacet"]
    out.append("endsolid cylinder")
    return "\n".join(out) + "\n"


def templates() -> str:
    def cdf(x: float) -> float:
        return 0.5 * (1 + math.erf((x - 27.5) / (1.25 * math.sqrt(2))))

    w = [cdf(d + 0.5) - cdf(d - 0.5) for d in DIAMETERS_MM]
    w = [x / sum(w) for x in w]
    lines = []
    for i, (d_mm, seed) in enumerate(zip(DIAMETERS_MM, TEMPLATE_SEEDS)):
        r = d_mm / 2000
        off = (LENGTH_M - 2 * r) / 2
        lines.append(
            f"fix pts{i} all particletemplate/multisphere {seed} atom_type 1 density constant 244.67 "
            f"nspheres 3 ntry 1000000 spheres {-off} 0.0 0.0 {r}  0.0 0.0 0.0 {r}  {off} 0.0 0.0 {r} type {i + 1}"
        )
    lines.append(f"fix pdd all particledistribution/discrete {DIST_SEED} 5 " + " ".join(f"pts{i} {x:.6f}" for i, x in enumerate(w)))
    return "\n".join(lines) + "\n"


def run_seed(seed: int, rolling: str, measure: list[str], keep: Path | None) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix=f"repose_peer_{seed}_"))
    try:
        (tmp / "cyl.stl").write_text(cylinder_stl())
        (tmp / "templates.in").write_text(templates())
        shutil.copy(HERE / "liggghts" / "in.repose", tmp / "in.repose")
        steps = {"settle": round(2.5 / DT), "lift": round(14.0 / DT), "rest": round(2.0 / DT)}
        cmd = ["liggghts", "-in", "in.repose", "-log", "log.liggghts"]
        for k, v in steps.items():
            cmd += ["-var", k, str(v)]
        cmd += ["-var", "rolling", rolling, "-var", "seed", str(INSERT_SEEDS[seed - 1])]
        done = subprocess.run(cmd, cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if done.returncode != 0:
            log = tmp / "log.liggghts"
            tail = log.read_text().splitlines()[-5:] if log.exists() else []
            raise RuntimeError(f"LIGGGHTS failed (exit {done.returncode}) for seed {seed}; end of its log:\n" + "\n".join(tail))
        loop = [l for l in (tmp / "log.liggghts").read_text().splitlines() if l.startswith("Loop time")]
        wall = sum(float(l.split()[3]) for l in loop)
        res = subprocess.run(measure + [str(tmp / "final.dump")], check=True, capture_output=True, text=True)
        out = json.loads(res.stdout)
        out.update({"code": "LIGGGHTS", "seed": seed, "rolling": rolling, "wall_time_s": round(wall, 1)})
        if keep:
            dest = keep / f"seed{seed}_{rolling}"
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(tmp, dest)
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1,2,3", help=f"comma-separated, 1..{len(INSERT_SEEDS)}")
    ap.add_argument("--rolling", default="cdt", choices=["cdt", "off"])
    ap.add_argument("--measure", help="measure_dump binary (default: built with cargo)")
    ap.add_argument("--keep", type=Path, help="copy each run's directory here")
    a = ap.parse_args()
    try:
        seeds = [int(s) for s in a.seeds.split(",")]
    except ValueError:
        ap.error(f"--seeds: not a list of integers: {a.seeds!r}")
    if any(not 1 <= s <= len(INSERT_SEEDS) for s in seeds):
        ap.error(f"--seeds: each seed must be 1..{len(INSERT_SEEDS)}")
    if shutil.which("liggghts") is None:
        print("liggghts not found (apt-get install -y liggghts)", file=sys.stderr)
        return 2
    if a.measure:
        measure = [a.measure]
    else:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "canetwin-meter", "--example", "measure_dump"], cwd=ROOT, check=True)
        measure = [str(ROOT / "target" / "release" / "examples" / "measure_dump")]
    if a.keep:
        a.keep.mkdir(parents=True, exist_ok=True)
    for s in seeds:
        try:
            print(json.dumps(run_seed(s, a.rolling, measure, a.keep)), flush=True)
        except (RuntimeError, subprocess.CalledProcessError) as e:
            print(f"repose_peer: {e}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
