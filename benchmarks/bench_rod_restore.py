"""What a rod checkpoint costs (issue 20, item 2: the state holds where the tangent was
formed, not its LU): the default FE rod (30 elements, 3 sub-steps per 1 ms window)
through its adapter, in-process, CPU time (best of ``--repeat``; the machine may be shared).

Prints
  1. 300 one-way windows,
  2. 100 windows x 3 implicit iterations, each re-solve after a restore of the window's
     checkpoint (in-process: the factors are reused),
  3. one import of an exported state (the tangent factored again), and its size (bytes).

    .venv/bin/python benchmarks/bench_rod_restore.py
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread, as a participant process

from castsim.protocol.messages import Step  # noqa: E402
from castsim.services.adapter import make_adapter  # noqa: E402
from castsim.services.scenario import load_scenario  # noqa: E402

SC = load_scenario("flexible")
W = SC.coupling.window


def _rod():
    rod = make_adapter("fe")
    rod.configure(SC.configure("bench", "rod"))
    return rod


def _step(k: int, it: int = 0) -> Step:
    return Step(window=k, iteration=it, t0=k * W, dt=W, force0=[0.1, 0.0], force1=[0.1, 0.0],
                acc0=[0.0, 0.0], acc1=[0.0, 0.0])


def one_way() -> float:
    rod = _rod()
    t = time.process_time()
    for k in range(300):
        rod.step(Step(window=k, iteration=0, t0=k * W, dt=W), ())
    return time.process_time() - t


def implicit() -> float:
    rod = _rod()
    t = time.process_time()
    for k in range(100):
        rod.checkpoint(k)
        for it in range(3):
            if it:
                rod.restore(k)
            rod.step(_step(k, it), ())
    return time.process_time() - t


def an_import() -> tuple[float, int]:
    rod = _rod()
    for k in range(5):
        rod.step(_step(k), ())
    rod.checkpoint(5)
    data = rod.export_state(5)
    other = _rod()
    t = time.process_time()
    other.import_state(5, data)
    return time.process_time() - t, len(data)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5, help="runs of each figure; the best is printed (default 5)")
    args = p.parse_args()
    r = max(1, args.repeat)
    print(f"one-way, 300 windows: {min(one_way() for _ in range(r)) * 1e3:.1f} ms CPU")
    print(f"implicit, 100 windows x 3 iterations: {min(implicit() for _ in range(r)) * 1e3:.1f} ms CPU")
    imports = [an_import() for _ in range(r)]
    print(f"import of an exported state: {min(t for t, _ in imports) * 1e3:.2f} ms CPU, {imports[0][1]} bytes")


if __name__ == "__main__":
    main()
