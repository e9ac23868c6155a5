"""Run every gimpx benchmark (full studies by default; ``--quick`` for small sizes).

Each benchmark runs in its own Python process and writes ``results/NAME.json`` and
``results/NAME.png``; see docs/performance.md for what they show.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = ("accuracy_vs_time", "physics_cost", "throughput_vs_dolfinx", "scaling",
              "strong_scaling", "material_update", "pattern_reuse")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes (each well under a minute)")
    p.add_argument("--out", type=Path, default=HERE / "results")
    p.add_argument("--threads", type=int, default=None, help="numba threads (default numba's)")
    p.add_argument("--only", nargs="+", choices=BENCHMARKS, default=list(BENCHMARKS))
    args = p.parse_args(argv)
    failed, times = [], {}
    for name in args.only:
        cmd = [sys.executable, str(HERE / f"{name}.py"), "--out", str(args.out)]
        if args.quick:
            cmd.append("--quick")
        if args.threads is not None:
            cmd += ["--threads", str(args.threads)]
        print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        code = subprocess.call(cmd)
        times[name] = time.perf_counter() - t0
        if code != 0:
            failed.append(name)
            print(f"== {name} FAILED (exit {code})", flush=True)
    print("== elapsed: " + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()))
    if failed:
        print(f"== failed: {', '.join(failed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
