# %% [markdown]
# # A rigid strip footing of particles pushed into a Tresca soil
#
# The problem of `demos/strip_footing.py` (weightless von Mises soil, c_u = 1, E / c_u = 1e4,
# half of a footing of width B = 2 on a block 3 B wide and 2.5 B deep, h = B/4), loaded not
# by a displacement on the grid plane y = 0, which the material leaves after a fraction of a
# cell, but by a rigid footing made of the soil's own top particles under the half-footing: a
# `gimpx.ParticleDisplacement` on them, which follows them down. The footing is rough (u_x = 0
# prescribed too, so that it keeps its width B; for a Tresca soil the rough and smooth footings
# have the same limit (2 + pi) c_u) or smooth (u_y only: its particles may spread). The grid
# reaches 0.75 B above the surface for the heave. Kinematics: incremental small strain with
# moving points, B-bar, 2 x 2 points per cell, cpGIMP domains (finite strain refuses B-bar, and
# F-bar is not implemented). The target is a penetration of one footing width B, in 250 steps;
# the result records how far each run gets, the curve q / c_u against the penetration / B and
# the cause of the stop.

# %%
"""A rigid strip footing of particles pushed towards a penetration of one footing width."""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from gimpx.problems import (  # noqa: E402
    PRANDTL,
    is_root,
    penetrating_footing,
    prepare,
    provenance,
    run_penetrating_footing,
    write_result,
)


# %%
def main(out: str | Path = "results/footing_penetration", screenshot: bool = True,
         images: str | Path | None = None, steps: int = 250, cells_per_half_width: int = 4,
         cases=("rough", "smooth")) -> dict:
    out = prepare(out)
    started = provenance()
    result: dict = {"demo": "footing_penetration", "prandtl": PRANDTL,
                    "cells_per_half_width": cells_per_half_width, "steps": steps,
                    "target_penetration_over_B": 1.0, "points_per_cell": 2,
                    "scheme": "cpgimp", "penalty_at": "centres",
                    "kinematics": "small strain, moving points, B-bar", "cases": {}}
    curves = {}
    for case in cases:
        problem = penetrating_footing(cells_per_half_width, steps=steps,
                                      rough=case == "rough")
        _, rows = run_penetrating_footing(problem)
        q, pen = np.array(rows["q"]), np.array(rows["penetration"])
        curves[case] = (pen, q)
        result["cases"][case] = {
            "reached_penetration_over_B": float(pen[-1]),
            "failure": rows["failure"],
            "q_over_cu_first_step": float(q[1]) if q.size > 1 else None,
            "q_over_cu_min": float(q[1:].min()) if q.size > 1 else None,
            "q_over_cu_max": float(q[1:].max()) if q.size > 1 else None,
            "q_over_prandtl_max": float(q[1:].max() / PRANDTL) if q.size > 1 else None,
            "newton_iterations_median": float(np.median(rows["iterations"])),
            "time_s": rows["time"],
            "curve": {"penetration_over_B": pen.tolist(), "q_over_cu": q.tolist()},
        }
        print(case, {k: v for k, v in result["cases"][case].items() if k != "curve"},
              flush=True)
    if is_root():
        _figure(curves, out / "footing_penetration.png")
        write_result(out, result, started)
        if images is not None:
            Path(images).mkdir(parents=True, exist_ok=True)
            shutil.copy(out / "footing_penetration.png", Path(images))
    return result


# %%
def _figure(curves: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    for case, (pen, q) in curves.items():
        ax.plot(pen, q, "-", label=f"{case} footing of particles")
    ax.axhline(PRANDTL, color="k", ls="--", label="(2 + pi) c_u")
    ax.set_xlabel("penetration / B")
    ax.set_ylabel("q / c_u")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(images=Path(__file__).resolve().parents[1] / "docs" / "images")
