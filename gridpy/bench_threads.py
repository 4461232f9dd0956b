"""Scans per second of the binding on 1 and 2 Python threads (each with its own mapper), which
scale only because every compute releases the GIL.

    train/python gridpy/bench_threads.py [--mode polar|exact] [--seconds S] [SCAN.bin ...]

Without scans it uses a simulated one. Prints one line per thread count and, last,
``threads mode=<m> one=<scans/s> two=<scans/s> speedup=<x>``.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np

import semgrid


def rate(scans, mode: str, threads: int, seconds: float) -> float:
    """Scans per second of ``threads`` threads computing ``scans`` in turn for ``seconds``."""
    mappers = [semgrid.Mapper(mode) for _ in range(threads)]
    outs = [np.empty((5, semgrid.ROWS, semgrid.COLS), np.float32) for _ in range(threads)]
    done = [0] * threads
    stop = time.perf_counter() + seconds

    def work(k: int) -> None:
        i = k
        while time.perf_counter() < stop:
            mappers[k].compute(scans[i % len(scans)], out=outs[k])
            done[k] += 1
            i += 1

    pool = [threading.Thread(target=work, args=(k,)) for k in range(threads)]
    start = time.perf_counter()
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    return sum(done) / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scans", nargs="*")
    p.add_argument("--mode", choices=semgrid.MODES, default="polar")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the median of each is printed")
    a = p.parse_args()
    scans = [semgrid.read_scan(s) for s in a.scans] or [semgrid.simulate_scan(1, 0, 2)[0]]
    semgrid.build_polar_table()
    one, two = [], []
    for _ in range(a.rounds):
        one.append(rate(scans, a.mode, 1, a.seconds))
        two.append(rate(scans, a.mode, 2, a.seconds))
    for n, r in ((1, one), (2, two)):
        print(f"threads={n} mode={a.mode} scans_per_s={' '.join(f'{v:.1f}' for v in r)}")
    m1, m2 = float(np.median(one)), float(np.median(two))
    print(f"threads mode={a.mode} one={m1:.1f} two={m2:.1f} speedup={m2 / m1:.2f}")


if __name__ == "__main__":
    main()
