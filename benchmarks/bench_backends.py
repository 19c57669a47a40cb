"""Training throughput per collector backend: local, multiprocess and ray, same preset.

Runs ``bench_train.py`` in a fresh process per measurement (a Ray instance or worker pool is
started inside it), the backends alternating, ``--repeats`` rounds, and prints per backend the
median over rounds of the per-run medians: agent-steps/s, seconds per iteration and its split
into waiting for the batch and the update.

    python benchmarks/bench_backends.py --preset default --iterations 8 --repeats 3
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
from pathlib import Path

BACKENDS = {
    "local": ["collector.backend=local"],
    "multiprocess (2 workers)": ["collector.backend=multiprocess", "collector.num_workers=2"],
    "ray (1 collector)": ["collector.backend=ray", "ray.num_collectors=1"],
    "ray (2 collectors)": ["collector.backend=ray", "ray.num_collectors=2"],
}
LINE = re.compile(r"([\d,]+) agent-steps/s, ([\d,]+) env-steps/s, ([\d.]+) s per iteration "
                  r"\(waiting for the batch ([\d.]+) s, update ([\d.]+) s\)")


def run(preset: str, iterations: int, overrides: list[str]) -> tuple[float, ...]:
    script = Path(__file__).with_name("bench_train.py")
    out = subprocess.run([sys.executable, str(script), "--preset", preset, "--iterations", str(iterations), *overrides],
                         capture_output=True, text=True, check=True).stdout
    m = LINE.search(out)
    if m is None:
        raise RuntimeError(f"bench_train printed no result: {out[-500:]}")
    return tuple(float(g.replace(",", "")) for g in m.groups())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="default")
    p.add_argument("--iterations", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--backends", nargs="*", default=list(BACKENDS), help=f"any of {list(BACKENDS)}")
    p.add_argument("overrides", nargs="*", help="key=value training overrides for every run")
    a = p.parse_args()
    results: dict[str, list[tuple[float, ...]]] = {b: [] for b in a.backends}
    for r in range(a.repeats):
        for b in a.backends:
            results[b].append(run(a.preset, a.iterations, [*BACKENDS[b], *a.overrides]))
            print(f"round {r + 1}, {b}: {results[b][-1][0]:,.0f} agent-steps/s", file=sys.stderr, flush=True)
    print("| backend | agent-steps/s (runs) | median | s per iteration | waiting for the batch | update |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for b, rows in results.items():
        med = [statistics.median(col) for col in zip(*rows, strict=True)]
        runs = ", ".join(f"{row[0]:,.0f}" for row in rows)
        print(f"| {b} | {runs} | {med[0]:,.0f} | {med[2]:.2f} | {med[3]:.2f} | {med[4]:.2f} |")


if __name__ == "__main__":
    main()
