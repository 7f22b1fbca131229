"""How much a DDP solve costs from Python against the same solve from Rust.

Times N solves of ``examples/reach.toml`` (the study's reaching DOC) from the default guess,
one by one, in three ways, and prints the medians and the ratio (target: Python ≤ 1.10 × Rust):

- Rust: ``examples/bench_solve.rs`` in its own process (``cargo run --release --example
  bench_solve``, built on first use);
- Python: wall time of ``problem.solve("ddp")`` plus reading ``xs`` and ``us`` as numpy arrays;
- inside the same Python calls, the Rust-side time of the solver call (``Solution.time_s``),
  so that the boundary's own cost shows apart from machine noise.

Run from the repository: ``python python/examples/bench_solve.py [N]``.
"""

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import moirl

REPO = Path(__file__).resolve().parents[2]
PROBLEM = REPO / "examples" / "reach.toml"


def rust(n: int) -> dict:
    out = subprocess.run(
        ["cargo", "run", "--quiet", "--release", "--example", "bench_solve", "--",
         str(PROBLEM), str(n), "ddp"],
        cwd=REPO, check=True, capture_output=True, text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def python(n: int) -> tuple:
    problem = moirl.Problem.from_toml(PROBLEM)
    wall, inner = [], []
    for _ in range(n):
        start = time.perf_counter()
        s = problem.solve("ddp")
        s.xs, s.us
        wall.append(time.perf_counter() - start)
        inner.append(s.time_s)
    assert s.converged
    return statistics.median(wall), statistics.median(inner), min(wall)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    rust(5)  # build it, warm the caches
    rounds = []
    for _ in range(3):  # alternate, so that a change of machine load hits both
        r = rust(n)
        p_wall, p_inner, p_min = python(n)
        rounds.append((r["median_s"], r["min_s"], p_wall, p_inner, p_min))
    r_med = min(x[0] for x in rounds)
    r_min = min(x[1] for x in rounds)
    p_med = min(x[2] for x in rounds)
    p_inner = min(x[3] for x in rounds)
    p_min = min(x[4] for x in rounds)
    print(f"DDP solve of {PROBLEM.name}, {n} solves × 3 rounds (best round's median)")
    print(f"  Rust (own process)          median {r_med * 1e3:7.3f} ms  min {r_min * 1e3:7.3f} ms")
    print(f"  Python problem.solve()      median {p_med * 1e3:7.3f} ms  min {p_min * 1e3:7.3f} ms")
    print(f"  Rust time inside the calls  median {p_inner * 1e3:7.3f} ms")
    print(f"  Python / Rust: {p_med / r_med:.3f} (medians), {p_min / r_min:.3f} (minima); "
          f"boundary: {p_med / p_inner:.3f} (wall / Rust time of the same calls)")
    print("  target ≤ 1.10:", "met" if p_med / r_med <= 1.10 else "NOT met")


if __name__ == "__main__":
    main()
