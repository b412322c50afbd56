"""Ensemble benchmark: the wall time of ``castsim compare --ensemble 8`` of two designs
(issue 21's goal: under 2 minutes on this 2-CPU machine).

    .venv/bin/python benchmarks/bench_ensemble.py                     # the README's designer comparison
    .venv/bin/python benchmarks/bench_ensemble.py --pair default      # the physical default against a 2.0 mm tip
    .venv/bin/python benchmarks/bench_ensemble.py --sets 8 --parallel 2 --repeat 2

``--pair designer`` (the default) is the README's walk-through comparison exactly:
``examples/designer/taper-9ft-5wt.toml`` against its stiff-tip variant, two-way, with the
numerical band read from the shipped converge file (``--numerical FILE``): 16 casts.
``--pair default`` is the shipped ``flexible`` (the physical line, 960 elements) against the same
rod with the tip section's top diameter 2.0 mm instead of 1.68 mm, with ``--numerical refine``
(one refined cast per design more). Each run is the whole command as a user types it, each cast
a ``castsim run --in-process`` child. Printed: the wall time of each run, the casts' own wall
times (median, max), failed casts, and the load average before and after (the machine is
shared; every figure is measured in this run).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DESIGNER = REPO / "examples" / "designer"


def _pair(name: str, d: Path) -> tuple[list[str], str]:
    """(the compare arguments, the second design's label) of ``name``."""
    if name == "designer":
        base, stiff = DESIGNER / "taper-9ft-5wt.toml", DESIGNER / "taper-9ft-5wt-stiff-tip.toml"
        return [str(base), str(stiff), "--numerical", str(DESIGNER / "taper-9ft-5wt.converge.json")], stiff.stem
    from castsim.services.scenario import load_scenario

    src = load_scenario("flexible").source
    assert src.count("od_top = 1.68e-3") == 1
    (d / "tip20.toml").write_text(src.replace("od_top = 1.68e-3", "od_top = 2.0e-3"))
    return ["flexible", "tip20.toml", "--numerical", "refine"], "tip20"


def _ensemble(d: Path, sets: int, parallel: int, args: list[str]) -> tuple[float, dict, list[float], str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CASTSIM_")}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "castsim", "compare", "--ensemble", str(sets), *args,
                        "--parallel", str(parallel), "--json"],
                       cwd=d, env=env, capture_output=True, text=True, timeout=3600)
    wall = time.monotonic() - t0
    doc = json.loads(r.stdout) if r.stdout.strip() else {"ok": False, "error": r.stderr[-500:]}
    casts = [float(x) for x in re.findall(r" ok after ([0-9.]+) s", r.stderr)]
    return wall, doc, casts, r.stderr


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pair", default="designer", choices=("designer", "default"))
    ap.add_argument("--sets", type=int, default=8, help="input sets (casts per design)")
    ap.add_argument("--parallel", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-ensemble-") as tmp:
        d = Path(tmp)
        args, second = _pair(a.pair, d)
        print(f"castsim compare --ensemble {a.sets} {' '.join(Path(x).name for x in args)} --parallel {a.parallel}"
              f"  (load average before: {os.getloadavg()[0]:.2f})")
        walls = []
        for k in range(a.repeat):
            wall, doc, casts, err = _ensemble(d, a.sets, a.parallel, args)
            if not doc.get("differences"):
                print(f"  run {k + 1}: FAILED after {wall:.1f} s: {doc.get('error') or err[-500:]}")
                return 1
            walls.append(wall)
            v = doc["differences"]["fly_speed_10ms"][second]
            failed = sum(v is None for by in doc.get("values", {}).get("fly_speed_10ms", {}).values() for v in by)
            each = f"median {statistics.median(casts):.1f} s, max {max(casts):.1f} s" if casts else "not printed"
            print(f"  run {k + 1}: {wall:6.1f} s wall for {len(casts)} casts ok, {failed} failed (each: {each}); fly speed {second} - first {v['median']:+.3g} [{v['lo']:+.3g}, "
                  f"{v['hi']:+.3g}] m/s: {v['verdict']}")
        print(f"ensemble of {a.sets} sets x 2 designs ({a.pair}): median {statistics.median(walls):.1f} s wall "
              f"(goal < 120 s; load average after: {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
