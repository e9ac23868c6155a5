"""The numbers the README and docs/ publish come from stored result files.

Each stored demo result (docs/results/*.json) names the committed revision, the command, the
machine, the threads and the date of its run; each quoted number below is the value of its
file, formatted as the page prints it. A number that changes in a re-run must change on the
page too, and a page may not quote a number its file does not hold.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMO_RESULTS = sorted((ROOT / "docs" / "results").glob("*.json"))


def load(name: str) -> dict:
    return json.loads((ROOT / name).read_text())


def throughput(dim: int, scheme: str) -> dict:
    rows = load("benchmarks/results/throughput_vs_dolfinx.json")["results"]["summary"]["table"]
    return next(r for r in rows if r["dim"] == dim and r["scheme"] == scheme)


def footing(label: str) -> dict:
    return load("docs/results/strip_footing.json")["runs"][label]


def percent(x: float) -> str:
    return f"{100 * x:+.1f} %"


def tip(label: str, sep: str = " %, ", unit: str = " %") -> str:
    """The tip errors at the last load of a cantilever run: '+2.36 %, +1.82 %'."""
    run = load("docs/results/cantilever.json")["runs"][label]
    return f"{100 * run['dv_error'][-1]:+.2f}{sep}{100 * run['dh_error'][-1]:+.2f}{unit}"


def band(model: str, grid: str, key: str = "width_half", name: str = "shear_band") -> float:
    return load(f"docs/results/{name}.json")["models"][model][grid][key]


def widths(model: str, grids: list[str], sep: str) -> str:
    return sep.join(f"{band(model, g):.3f}" for g in grids)


def sci(x: float, digits: int = 2) -> str:
    """Scientific notation as the pages print it: sci(0.0114, 2) = '1.1e-2', sci(0.0, 1) = '0'."""
    if x == 0.0:
        return "0"
    text = f"{x:.{digits - 1}e}"
    mantissa, exponent = text.split("e")
    return f"{mantissa}e{int(exponent)}"


def fixed(x: float, digits: int = 2) -> str:
    """``digits`` significant digits in fixed notation: fixed(0.00100) = '0.0010'."""
    decimals = max(digits - 1 - math.floor(math.log10(abs(x))), 0)
    return f"{x:.{decimals}f}"


def span(values, fmt: str, sep: str = "-") -> str:
    """'min-max' of the values, formatted: the range a page quotes."""
    return f"{min(values):{fmt}}{sep}{max(values):{fmt}}"


def one(values, fmt: str) -> str:
    """The single formatted value that all the values round to (else all of them, which no
    page quotes)."""
    return "/".join(sorted({f"{v:{fmt}}" for v in values}))


def minus(text: str) -> str:
    """A number with the typographic minus sign of docs/finite_strain.md's tables."""
    return text.replace("-", "\u2212")


def tip_rounded(label: str, sep: str) -> str:
    """The cantilever's tip errors at the last load to 0.1 %: '2.3%/1.6%'."""
    run = load("docs/results/cantilever.json")["runs"][label]
    return f"{100 * run['dv_error'][-1]:.1f}%{sep}{100 * run['dh_error'][-1]:.1f}%"


def fbar_peak(kind: str) -> str:
    """The footing's peak q / c_u of a run of demos/fbar_locking.py: '5.4065'."""
    return f"{load('docs/results/fbar_locking.json')['footing'][kind]['peak_q_over_c_u']:.4f}"


def fbar_excess(kind: str) -> str:
    """A footing's peak over the small-strain B-bar one's, as the table prints it: '+1.81 %'."""
    ratio = load("docs/results/fbar_locking.json")["footing_peak_vs_bbar_small"][kind]
    return f"{100 * ratio:+.2f} %"


def fbar_same_patch(patch: str) -> str:
    """F-bar's peak over that of B-bar over the same patch: '+0.10 %'."""
    ratio = load("docs/results/fbar_locking.json")["footing_fbar_vs_bbar_same_patch"][patch]
    return f"{100 * ratio:+.2f} %"


def fbar_tips(fbar: bool, fmts: tuple[str, ...], patch: str = "group") -> str:
    """The cantilever's tip deflections over the elastica's, as the table prints them (F-bar
    over the given patch)."""
    rows = [r for r in load("docs/results/fbar_locking.json")["cantilever"]
            if r["fbar"] == fbar and (not fbar or r.get("patch", "group") == patch)]
    return " | ".join(format(r["dv"] / r["dv_elastica"], f) for r, f in zip(rows, fmts,
                                                                           strict=True))


def demo(name: str) -> dict:
    return load(f"docs/results/{name}.json")


def column_1d(key: str) -> list:
    return [v for s in ("mpm", "ugimp") for v in demo("column_1d")["schemes"][s][key]]


def crossing(scheme: str) -> dict:
    return demo("mpm_vs_gimp")["schemes"][scheme]


def block(run: str) -> dict:
    return demo("compression_block")["runs"][run]


def block_rate(residuals: list[float]) -> float:
    r0, r1, r2 = residuals[-3:]
    return math.log(r2 / r1) / math.log(r1 / r0)


def large_strain_row(scheme: str, k: int) -> str:
    """A row of docs/finite_strain.md 4.1's table from the stored run."""
    r = demo("large_strain_column")[scheme]
    label = {"mpm": "MPM", "ugimp": "uGIMP", "cpgimp": "cpGIMP"}[scheme] if k == 0 else ""
    order_s = minus(f"{r['stress_order'][k - 1]:.2f}") if k else ""
    order_u = minus(f"{r['displacement_order'][k - 1]:.2f}") if k else ""
    top = minus(f"{-r['top_point_settlement'][k]:.4f}")
    if scheme != "ugimp":  # the page gives the exact value for MPM and cpGIMP
        top += minus(f" ({-r['top_point_settlement_exact'][k]:.4f})")
    return (f"| {label} | {r['cells'][k]} | {sci(r['stress_error'][k], 3)} | {order_s} | "
            f"{sci(r['displacement_error'][k], 3)} | {order_u} | {top} |")


def large_strain(key: str) -> list:
    d = demo("large_strain_column")
    return [v for s in ("mpm", "ugimp", "cpgimp") for v in d[s][key]]


SLOPE_RUNS = {"small_n10": "small strain, E/c_u = 1e4 | H/10",
              "small_n20": "small strain, E/c_u = 1e4 | H/20",
              "finite_n20": "finite strain (`gimpx.FiniteStrain()`), E/c_u = 1e4 | H/20",
              "finite_n20_E1e3": "finite strain, E/c_u = 1e3 | H/20"}


def cut(run: str) -> dict:
    return demo("slope_collapse")["runs"][run]


def slope_row(run: str) -> str:
    r = cut(run)
    return (f"| {SLOPE_RUNS[run]} | {r['collapse']:.3f} | {percent(r['vs_exact_about'])} | "
            f"{percent(r['vs_upper_bound'])} | {r['max_displacement_over_H']:.3f} H | "
            f"{r['time_s']:.0f} s |")


LOCAL_GRIDS_1D = ["5", "9", "17", "33"]


def local_bar(cells: str) -> dict:
    return demo("softening_bar_local")["grids"][cells]


def local_bar_row(cells: str) -> str:
    r, E = local_bar(cells), demo("softening_bar_local")["E"]
    return (f"| {cells} | {r['slope'] / E:.4g} E | {r['slope_exact'] / E:.4g} E | "
            f"{sci(r['dissipated'], 4)} | {sci(r['dissipated_exact'], 4)} |")


def local_bar_excess() -> list[float]:
    return [abs(local_bar(c)[k] / local_bar(c)[f"{k}_exact"] - 1.0)
            for c in LOCAL_GRIDS_1D for k in ("slope", "dissipated")]


BAR_GRIDS = ["40", "80", "160", "320"]


def bar(model: str, key: str) -> list:
    return [demo("softening_bar")["models"][model][n][key] for n in BAR_GRIDS]


def bar_row(model: str, key: str, fmt) -> str:
    """The four grid columns of a row of docs/gradient_plasticity.md 4's table."""
    return " | ".join(fmt(v) for v in bar(model, key)) + " |"


def bar_percent(model: str, key: str = "curve_error_over_sigma_y_weak") -> str:
    return bar_row(model, key, lambda v: f"{fixed(100 * v)} %")


def fixed_span(values) -> str:
    """'min-max' of the values in percent, two significant digits: '0.21-0.27'."""
    return f"{fixed(100 * min(values))}-{fixed(100 * max(values))}"


def bar_kuhn_tucker(key: str, worst) -> str:
    """The worst of a Kuhn-Tucker entry over the gradient runs of the bar, as printed."""
    models = demo("softening_bar")["models"]
    values = [models[m][n]["kuhn_tucker"][key] for m in models if m.startswith("gradient")
              for n in BAR_GRIDS]
    return sci(worst(v for v in values if v is not None))


def bar_effect(key: str) -> str:
    return ", ".join(sci(v) for v in demo("softening_bar")[key])


#: the columns of docs/gradient_plasticity.md 5's table: (model, grid, stored file)
BAND_COLUMNS = [("gradient", "10x20", "shear_band"), ("gradient", "20x40", "shear_band"),
                ("gradient", "30x60", "shear_band_30"), ("local", "10x20", "shear_band"),
                ("local", "20x40", "shear_band")]


def dp_band(key: str, fmt: str = ".3f", name: str = "dp_band") -> str:
    """A by-grid list of docs/results/dp_band.json (or a variant ``name``) as
    docs/gradient_plasticity.md 8 prints it."""
    return ", ".join(f"{v:{fmt}}" for v in demo(name)[key])


def gradient_cost(name: str, model: str) -> tuple:
    """CPU s, Newton iterations, us per point-iteration and the assembly, material and solve
    phases (wall s) of one model of a benchmarks/results/gradient_cost*.json."""
    r = load(f"benchmarks/results/{name}.json")["results"][model]
    phases = r["phases_wall_s"]
    return (r["cpu_s"], r["iterations"], r["cpu_per_point_iteration_us"], phases["assembly"],
            phases["material"], phases["solve"])


def gradient_solve(model: str) -> dict:
    """One model's entry of benchmarks/results/gradient_solve.json."""
    return load("benchmarks/results/gradient_solve.json")["results"][model]


def dp_band_one(name: str, key: str, fmt: str = ".3f") -> str:
    """The one grid's value of a variant of docs/results/dp_band.json."""
    return f"{demo(name)[key][0]:{fmt}}"


def dp_band_grids(key: str, fmt: str = ".3f") -> str:
    """A value of every grid of docs/results/dp_band.json as the page prints them."""
    return ", ".join(f"{g[key]:{fmt}}" for g in demo("dp_band")["grids"].values())


def band_entry(model: str, grid: str, name: str) -> dict:
    return load(f"docs/results/{name}.json")["models"][model][grid]


def band_value(entry: dict, key: str, fmt: str) -> str:
    value = entry[key]
    return "-" if value is None else f"{value:{fmt}}"


def band_row(label: str, cell) -> str:
    """A row of docs/gradient_plasticity.md 5's table: ``cell(entry)`` per column."""
    return f"| {label} | " + " | ".join(cell(band_entry(*c)) for c in BAND_COLUMNS) + " |"


def band_kt(entry: dict, key: str) -> str:
    kt = entry["kuhn_tucker"]
    return "" if kt is None or kt[key] is None else sci(kt[key])


def band_widths(model: str, sep: str = ", ") -> str:
    """The widths 2 x FWHM at u = 9.8e-3 of a model's columns, as the pages print them."""
    return sep.join(band_value(band_entry(*c), "width_half_at_compare", ".3f")
                    for c in BAND_COLUMNS if c[0] == model)


BAND_ROWS = [
    ("points", lambda e: f"{e['points']}"),
    ("band angle at the end (degrees from x)", lambda e: band_value(e, "angle_deg", ".1f")),
    ("centre line at y = 2 (x)", lambda e: band_value(e, "intercept_top", ".3f")),
    ("**width 2 x FWHM at u = 9.8e-3**", lambda e: "**" + band_value(
        e, "width_half_at_compare", ".3f") + "**"),
    ("angle at u = 9.8e-3", lambda e: band_value(e, "angle_at_compare", ".1f")),
    ("largest kappa at u = 9.8e-3", lambda e: "-" if e["kappa_max_at_compare"] is None
     else sci(e["kappa_max_at_compare"])),
    ("width 2 x FWHM at the end", lambda e: band_value(e, "width_half", ".3f")),
    ("full plastic width at the end", lambda e: band_value(e, "width_support", ".3f")),
    ("width of the last step's increment", lambda e: band_value(e, "active_width_half", ".3f")),
    ("peak force / W (at top displacement)", lambda e: f"{e['peak_force']:.3f} "
     f"({sci(e['peak_force_at_u'])})"),
    ("force / W at the end (top displacement)", lambda e: f"{e['end_force']:.3f} "
     f"({sci(e['end_u'])})"),
    ("largest kappa at the end", lambda e: sci(e["kappa_max"])),
    ("largest x of the body (free side at 1)", lambda e: band_value(e, "largest_x", ".4f")),
    ("Kuhn-Tucker: largest f / sigma_y, not flowed", lambda e: band_kt(e, "max_yield_elastic")),
    ("largest abs(f) / sigma_y, flowed", lambda e: band_kt(e, "max_consistency")),
    ("smallest Delta kappa", lambda e: band_kt(e, "min_increment")),
    ("micro-force balance (relative)", lambda e: band_kt(e, "max_balance")),
    ("Newton iterations (cuts), most in a step", lambda e: f"{e['newton_iterations']} "
     f"({e['cuts']}), {e['max_newton_iterations']}"),
    ("run time (2 shared cores, loaded)", lambda e: f"{e['time_s']:.0f} s"),
]

def short_push(platen_kind: str) -> float:
    """The largest force error of the 1.2-cell push on h = 1/4 (grid plane or particles)."""
    return demo("following_platen")["platen_1.2_cells_h_0.25"][platen_kind]["force_error_max"]


def platen(cells: str) -> dict:
    """One block of demos/following_platen.py's stored run."""
    return demo("following_platen")["blocks"][cells]


def penetration(stored: str, run: str) -> dict:
    """One run of demos/footing_penetration.py's stored results (``footing_penetration``:
    B-bar, ``footing_penetration_fbar``: F-bar at finite strain)."""
    data = demo(stored)
    return (data.get("cases") or data["runs"])[run]


def cell_footing(stored: str, run: str) -> str:
    """How far a footing over cells got, its q range and its Newton record, as docs/demos.md
    words it: 'reaches 1 B with q between 6.47 and 7.09 c_u (no cut, median 5 Newton'."""
    r = penetration(stored, run)
    n = r["cuts_total"]
    record = "no cut" if n == 0 else f"{n} cuts"
    return (f"reaches {r['reached_penetration_over_B']:.3g} B with q between "
            f"{r['q_over_cu_min']:.2f} and {r['q_over_cu_max']:.2f} c_u ({record}, median "
            f"{r['newton_iterations_median']:.0f} Newton")


def fine(run: str, stored: str = "footing_penetration_cell_3x3") -> dict:
    """One run of the footing over cells with 3 x 3 points per cell."""
    return penetration(stored, run)


def finer() -> dict:
    """The rough footing over cells with 3 x 3 points per cell on h = B/12."""
    return fine("rough_6", "footing_penetration_cell_3x3_fine")


def deep(case: str = "rough") -> dict:
    """A footing over cells with 3 x 3 points in the block 3.5 B deep (rough: h = B/12,
    smooth: h = B/8)."""
    if case == "rough":
        return fine("rough_6", "footing_penetration_cell_3x3_fine_deep")
    return fine("smooth_4", "footing_penetration_cell_3x3_deep")


def second_half(stored: str, run: str) -> str:
    """q / c_u over the second half of a run: '6.73-7.14'."""
    r = penetration(stored, run)
    return f"{r['q_over_cu_second_half_min']:.2f}-{r['q_over_cu_second_half_max']:.2f}"


def start_imbalance_percent(stored: str, run: str) -> str:
    """The out-of-balance force at the start of the failed step, as the message gives it."""
    message = penetration(stored, run)["failure_message"]
    return re.search(r"out of balance by ([0-9.]+%)", message).group(1).replace("%", " %")


def fbar_stops() -> str:
    """The range of penetrations / B at which the F-bar runs stop."""
    reached = [r["reached_penetration_over_B"] for r in demo("footing_penetration_fbar")
               ["runs"].values()]
    return f"stop between {min(reached):.2f} and {max(reached):.2f} B"


def elastic_step(dim: int, scheme: str, name: str = "elastic_step_vs_dolfinx") -> dict:
    """One case of benchmarks/elastic_step_vs_dolfinx.py's stored run (``name``: the
    current file, or one kept from an earlier revision)."""
    rows = load(f"benchmarks/results/{name}.json")["results"]["rows"]
    return next(r for r in rows if r["dim"] == dim and r["scheme"] == scheme)


def elastic_step_row(dim: int, scheme: str) -> str:
    """The row of docs/performance.md 3b's table of one case."""
    r = elastic_step(dim, scheme)
    phases = " | ".join(f"{r['gimpx'][k]['best']:.3f}" for k in
                        ("stencil", "pattern", "material", "matrix", "residual"))
    theirs = " | ".join(f"{r['dolfinx'][k]['best']:.3f}" for k in
                        ("create_matrix", "matrix", "vector"))
    return (f"| {dim}D {'MPM' if scheme == 'mpm' else 'uGIMP'} | {r['points']} | {phases} | "
            f"{r['gimpx_step']:.3f} | {theirs} | {r['dolfinx_step']:.3f} | "
            f"**{r['ratio']['step']:.2f}x** ({min(r['ratio_by_process']):.2f}-"
            f"{max(r['ratio_by_process']):.2f}; <= {r['target']:.1f}x) | "
            f"{r['load_average']['start'][0]:.1f} |")


def elastic_step_change(dim: int, scheme: str, before: str, after: str) -> str:
    """The row of one case in a before/after table of docs/performance.md 3b: the gimpx
    phases of the stored run ``before`` and ``after`` (file names)."""
    q, r = elastic_step(dim, scheme, before), elastic_step(dim, scheme, after)
    cells = " | ".join(f"{q['gimpx'][k]['best']:.3f} -> {r['gimpx'][k]['best']:.3f}"
                       for k in ("stencil", "pattern", "material", "matrix"))
    return (f"| {dim}D {'MPM' if scheme == 'mpm' else 'uGIMP'} | {cells} | "
            f"{q['gimpx_step']:.3f} -> {r['gimpx_step']:.3f} |")


def keep_freed_row(dim: int, scheme: str) -> str:
    """The row of docs/performance.md 3b's table of the elastic step with freed memory kept,
    beside the allocator's defaults."""
    r = elastic_step(dim, scheme, "elastic_step_vs_dolfinx_keep_freed")
    q = elastic_step(dim, scheme, "elastic_step_vs_dolfinx_f0b081e")  # (the table's defaults)
    return (f"| {dim}D {'MPM' if scheme == 'mpm' else 'uGIMP'} | {q['ratio']['step']:.2f}x | "
            f"**{r['ratio']['step']:.2f}x** ({min(r['ratio_by_process']):.2f}-"
            f"{max(r['ratio_by_process']):.2f}) | {r['gimpx_step']:.3f} s | "
            f"{r['dolfinx_step']:.3f} s | {q['peak_rss_mib']:.0f} / {r['peak_rss_mib']:.0f} MiB |")


def peak_memory_change() -> tuple[float, float]:
    """The smallest and largest change of the peak memory, freed memory kept against the
    allocator's defaults, in percent."""
    changes = [100.0 * (elastic_step(dim, s, "elastic_step_vs_dolfinx_keep_freed")["peak_rss_mib"]
                        / elastic_step(dim, s, "elastic_step_vs_dolfinx_f0b081e")["peak_rss_mib"]
                        - 1.0)
               for dim in (2, 3) for s in ("mpm", "ugimp")]
    return min(changes), max(changes)


THREAD_RUNS = ("kernel_threads", "kernel_threads_run2", "kernel_threads_run3")


def threads_row(points: int) -> str:
    """The row of docs/performance.md 3b's threads table of one size (three runs)."""
    rows = [next(r for r in load(f"benchmarks/results/{name}.json")["results"]["rows"]
                 if r["points"] == points) for name in THREAD_RUNS]

    def cell(r, kernel):
        return (f"{r[kernel + '_1'] * 1e3:.1f} / {r[kernel + '_2'] * 1e3:.1f} "
                f"({r['speedup_' + kernel]:.2f}x)")

    return (f"| {points:,}".replace(",", " ") + " | "
            + " | ".join(cell(r, "pair_stiffness") for r in rows) + " | "
            + " | ".join(cell(r, "force_vector") for r in rows) + " |")


def triad_row(where: str, label: str) -> str:
    """The STREAM triad row of docs/performance.md 3b's threads table."""
    t = [next(x for x in load(f"benchmarks/results/{name}.json")["results"]["triad"]
              if x["from"] == where) for name in THREAD_RUNS]
    cells = [f"{t[0]['gb_per_s_1']:.1f} / {t[0]['gb_per_s_2']:.1f} GB/s ({t[0]['speedup']:.2f}x)"]
    cells += [f"{x['gb_per_s_1']:.1f} / {x['gb_per_s_2']:.1f} ({x['speedup']:.2f}x)"
              for x in t[1:]]
    return f"| {label} | " + " | ".join(cells) + " | | | |"


def threads_range(key: str, points: int, prefix: str = "kernel_threads") -> tuple[float, float]:
    """The smallest and largest ``key`` at ``points`` over three thread runs (the current ones,
    or ``prefix`` = kernel_threads_<revision>)."""
    values = [next(r for r in load(f"benchmarks/results/{prefix}{s}.json")["results"]["rows"]
                   if r["points"] == points)[key] for s in ("", "_run2", "_run3")]
    return min(values), max(values)


def triad_range(where: str, prefix: str = "kernel_threads") -> tuple[float, float]:
    """The smallest and largest STREAM triad speedup over three thread runs."""
    values = [next(x for x in load(f"benchmarks/results/{prefix}{s}.json")["results"]["triad"]
                   if x["from"] == where)["speedup"] for s in ("", "_run2", "_run3")]
    return min(values), max(values)


def pattern_ratio_range() -> tuple[float, float]:
    """The smallest and largest pattern / create_matrix ratio of the stored elastic step."""
    ratios = [elastic_step(dim, s)["ratio"]["pattern"] for dim in (2, 3)
              for s in ("mpm", "ugimp")]
    return min(ratios), max(ratios)


def threads_before(key: str, scale: float = 1.0) -> tuple[float, float]:
    """The smallest and largest value of ``key`` at 1e6 points over the three thread runs at
    revision b44fd8c."""
    values = [scale * next(r for r in load(f"benchmarks/results/kernel_threads_b44fd8c{s}.json")[
        "results"]["rows"] if r["points"] == 1000000)[key] for s in ("", "_run2", "_run3")]
    return min(values), max(values)


def elastic_step_gain(dim: int, scheme: str, phase: str, before: str = "_5bdb3b9",
                      after: str = "_cea072c") -> float:
    """A gimpx phase of the elastic step stored at one revision over the same phase at an
    earlier one (the lattice rows and the 2D kernel: 5bdb3b9 -> cea072c)."""
    name = "elastic_step_vs_dolfinx"
    return (elastic_step(dim, scheme, name + after)["gimpx"][phase]["best"]
            / elastic_step(dim, scheme, name + before)["gimpx"][phase]["best"])


LAYER_CASES = ("uniform", "strong_over_soft", "soft_over_strong")


def layered(case: str) -> dict:
    """One case of demos/layered_footing.py's stored run."""
    return demo("layered_footing")["cases"][case]


def layered_row(case: str) -> str:
    """The first three cells of a row of docs/materials.md 7's table."""
    c = layered(case)
    ratio = "1" if case == "uniform" else f"{c['end_q_over_uniform']:.3f}"
    return (f"| {c['c_upper']:g} / {c['c_lower']:g} | {c['end_q_over_cu1']:.3f} "
            f"({c['max_q_over_cu1']:.3f}) | {ratio} |")


def layered_ratio(case: str) -> float:
    """A case's load over the uniform case's at the end."""
    return layered(case)["end_q_over_uniform"]


def layered_raw() -> float:
    """The strong-over-soft load over the punching-shear estimate, both in c_u1."""
    c = layered("strong_over_soft")
    return c["end_q_over_cu1"] / c["references"]["punching"]


def punching_over_prandtl() -> float:
    """The punching-shear estimate in units of the uniform case's Prandtl load."""
    c = layered("strong_over_soft")
    return c["references"]["punching"] * c["c_upper"] / demo("layered_footing")["prandtl"]


def layered_deep(case: str) -> dict:
    """One case of demos/layered_footing.py's deep run (finite strain, to 0.5 B)."""
    return demo("layered_footing_deep")["cases"][case]


def deep_row(case: str) -> str:
    """The first four cells of a row of docs/materials.md 7's deep-penetration table."""
    c = layered_deep(case)
    p = np.array(c["curve"]["penetration_over_B"])
    q = np.array(c["curve"]["q_over_cu1"])
    late = q[p >= 0.25]
    ratio = "1" if case == "uniform" else f"{c['end_q_over_uniform']:.3f}"
    return (f"| {c['c_upper']:g} / {c['c_lower']:g} | {c['end_q_over_cu1']:.3f} "
            f"({c['max_q_over_cu1']:.3f}) | {late.min():.3f}-{late.max():.3f} | {ratio} | "
            f"{c['newton_iterations_median']:.0f} | {c['time_s']:.0f} s |")


def deep_dips(case: str) -> list[tuple[float, float, float]]:
    """At each grid line the deep run's footing crosses (every h): q 0.01 B before, the
    lowest q within 0.01 B of the crossing, and the dip in per cent."""
    run = demo("layered_footing_deep")
    c = layered_deep(case)
    p = np.array(c["curve"]["penetration_over_B"])
    q = np.array(c["curve"]["q_over_cu1"])
    h = 1.0 / run["cells_per_B"]
    out = []
    for k in range(1, int(round(p[-1] / h))):
        before = q[np.argmin(np.abs(p - (k * h - 0.01)))]
        low = q[np.abs(p - k * h) < 0.01].min()
        out.append((float(before), float(low), float(100 * (1 - low / before))))
    return out


def dip_percents(case: str) -> str:
    """The dips of :func:`deep_dips` as "a %, b % and c %"."""
    values = [f"{d:.1f} %" for _, _, d in deep_dips(case)]
    return ", ".join(values[:-1]) + " and " + values[-1]


#: demos/compression_band.py's stored runs: w = 0.2 (the default) and w = 0.4
CBAND_GRIDS = {"compression_band": ["gradient_20", "gradient_24", "gradient_28", "gradient_32",
                                    "gradient_36", "gradient_40", "local_20", "local_24",
                                    "local_28"],
               "compression_band_w04": ["gradient_8", "gradient_12", "gradient_16",
                                        "gradient_20", "local_8", "local_12", "local_16"]}


def cband(grid: str, stored: str = "compression_band") -> dict:
    """One grid of one of demos/compression_band.py's stored runs."""
    return demo(stored)["grids"][grid]


def band_at(entry: dict, u: str, key: str, fmt: str) -> str:
    """A quantity of the band at top displacement ``u``, or '-' where the run stopped
    before it."""
    band = entry["band_at"].get(u)
    return "-" if band is None else format(band[key], fmt)


def opt(value, fmt: str) -> str:
    """``value`` formatted, or '-' for None (the local model has no Kuhn-Tucker report)."""
    return "-" if value is None else format(value, fmt)


CBAND_ROWS = [
    ("reached (axial strain)", lambda e: f"{50 * e['reached_u']:.0f} %"
     + ("" if e["failure"] is None else " (stopped)")),
    ("platen force at 5 / 10 / 20 %", lambda e: " / ".join(
        "-" if e["force_at"][u] != e["force_at"][u] else f"{e['force_at'][u]:.3f}"
        for u in ("0.1", "0.2", "0.4"))),
    ("band width at 5 / 10 / 20 %", lambda e: " / ".join(
        band_at(e, u, "width", ".3f") for u in ("0.1", "0.2", "0.4"))),
    ("band angle at 5 / 20 % (degrees)", lambda e: " / ".join(
        band_at(e, u, "angle", ".0f") for u in ("0.1", "0.4"))),
    ("largest kappa at 20 %", lambda e: f"{e['kappa_max']:.2f}"),
    ("sub-steps past the peak; Newton iterations, median",
     lambda e: f"{e['substeps_past_peak']}; {e['median_iterations_past_peak']:g}"),
    ("Newton order, fixed plastic set: median (least; passes)",
     lambda e: "-" if e["median_observed_order"] is None else
     f"{e['median_observed_order']:.2f} ({e['min_observed_order']:.2f}; {e['order_sub_steps']})"),
    ("Newton order, every pass: median (least; passes)",
     lambda e: f"{e['median_observed_order_every_pass']:.2f} "
     f"({e['min_observed_order_every_pass']:.2f}; {e['order_every_pass_sub_steps']})"),
    ("round-off floor of the merit", lambda e: sci(e["round_off_floor"])),
    ("Kuhn-Tucker: largest f / sigma_y, not flowed", lambda e: opt(e["max_yield_elastic"], ".1e")),
    ("largest abs(f) / sigma_y, flowed", lambda e: opt(e["max_consistency"], ".1e")),
    ("floored points, most in a step", lambda e: opt(e["max_floored_points"], ".0f")),
    ("run time (2 shared cores, loaded)", lambda e: f"{e['time_s']:.0f} s"),
]


def gradient_grids() -> list[str]:
    """The gradient grids of the stored w = 0.2 compression run."""
    return [g for g in CBAND_GRIDS["compression_band"] if g.startswith("gradient")]


def pooled_fixed_set_orders() -> list[float]:
    """The Newton orders of the fixed-set passes of every gradient grid of the stored w = 0.2
    compression run, recomputed here from the stored merits and status changes: per grid the
    floor is the median last merit; a pass counts its last three consecutive, decreasing
    merits above 100 x the floor when no point changed status at the last two of them."""
    orders = []
    for g in gradient_grids():
        passes = cband(g)["passes_past_peak"]
        floor = float(np.median([q["merit"][-1] for q in passes]))
        for q in passes:
            m, changes = q["merit"], q["changes"]
            big = [k for k in range(1, len(m)) if m[k] > 100.0 * floor]
            if len(big) < 3:
                continue
            a, b, c = big[-3:]
            if (b, c) == (a + 1, a + 2) and m[a] > m[b] > m[c] and not changes[b] \
                    and not changes[c]:
                orders.append(math.log(m[c] / m[b]) / math.log(m[b] / m[a]))
    return orders


def weak_square_grids() -> list[str]:
    """The gradient grids of the stored w = 0.2 run whose band at 5 % starts at the weak
    square (inclined at 30-60 degrees; the others form crossing bands first)."""
    return [g for g in CBAND_GRIDS["compression_band"] if g.startswith("gradient")
            and 30.0 < cband(g)["band_at"]["0.1"]["angle"] < 60.0]


def weak_square_fit(quantity) -> dict:
    """demos/compression_band.py's fit q0 + C h^p over :func:`weak_square_grids` of
    ``quantity(entry)``."""
    from demos import compression_band as cb

    grids = weak_square_grids()
    h = np.array([1.0 / cband(g)["cells"] for g in grids])
    return cb.fit(h, np.array([quantity(cband(g)) for g in grids]))


def listing(values, fmt: str) -> str:
    """'a, b, c' of the values formatted."""
    return ", ".join(format(v, fmt) for v in values)


def cband_row(label: str, cell, stored: str = "compression_band") -> str:
    """A row of a table of docs/gradient_plasticity.md 7: ``cell(entry)`` per grid."""
    return f"| {label} | " + " | ".join(cell(cband(g, stored))
                                       for g in CBAND_GRIDS[stored]) + " |"


PUNCH_GRIDS = ["B_over_h_8", "B_over_h_12", "B_over_h_16"]


def punch(grid: str, stored: str = "footing_band") -> dict:
    """One grid of demos/footing_band.py's stored run (``footing_band_fbar``: with F-bar),
    with its perfectly plastic reference (``reference``) and the gradient model's w / h
    (``w_over_h``)."""
    data = demo(stored)
    entry = dict(data["grids"][grid])
    entry["reference"] = data["perfectly_plastic"][grid]
    entry["w_over_h"] = data["gradient_width_over_B"] * entry["cells_per_B"]
    return entry


PUNCH_ROWS = [
    ("points", lambda e: f"{e['points']}"),
    ("w / h", lambda e: f"{e['w_over_h']:.1f}"),
    ("peak q / c_u (at penetration / B)", lambda e: f"{e['peak_q_over_cu']:.2f} "
     f"({e['peak_at_penetration_over_B']:g})"),
    ("peak / (2 + pi)", lambda e: f"{e['peak_over_prandtl']:.3f}"),
    ("perfectly plastic soil, same grid: q / c_u at the peak's penetration",
     lambda e: f"{e['perfectly_plastic_at_peak_q_over_cu']:.2f}"),
    ("its q at 0.02 B / (2 + pi) c_u (locking, a lower bound)",
     lambda e: f"{e['reference']['locking_factor']:.3f}"),
    ("smallest q / c_u after the peak (at penetration / B)",
     lambda e: f"{e['min_after_peak_q_over_cu']:.2f} "
     f"({e['min_after_peak_at_penetration_over_B']:g})"),
    ("q / c_u at the end (penetration / B reached)", lambda e: f"{e['residual_q_over_cu']:.2f} "
     f"({e['reached_penetration_over_B']:g})"),
    ("highest point at the end / B (the surface started at 0)",
     lambda e: f"{e['heave_over_B']:.3f}"),
    ("largest kappa at the end", lambda e: f"{e['kappa_max']:.2f}"),
    ("sub-steps; Newton iterations per sub-step, median (most)",
     lambda e: f"{e['substeps']}; {e['median_newton_iterations_per_substep']:g} "
     f"({e['max_newton_iterations_per_substep']})"),
    ("Kuhn-Tucker: largest f / sigma_y, not flowed", lambda e: sci(e["max_yield_elastic"])),
    ("largest abs(f) / sigma_y, flowed", lambda e: sci(e["max_consistency"])),
    ("smallest Delta kappa", lambda e: sci(e["min_increment"])),
    ("micro-force balance (relative), largest", lambda e: sci(e["max_balance"])),
    ("floored points, most in a step", lambda e: f"{e['floored_points']}"),
    ("run time, softening (perfectly plastic to 0.02 B)",
     lambda e: f"{e['time_s']:.0f} s ({e['reference']['time_s']:.0f} s)"),
]


def first_peak(e: dict) -> str:
    """The largest q / c_u up to 0.05 B of a footing_band run, with where: '4.70 (0.01)'."""
    pen = np.array(e["curve"]["penetration_over_B"])
    q = np.array(e["curve"]["q_over_cu"])
    early = pen <= 0.05
    i = int(np.argmax(q[early]))
    return f"{q[early][i]:.2f} ({pen[early][i]:g})"


#: the rows of docs/gradient_plasticity.md 9's table of the study with F-bar over cells
FBAR_PUNCH_ROWS = [
    ("first peak q / c_u (at penetration / B)", first_peak),
    ("perfectly plastic soil, same grid: its q at 0.02 B / (2 + pi) c_u",
     lambda e: f"{e['reference']['locking_factor']:.3f}"),
    ("largest q / c_u (at penetration / B)", lambda e: f"{e['peak_q_over_cu']:.2f} "
     f"({e['peak_at_penetration_over_B']:g})"),
    ("q / c_u at the end (penetration / B reached)", lambda e: f"{e['residual_q_over_cu']:.2f} "
     f"({e['reached_penetration_over_B']:g})"),
    ("highest point at the end / B", lambda e: f"{e['heave_over_B']:.3f}"),
    ("sub-steps; Newton iterations per sub-step, median (most)",
     lambda e: f"{e['substeps']}; {e['median_newton_iterations_per_substep']:g} "
     f"({e['max_newton_iterations_per_substep']})"),
    ("Kuhn-Tucker: largest f / sigma_y, not flowed; largest abs(f) / sigma_y, flowed",
     lambda e: f"{sci(e['max_yield_elastic'])}; {sci(e['max_consistency'])}"),
    ("run time, softening (perfectly plastic to 0.02 B)",
     lambda e: f"{e['time_s']:.0f} s ({e['reference']['time_s']:.0f} s)"),
]


def punch_range(key: str, reference: bool = False) -> str:
    """'lo-hi' of a number over the footing_band grids (of the perfectly plastic reference
    with ``reference``)."""
    values = [(punch(g)["reference"] if reference else punch(g))[key] for g in PUNCH_GRIDS]
    return f"{min(values):.2f}-{max(values):.2f}"


def punch_row(label: str, cell, stored: str = "footing_band") -> str:
    """A row of docs/gradient_plasticity.md 9's tables: ``cell(entry)`` per grid."""
    return f"| {label} | " + " | ".join(cell(punch(g, stored)) for g in PUNCH_GRIDS) + " |"


def flow() -> dict:
    return demo("cut_flow")


def flow_stage_row(k: int) -> str:
    x = flow()["stages"][k]
    return (f"| {x['crest_settlement']:.3f} H | {x['N_flow']:.3f} | "
            f"{x['N_frozen_same_threshold']:.3f} | {percent(x['flow_vs_frozen'])} | "
            f"{x['N_frozen_default_threshold']:.3f} | {percent(x['frozen_vs_linear_plateau'])} |")


def dp_update_row(case: str, n: str) -> str:
    """The row of docs/performance.md 4c's Drucker-Prager table of one case and size."""
    row = load("benchmarks/results/material_update_dp.json")["results"][case][n]
    label = {"small_dp_2d": "small strain DP, plane strain", "small_dp_3d": "small strain DP, 3D"}
    return (f"| {label[case]} | 1e{len(n) - 1} | {row['numpy']['wall_us_per_point']:.2f} | "
            f"{row['compiled_1']['wall_us_per_point']:.2f} | "
            f"{row['speedup']['compiled_1']:.1f}x |")


MATERIAL_LABELS = {"small_vm_2d": "small strain VM, plane strain", "small_vm_3d":
                   "small strain VM, 3D", "hencky_vm_2d": "Hencky + VM, plane strain (9 nodes)",
                   "hencky_vm_3d": "Hencky + VM, 3D (27 nodes)"}


#: the four stored runs of benchmarks/material_update.py (two with the allocator's defaults,
#: two with freed memory kept)
MATERIAL_RUNS = ("material_update", "material_update_run2", "material_update_keep_freed",
                 "material_update_keep_freed_run2")


def material_update(name: str, case: str, n: str) -> dict:
    """One case and size of a stored benchmarks/material_update.py run."""
    return load(f"benchmarks/results/{name}.json")["results"][case][n]


def material_row(case: str, n: str) -> str:
    """The row of docs/performance.md 4c's von Mises table of one case and size: run 1 with
    the allocator's defaults, run 2's one-thread time, and the two runs with freed memory
    kept."""
    r = material_update("material_update", case, n)
    r2 = material_update("material_update_run2", case, n)
    k = [material_update(name, case, n)["compiled_1"]["wall_us_per_point"]
         for name in ("material_update_keep_freed", "material_update_keep_freed_run2")]
    two = r["compiled_2"]
    used = " (1 used)" if two["threads_used"] == 1 else ""
    label = MATERIAL_LABELS[case] if n == "10000" else ""
    return (f"| {label} | 1e{len(n) - 1} | {r['numpy']['wall_us_per_point']:.2f} | "
            f"{r['compiled_1']['wall_us_per_point']:.2f} / "
            f"{r2['compiled_1']['wall_us_per_point']:.2f} | "
            f"{two['wall_us_per_point']:.2f}{used} | {k[0]:.2f} / {k[1]:.2f} | "
            f"{r['speedup']['compiled_1']:.1f}x |")


def material_range(cases, sizes, key: str = "compiled_1") -> tuple[float, float]:
    """The smallest and largest one-thread time (us per point; or ``two_threads_over_one``)
    of ``cases`` at ``sizes`` over the four stored runs of benchmarks/material_update.py."""
    cases = (cases,) if isinstance(cases, str) else cases
    values = []
    for name in MATERIAL_RUNS:
        for case in cases:
            for n in sizes:
                row = material_update(name, case, n)
                values.append(row[key] if key == "two_threads_over_one"
                              else row[key]["wall_us_per_point"])
    return min(values), max(values)


def hencky_3d_range() -> tuple[float, float, float]:
    """The smallest and largest one-thread time of the 3D Hencky update over the four stored
    runs and sizes, and the largest over sizes of each size's best (us per point)."""
    by_size = {n: [material_update(name, "hencky_vm_3d", n)["compiled_1"]["wall_us_per_point"]
                   for name in MATERIAL_RUNS] for n in ("10000", "100000", "1000000")}
    values = [v for vs in by_size.values() for v in vs]
    return min(values), max(values), max(min(vs) for vs in by_size.values())


def empty_cells_column(case: str, key: str) -> str:
    return sci(load("benchmarks/results/empty_cells.json")[f"column_E2e4_{case}"][key], 7)


#: (page, the text it must contain, built from the stored value)
CLAIMS = [
    ("README.md", lambda: "{:.2f}x (MPM) and {:.2f}x (uGIMP) at 1e6 2D points, {:.2f}x and "
     "{:.2f}x at 262 144 3D points".format(*[elastic_step(dim, s)["ratio"]["step"]
                                             for dim in (2, 3) for s in ("mpm", "ugimp")])),
    ("README.md", lambda: "as `gimpx run` does: {:.2f}x, {:.2f}x,\n  {:.2f}x and {:.2f}x".format(
        *[elastic_step(dim, s, "elastic_step_vs_dolfinx_keep_freed")["ratio"]["step"]
          for dim in (2, 3) for s in ("mpm", "ugimp")])),
    ("README.md", lambda: "measured later at revision "
     f"{load('benchmarks/results/elastic_step_vs_dolfinx.json')['gimpx_revision']}"),
    ("README.md", lambda: f"{throughput(2, 'ugimp')['per_iteration_ratio']:.3f}x for uGIMP's"),
    ("README.md", lambda: f"{throughput(2, 'mpm')['per_iteration_ratio']:.3f}x DOLFINx's own"),
    ("README.md", lambda: f"{throughput(2, 'mpm')['pattern_ratio']:.0f}x DOLFINx's for MPM"),
    ("README.md", lambda: f"{throughput(2, 'ugimp')['pattern_ratio']:.0f}x DOLFINx's for uGIMP"),
    ("README.md", lambda: load("benchmarks/results/throughput_vs_dolfinx.json")["gimpx_revision"]
     .split("+")[0]),
    ("docs/performance.md", lambda: f"{throughput(2, 'ugimp')['per_iteration_ratio']:.3f}x in "
     "the file"),
    ("docs/performance.md", lambda: f"**{throughput(2, 'ugimp')['per_iteration_ratio']:.2f}x**"),
    ("docs/performance.md", lambda: f"{throughput(2, 'ugimp')['per_iteration_fused_ratio']:.2f}x"),
    ("docs/plasticity.md", lambda: f"| {footing('ugimp_1x1_n8')['peak_q_over_c_u']:.3f} | "
     f"{percent(footing('ugimp_1x1_n8')['error'])} |"),
    ("docs/plasticity.md", lambda: f"| {footing('ugimp_1x1_n4')['peak_q_over_c_u']:.3f} | "
     f"{percent(footing('ugimp_1x1_n4')['error'])} |"),
    ("docs/plasticity.md", lambda: f"| {footing('ugimp_1x1_n2')['peak_q_over_c_u']:.3f} | "
     f"{percent(footing('ugimp_1x1_n2')['error'])} |"),
    ("docs/demos.md", lambda: f"{100 * footing('ugimp_1x1_n8')['error']:+.1f}% at h = B/16"),
    ("docs/theory.md", lambda: f"{100 * footing('ugimp_1x1_n8')['error']:+.1f}% (1 point per "
     "cell)"),
    ("docs/hard_cases.md", lambda: f"| B/16 | {percent(footing('ugimp_1x1_n8')['error'])} |"),
    ("docs/finite_strain.md", lambda: "**" + tip("cpgimp, 4 cells/t, ghost penalty") + "**"),
    ("docs/finite_strain.md", lambda: "**" + tip("cpgimp, 8 cells/t, ghost penalty") + "**"),
    ("docs/finite_strain.md", lambda: "**" + tip("cpgimp, 4 cells/t", sep=", ", unit="") + "**"),
    # the cantilever, as docs/hard_cases.md and docs/theory.md round it
    ("docs/hard_cases.md", lambda: "tip errors "
     + tip_rounded("cpgimp, 8 cells/t, ghost penalty", "/") + " at PL^2/EI = 10"),
    ("docs/theory.md", lambda: "tip errors "
     + tip_rounded("cpgimp, 4 cells/t, ghost penalty", " / ")
     + " (4 cells through t, ghost penalty)"),
    # the columns
    ("docs/demos.md", lambda: f"error {sci(demo('column_2d')['error'])} of rho g l0; "
     f"{ {1: 'one'}.get(max(demo('column_2d')['iterations'])) } Newton iteration per step"),
    ("docs/demos.md", lambda: f"error h/(4 l0) ({one(column_1d('error')[0::5], '.4f')} on 5 cells "
     f"to {one(column_1d('error')[4::5], '.4f')} on 80), order {one(column_1d('order'), '.2f')} "
     "for MPM and uGIMP alike"),
    ("docs/demos.md", lambda: f"error {demo('column_3d')['error']:.4f} against h/(4 l0) = 0.025"),
    ("docs/theory.md", lambda: f"error {one(column_1d('error')[1::5], '.4f')} = h/(4 l0) (1D, one "
     f"step); {demo('column_3d')['error']:.4f} (3D, 2 steps)"),
    # cell crossing
    ("docs/demos.md", lambda: "settles by "
     f"{100 * crossing('cpgimp')['cells_40']['top_settlement_over_l0']:.1f}% over 20 load steps"),
    ("docs/demos.md", lambda: f"error stays at {span(crossing('mpm')['error'], '.2f')} under "
     "refinement"),
    ("docs/demos.md", lambda: f"near 1e-2 ({span(crossing('ugimp')['error'], '.3f')}:"),
    ("docs/demos.md", lambda: "cpGIMP converges at order "
     f"{span(crossing('cpgimp')['order'], '.1f')} (`docs/results/mpm_vs_gimp.json`)"),
    ("docs/hard_cases.md", lambda: "settles by "
     f"{100 * crossing('cpgimp')['cells_40']['top_settlement_over_l0']:.1f}% over 20 steps"),
    ("docs/hard_cases.md", lambda: "(normalised by rho g l0): " + ", ".join(
        f"{name} {crossing(s)['cells_40']['mean_jump']:.2g}"
        for s, name in (("mpm", "MPM"), ("ugimp", "uGIMP"), ("cpgimp", "cpGIMP")))),
    ("docs/hard_cases.md", lambda: "the largest deviation: " + ", ".join(
        f"{crossing(s)['cells_40']['max_deviation']:.2g}" for s in ("mpm", "ugimp", "cpgimp"))),
    ("docs/hard_cases.md", lambda: f"({span(crossing('mpm')['error'], '.2f')} on 10 to 80 cells); "
     f"cpGIMP converges at order {span(crossing('cpgimp')['order'], '.1f')}"),
    ("docs/theory.md", lambda: f"MPM {span(crossing('mpm')['error'], '.2f')} (no convergence), "
     f"cpGIMP order {span(crossing('cpgimp')['order'], '.1f')}"),
    # the custom material
    ("docs/demos.md", lambda: f"({span(demo('custom_material')['iterations'], 'd')} iterations per "
     f"step, observed order {span(demo('custom_material')['newton_rates'], '.2f')})"),
    # the large-strain column
    ("docs/demos.md", lambda: "settling by "
     f"{100 * demo('large_strain_column')['settlement_ratio']:.2f}% of its height"),
    *[("docs/finite_strain.md", lambda s=s, k=k: large_strain_row(s, k))
      for s in ("mpm", "ugimp", "cpgimp") for k in range(4)],
    ("docs/finite_strain.md", lambda: "converges in "
     f"{span([v for its in large_strain('newton_iterations') for v in its], 'd')} iterations with "
     "an observed order of at least "
     f"{math.floor(100 * min(large_strain('min_newton_rate'))) / 100:.2f}"),
    # the compression block
    *[("docs/plasticity.md", lambda row=row, cells=cells: f"| {row} | " + " | ".join(
        " / ".join(sci(block(run)[key] if i is None else block(run)[key][i], d)
                   for key, i, d in cell)
        for run, cell in zip(("mpm", "ugimp"), cells, strict=True)) + " |")
      for row, cells in (
          ("ε̄_p at (1 - 1e-7) δ_y / at (1 + 1e-7) δ_y",
           [[("first_yield_bracket", 0, 1), ("first_yield_bracket", 1, 2)]] * 2),
          ("first-yield stress, reaction / W", [[("first_yield_reaction_error", None, 2)]] * 2),
          ("first-yield stress, particles", [[("first_yield_particle_error", None, 1)]] * 2),
          ("first-yield displacement (elastic step, σ_eq → σ_y)",
           [[("first_yield_displacement_error", None, 1)]] * 2),
          ("limit at 40 δ_y, reaction / W", [[("limit_reaction_error", None, 2)]] * 2),
          ("limit at 40 δ_y, particles (volume mean)", [[("limit_particle_error", None, 1)]] * 2),
          ("spread of the particle σ_yy at 40 δ_y (max - min)/limit",
           [[("limit_particle_spread", None, 1)], [("limit_particle_spread", None, 2)]]))],
    ("docs/plasticity.md", lambda: "| hardening H = E/10, slope after 30 δ_y, particles / "
     f"reaction | {sci(demo('compression_block')['hardening']['slope_particles_error'], 1)} / "
     f"{sci(demo('compression_block')['hardening']['slope_reaction_error'], 2)} | |"),
    ("docs/plasticity.md", lambda: "| 1D bar, plastic slope E H/(E + H) | "
     f"{sci(demo('compression_block')['bar_hardening']['slope_error'], 2)} | |"),
    ("docs/plasticity.md", lambda: "the particle error is " + ", ".join(
        f"{one([sci(block(r)['limit_approach_particles'][k]) for r in ('mpm', 'ugimp')], 's')} "
        f"at {k} δ_y" for k in ("2", "8", "16")) + " (MPM and uGIMP alike)"),
    ("docs/plasticity.md", lambda: "reaction / W low by "
     f"{sci(-block('mpm_E1e3')['first_yield_reaction_error'])} (first yield) and "
     f"{sci(-block('mpm_E1e3')['limit_reaction_error'])} (limit)"),
    ("docs/plasticity.md", lambda: "MPM particle stresses still exact ("
     + sci(max(abs(block("mpm_E1e3")[k])
               for k in ("first_yield_particle_error", "limit_particle_error")), 1)),
    ("docs/plasticity.md", lambda: "uGIMP particle stresses spread by "
     f"{100 * block('ugimp_E1e3')['limit_particle_spread']:.0f} % at 40 δ_y"),
    ("docs/plasticity.md", lambda: "increment is applied, left out): " + ", ".join(
        sci(r) for r in block("ugimp")["first_plastic_step"]["residuals"])
     + f", observed order (`gimpx.solver.convergence_rate`) "
     f"{block_rate(block('ugimp')['first_plastic_step']['residuals']):.1f}"),
    ("docs/plasticity.md", lambda: "over all plastic steps of the block "
     f"{one([v for r in ('mpm', 'ugimp') for v in block(r)['newton_rate_range']], '.2f')} (MPM and"
     f" uGIMP at σ_y/E = 1e-8), {span(block('ugimp_E1e3')['newton_rate_range'], '.2f')} (uGIMP "
     "at σ_y/E = 1e-3)"),
    # the vertical cut
    *[("docs/plasticity.md", lambda run=run: slope_row(run)) for run in SLOPE_RUNS],
    ("docs/plasticity.md", lambda: f"({cut('small_n10')['collapse']:.3f} → "
     f"{cut('small_n20')['collapse']:.3f}) towards the bracket"),
    ("docs/plasticity.md", lambda: "the finite-strain run adds little "
     f"({percent(cut('finite_n20')['collapse'] / cut('small_n20')['collapse'] - 1)}, the geometry"),
    ("docs/plasticity.md", lambda: "stays small (below 1 % of H)" if max(
        cut(r)["max_displacement_over_H"] for r in SLOPE_RUNS) < 0.01 else "larger than 1 %"),
    ("docs/demos.md", lambda: f"gamma H / c_u = {cut('small_n20')['collapse']:.3f} (h = H/20, "
     "small strain)"),
    # the local softening bar
    *[("docs/plasticity.md", lambda c=c: local_bar_row(c)) for c in LOCAL_GRIDS_1D],
    ("docs/plasticity.md", lambda: "| 65 | snap-back (closed form "
     f"+{local_bar('65')['slope_exact'] / demo('softening_bar_local')['E']:.1f} E) | | stops at "
     "the peak |" if local_bar("65")["failure"] else "65 did not stop"),
    ("docs/plasticity.md", lambda: "changes by a factor "
     f"{local_bar('33')['slope'] / local_bar('5')['slope']:.0f} between 5 and 33 cells"),
    ("docs/plasticity.md", lambda: "Exactly two points (one cell) are plastic on every grid"
     if {local_bar(c)["plastic_points"] for c in LOCAL_GRIDS_1D} == {2} else "not two points"),
    ("docs/plasticity.md", lambda: "over the closed form "
     f"({span([100 * v for v in local_bar_excess()], '.1f')} %)"),
    ("docs/plasticity.md", lambda: "the plastic strain in the zone "
     f"({100 * max(local_bar(c)['max_eq_plastic_strain'] for c in LOCAL_GRIDS_1D):.2f} %)"),
    # the gradient softening bar
    ("docs/gradient_plasticity.md", lambda: "| **curve error / sigma_y_weak** | "
     + bar_percent("gradient")),
    ("docs/gradient_plasticity.md", lambda: "| observed order | | " + " | ".join(
        f"{v:.2f}" for v in demo("softening_bar")["curve_error_orders"]) + " |"),
    ("docs/gradient_plasticity.md", lambda: "| profile error | "
     + bar_percent("gradient", "profile_error")),
    ("docs/gradient_plasticity.md", lambda: "| post-peak slope (exact "
     f"{demo('softening_bar')['exact_post_peak_slope']:.2f}) | "
     + bar_row("gradient", "post_peak_slope", lambda v: f"{v:.2f}")),
    ("docs/gradient_plasticity.md", lambda: "| the zone responds as if W wide (exact "
     f"{demo('softening_bar')['effective_width']:.3f}) | "
     + bar_row("gradient", "effective_width", lambda v: f"{v:.3f}")),
    ("docs/gradient_plasticity.md", lambda: "| plastic zone (kappa > 0; exact 2a = "
     f"{demo('softening_bar')['zone_width_exact']:.3g}) | "
     + bar_row("gradient", "zone_width", lambda v: f"{v:.3f}")),
    ("docs/gradient_plasticity.md", lambda: "| weak zone shifted by "
     f"{demo('softening_bar')['offset']:g}: curve error / sigma_y_weak | "
     + bar_percent("gradient_offset")),
    ("docs/gradient_plasticity.md", lambda: "| its profile error | "
     + bar_percent("gradient_offset", "profile_error")),
    ("docs/gradient_plasticity.md", lambda: "| moving points: curve error / sigma_y_weak | "
     + bar_percent("gradient_moving")),
    ("docs/gradient_plasticity.md", lambda: "| local, one-cell zone: 1/(L/E + h/H) | " + " | ".join(
        f"+{v:.0f}" for v in demo("softening_bar")["one_cell_slope"]) + " |"),
    ("docs/gradient_plasticity.md", lambda: "falls at orders " + ", ".join(
        f"{v:.1f}" for v in demo("softening_bar")["curve_error_orders"]) + " to "
     f"{fixed(100 * bar('gradient', 'curve_error_over_sigma_y_weak')[-1])} % of sigma_y_weak"),
    ("docs/gradient_plasticity.md", lambda: "(order "
     f"{span(demo('softening_bar')['profile_error_orders'], '.1f')})"),
    ("docs/gradient_plasticity.md", lambda: "the force changes by at most "
     f"{bar_effect('gradient_offset_effect')} (the 4 grids); the profile"),
    ("docs/gradient_plasticity.md", lambda: "force changes by at most "
     f"{bar_effect('gradient_perturbed_effect')} (the 4 grids). The local"),
    ("docs/gradient_plasticity.md", lambda: "differs from the fixed one by "
     f"{bar_effect('gradient_moving_effect')} in the force (the 4 grids)"),
    ("docs/gradient_plasticity.md", lambda: "the measured zone width ("
     + ", ".join(f"{v:g}" for v in bar("gradient_moving", "zone_width")[2:])
     + " on 160 and 320 cells instead of 1)"),
    ("docs/gradient_plasticity.md", lambda: "where kappa did not grow is "
     f"{bar_kuhn_tucker('max_yield_elastic', max)}, the smallest Delta kappa is "
     f"{bar_kuhn_tucker('min_increment', min)} and the largest abs(f) / sigma_y where it grew is "
     f"{bar_kuhn_tucker('max_consistency', max)}; the micro-force balance converges to "
     f"{bar_kuhn_tucker('max_balance', max)}"),
    ("docs/gradient_plasticity.md", lambda: one([
        f"(step {f['step']}, u = {f['u']:g}) on all 4 grids"
        for f in bar("local_perturbed", "failure")], "s")),
    ("docs/gradient_plasticity.md", lambda: "All "
     f"{sum(len(m) for m in demo('softening_bar')['models'].values())} runs take "
     f"{demo('softening_bar')['time_s']:.0f} s"),
    ("docs/gradient_plasticity.md", lambda: "takes at most "
     f"{max(v for m in demo('softening_bar')['models'] for v in bar(m, 'max_newton_iterations'))}"
     " iterations"),
    ("docs/demos.md", lambda: "error falls from "
     f"{fixed(100 * bar('gradient', 'curve_error_over_sigma_y_weak')[0])} % to "
     f"{fixed(100 * bar('gradient', 'curve_error_over_sigma_y_weak')[-1])} % of sigma_y_weak"),
    ("docs/theory.md", lambda: "curve error "
     + " / ".join(fixed(100 * v) for v in bar("gradient", "curve_error_over_sigma_y_weak"))
     + " % of sigma_y_weak"),
    # the platen of particles (demos.md)
    ("docs/demos.md", lambda: "the platen force is within "
     f"{100 * platen('10')['force_error_max']:.1f} % of it at every step (median "
     f"{100 * platen('10')['force_error_median']:.2f} %, "
     f"{100 * platen('10')['force_error_last']:.1f} % at the end"),
    ("docs/demos.md", lambda: f"within {100 * platen('20')['force_error_max']:.2f} % "
     f"({100 * platen('20')['force_error_last']:.3f} % at the end)"),
    ("docs/demos.md", lambda: f"loses {100 * short_push('grid_plane'):.0f} % of the force (the "
     f"particles' platen: within {100 * short_push('particles'):.1f} %)"),
    # the footing of particles (B-bar, then F-bar at finite strain)
    ("docs/demos.md", lambda: "reaches "
     f"{penetration('footing_penetration', 'rough')['reached_penetration_over_B']:.3f} B with q "
     f"between {penetration('footing_penetration', 'rough')['q_over_cu_min']:.2f} and "
     f"{penetration('footing_penetration', 'rough')['q_over_cu_max']:.2f} c_u"),
    ("docs/demos.md", lambda: "the smooth one "
     f"{penetration('footing_penetration', 'smooth')['reached_penetration_over_B']:.3f} B, "
     f"with q rising to {penetration('footing_penetration', 'smooth')['q_over_cu_max']:.2f}"),
    ("docs/demos.md", lambda: "(rough "
     f"{penetration('footing_penetration_fbar', 'rough_4')['q_over_cu_first_step']:.2f} "
     f"against {penetration('footing_penetration', 'rough')['q_over_cu_first_step']:.2f} c_u, "
     f"smooth {penetration('footing_penetration_fbar', 'smooth_4')['q_over_cu_first_step']:.2f}"
     f" against {penetration('footing_penetration', 'smooth')['q_over_cu_first_step']:.2f} at "
     "h = B/8)"),
    ("docs/demos.md", lambda: "but all four runs " + fbar_stops()),
    ("docs/demos.md", lambda: "on h = B/4 the rough footing "
     + cell_footing("footing_penetration_cell", "rough_2") + " iterations)"),
    ("docs/demos.md", lambda: "and on h = B/8 the smooth one reaches "
     f"{penetration('footing_penetration_cell', 'smooth_4')['reached_penetration_over_B']:.3g}"
     f" B ({second_half('footing_penetration_cell', 'smooth_4')} c_u over the second half, q "
     "rising at first as its particles spread, "
     f"{penetration('footing_penetration_cell', 'smooth_4')['cuts_total']} cuts)"),
    ("docs/demos.md", lambda: "while the rough one stops at "
     f"{penetration('footing_penetration_cell', 'rough_4')['reached_penetration_over_B']:.2f}"
     f" B (q {penetration('footing_penetration_cell', 'rough_4')['q_over_cu_min']:.2f}-"
     f"{penetration('footing_penetration_cell', 'rough_4')['q_over_cu_max']:.2f} c_u), where "
     f"the converged state is {start_imbalance_percent('footing_penetration_cell', 'rough_4')}"
     " out of balance"),
    ("docs/demos.md", lambda: "on h = B/12 (375 steps) the rough footing reaches "
     f"{finer()['reached_penetration_over_B']:.3f} B with q between "
     f"{finer()['q_over_cu_min']:.2f} and {finer()['q_over_cu_max']:.2f} c_u "
     f"({finer()['q_over_cu_second_half_min']:.2f}-{finer()['q_over_cu_second_half_max']:.2f}"
     f" over the second half, {finer()['cuts_total']} cuts, median "
     f"{finer()['newton_iterations_median']:.0f} Newton iterations, "
     f"{finer()['time_s']:.0f} s)"),
    ("docs/demos.md", lambda: "block 3.5 B deep (`--depth 3.5`) the rough footing reaches "
     f"{deep()['reached_penetration_over_B']:.3g} B on h = B/12 with q between "
     f"{deep()['q_over_cu_min']:.2f} and {deep()['q_over_cu_max']:.2f} c_u "
     f"({deep()['q_over_cu_second_half_min']:.2f}-{deep()['q_over_cu_second_half_max']:.2f}"
     f" over the second half, {deep()['cuts_total']} cuts, median "
     f"{deep()['newton_iterations_median']:.0f} Newton iterations, {deep()['time_s']:.0f} s;"),
    ("docs/demos.md", lambda: "the smooth footing reaches "
     f"{deep('smooth')['reached_penetration_over_B']:.3g} B on h = B/8 there, its q rising to "
     f"{deep('smooth')['q_over_cu_max']:.2f} c_u"),
    ("docs/demos.md", lambda: "on h = B/8 the rough footing reaches "
     f"{fine('rough_4')['reached_penetration_over_B']:.3g} B with q between "
     f"{fine('rough_4')['q_over_cu_min']:.2f} and {fine('rough_4')['q_over_cu_max']:.2f} c_u "
     f"({second_half('footing_penetration_cell_3x3', 'rough_4')} over the second half, "
     f"{fine('rough_4')['cuts_total']} cuts, median "
     f"{fine('rough_4')['newton_iterations_median']:.0f} Newton iterations, "
     f"{fine('rough_4')['time_s']:.0f} s) and the smooth one "
     f"{fine('smooth_4')['reached_penetration_over_B']:.3g} B"),
    # the shear band
    *[("docs/gradient_plasticity.md", lambda label=label, cell=cell: band_row(label, cell))
      for label, cell in BAND_ROWS],
    # the von Mises material update, numpy against compiled (performance.md 4c)
    *[("docs/performance.md", lambda case=case, n=n: material_row(case, n))
      for case in MATERIAL_LABELS for n in ("10000", "100000", "1000000")],
    ("docs/performance.md", lambda: "| plane strain {:.2f}-{:.2f} us; 3D {:.2f}-{:.2f} us, each "
     "size's best at most {:.2f} us |".format(
         *material_range("hencky_vm_2d", ("10000", "100000", "1000000")),
         *hencky_3d_range())),
    ("docs/performance.md", lambda: "A second thread gave {:.2f}-{:.2f}x at 1e5 and 1e6 points "
     "in 3D in these runs".format(*material_range("hencky_vm_3d", ("100000", "1000000"),
                                                  "two_threads_over_one"))),
    ("docs/performance.md", lambda: "memory-bound at 1e6 points ({:.2f}-{:.2f} us per point".format(
        *material_range(("small_vm_2d", "small_vm_3d"), ("1000000",)))),
    ("docs/performance.md", lambda: "met in plane strain ({:.2f}-{:.2f} us in every\nrun)".format(
        *material_range("hencky_vm_2d", ("10000", "100000", "1000000")))),
    ("docs/performance.md", lambda: "3D Hencky update took {:.2f}-{:.2f} us per point on one "
     "thread over the four runs, and each size's best is at most {:.2f} us".format(
         *hencky_3d_range())),
    # the Drucker-Prager return, numpy against compiled (performance.md 4c)
    *[("docs/performance.md", lambda case=case, n=n: dp_update_row(case, n))
      for case in ("small_dp_2d", "small_dp_3d") for n in ("10000", "100000", "1000000")],
    # one elastic load step against DOLFINx (performance.md 3b and 5)
    *[("docs/performance.md", lambda dim=dim, scheme=scheme: elastic_step_row(dim, scheme))
      for dim in (2, 3) for scheme in ("mpm", "ugimp")],
    *[("docs/performance.md", lambda dim=dim, scheme=scheme, runs=runs:
       elastic_step_change(dim, scheme, *runs))
      for dim in (2, 3) for scheme in ("mpm", "ugimp")
      for runs in (("elastic_step_vs_dolfinx_5bdb3b9", "elastic_step_vs_dolfinx_cea072c"),
                   ("elastic_step_vs_dolfinx_cea072c", "elastic_step_vs_dolfinx_f0b081e"),
                   ("elastic_step_vs_dolfinx_f0b081e", "elastic_step_vs_dolfinx"))],
    ("docs/performance.md", lambda: "`benchmarks/results/elastic_step_vs_dolfinx_cea072c.json`: "
     "{:.2f}x, {:.2f}x, {:.2f}x and {:.2f}x)".format(
         *[elastic_step(dim, s, "elastic_step_vs_dolfinx_cea072c")["ratio"]["step"]
           for dim in (2, 3) for s in ("mpm", "ugimp")])),
    ("docs/performance.md", lambda: "default" "s, as a library caller runs it: 3D\nMPM "
     f"{elastic_step(3, 'mpm')['ratio']['step']:.2f}x and uGIMP "
     f"{elastic_step(3, 'ugimp')['ratio']['step']:.2f}x, 2D MPM "
     f"{elastic_step(2, 'mpm')['ratio']['step']:.2f}x (its five processes "
     f"{min(elastic_step(2, 'mpm')['ratio_by_process']):.2f}-"
     f"{max(elastic_step(2, 'mpm')['ratio_by_process']):.2f}x) and 2D uGIMP "
     f"{elastic_step(2, 'ugimp')['ratio']['step']:.2f}x\nagainst 1.5x (its five processes "
     f"{min(elastic_step(2, 'ugimp')['ratio_by_process']):.2f}-"
     f"{max(elastic_step(2, 'ugimp')['ratio_by_process']):.2f}x: "
     + ["none", "one", "two", "three", "four", "five"][
         sum(r <= 1.5 for r in elastic_step(2, 'ugimp')['ratio_by_process'])]
     + " of them at or below 1.5x)"),
    ("docs/performance.md", lambda: "gimpx's pattern ("
     f"{elastic_step(2, 'mpm')['ratio']['pattern']:.1f}x / "
     f"{elastic_step(2, 'ugimp')['ratio']['pattern']:.1f}x\n`create_matrix`, MPM / uGIMP) and "
     "locate and weigh (together "
     f"{elastic_step(2, 'mpm')['ratio']['pattern_plus_stencil']:.1f}x / "
     f"{elastic_step(2, 'ugimp')['ratio']['pattern_plus_stencil']:.1f}x DOLFINx's"),
    ("docs/performance.md", lambda: "The matrix values cost "
     f"{elastic_step(2, 'mpm')['ratio']['matrix']:.2f}x / "
     f"{elastic_step(2, 'ugimp')['ratio']['matrix']:.2f}x DOLFINx's\nmatrix"),
    ("docs/performance.md", lambda: "(its 2D step "
     f"{elastic_step(2, 'ugimp', 'elastic_step_vs_dolfinx_f0b081e')['dolfinx_step']:.3f} -> "
     f"{elastic_step(2, 'ugimp')['dolfinx_step']:.3f} s, the same code)"),
    ("docs/performance.md", lambda: "`benchmarks/results/elastic_step_vs_dolfinx_f0b081e.json`: "
     + ", ".join(f"{elastic_step(d, s, 'elastic_step_vs_dolfinx_f0b081e')['ratio']['step']:.2f}x"
                 for d in (2, 3) for s in ("mpm", "ugimp")) + "),"),
    ("docs/performance.md", lambda: "2D uGIMP's locate and weigh fell from {:.3f} to {:.3f} s "
     "and 2D MPM's from {:.3f} to\n{:.3f} s".format(
         *[elastic_step(2, s, n)["gimpx"]["stencil"]["best"] for s in ("ugimp", "mpm")
           for n in ("elastic_step_vs_dolfinx_f0b081e", "elastic_step_vs_dolfinx")])),
    ("docs/performance.md", lambda: "The peak memory fell too (" + ", ".join(
        f"{elastic_step(d, s, 'elastic_step_vs_dolfinx_f0b081e')['peak_rss_mib']:.0f} -> "
        f"{elastic_step(d, s)['peak_rss_mib']:.0f}" for d in (2, 3)
        for s in ("mpm", "ugimp")) + " MiB"),
    ("docs/performance.md", lambda: "allocator's defaults (2D uGIMP {:.3f} s against {:.3f} s "
     "here)".format(elastic_step(2, "ugimp")["gimpx"]["stencil"]["best"],
                    elastic_step(2, "ugimp", "elastic_step_vs_dolfinx_keep_freed")["gimpx"][
                        "stencil"]["best"])),
    ("docs/performance.md", lambda: "holds only the pairs of the nodes each group weighs: "
     f"{elastic_step(2, 'ugimp')['gimpx_nnz'] / 1e6:.2f}e6 against DOLFINx's "
     f"{elastic_step(2, 'ugimp')['dolfinx_nnz'] / 1e6:.2f}e6"),
    ("docs/performance.md", lambda: "| " + ", ".join(
        f"{elastic_step(2, s)['ratio']['step']:.2f}x" for s in ("mpm", "ugimp"))
     + " (2D MPM, uGIMP); " + ", ".join(
        f"{elastic_step(3, s)['ratio']['step']:.2f}x" for s in ("mpm", "ugimp")) + " (3D);"),
    ("docs/performance.md", lambda: "the matrix values "
     f"{elastic_step(2, 'mpm')['ratio']['matrix']:.2f}x / "
     f"{elastic_step(2, 'ugimp')['ratio']['matrix']:.2f}x DOLFINx's matrix |"),
    ("docs/performance.md", lambda: "2D uGIMP: the pattern and locate-and-weigh (together "
     f"{elastic_step(2, 'ugimp')['ratio']['pattern_plus_stencil']:.1f}x DOLFINx's"),
    ("docs/performance.md", lambda: "| CSR (one process): " + ", ".join(
        f"{elastic_step(dim, s)['ratio']['pattern']:.1f}x" for dim in (2, 3)
        for s in ("mpm", "ugimp")) + " (2D MPM, 2D uGIMP, 3D MPM, 3D uGIMP; "),
    ("docs/design.md", lambda: "cost {:.2f}x / {:.2f}x and its\n  pattern {:.2f}x / {:.2f}x of "
     "what they did".format(*[elastic_step_gain(2, s, phase) for phase in ("matrix", "pattern")
                              for s in ("mpm", "ugimp")])),
    *[("docs/performance.md", lambda dim=dim, scheme=scheme: keep_freed_row(dim, scheme))
      for dim in (2, 3) for scheme in ("mpm", "ugimp")],
    ("docs/performance.md", lambda: "moved\nby {:.0f} to +{:.0f} %".format(
        *peak_memory_change())),
    ("docs/performance.md", lambda: "(1.35x against 1.5x): its\nlocate and weigh fell from "
     "{:.3f} to {:.3f} s and its material update from {:.3f} to {:.3f} s".format(
         *[elastic_step(2, "ugimp", name)["gimpx"][phase]["best"] for phase in
           ("stencil", "material")
           for name in ("elastic_step_vs_dolfinx_f0b081e",
                        "elastic_step_vs_dolfinx_keep_freed")])),
    ("docs/performance.md", lambda: "with freed memory kept, as `gimpx run` does: " + "; ".join(
        ", ".join("{:.2f}x".format(elastic_step(dim, s, "elastic_step_vs_dolfinx_keep_freed")[
            "ratio"]["step"]) for s in ("mpm", "ugimp")) for dim in (2, 3)) + " |"),
    ("docs/performance.md", lambda: "At 1e6 points a second thread gave {:.2f}-{:.2f}x on the "
     "stiffness".format(*threads_range("speedup_pair_stiffness", 1000000))),
    ("docs/performance.md", lambda: "and {:.2f}-{:.2f}x on the\nresidual; at 250 000 points "
     "{:.2f}-{:.2f}x and {:.2f}-{:.2f}x".format(
         *threads_range("speedup_force_vector", 1000000),
         *threads_range("speedup_pair_stiffness", 250000),
         *threads_range("speedup_force_vector", 250000))),
    ("docs/performance.md", lambda: "gave only {:.2f}-{:.2f}x and {:.2f}-{:.2f}x at 1e6 points, "
     "but the machine's second\ncore then gave the STREAM triad only {:.2f}-{:.2f}x in cache and "
     "{:.2f}-{:.2f}x from memory, against\n{:.2f}-{:.2f}x and {:.2f}-{:.2f}x".format(
         *threads_range("speedup_pair_stiffness", 1000000, "kernel_threads_5d4c857"),
         *threads_range("speedup_force_vector", 1000000, "kernel_threads_5d4c857"),
         *triad_range("cache", "kernel_threads_5d4c857"),
         *triad_range("memory", "kernel_threads_5d4c857"),
         *triad_range("cache"), *triad_range("memory"))),
    *[("docs/performance.md", lambda n=n: threads_row(n))
      for n in (10000, 99856, 250000, 1000000)],
    ("docs/performance.md", lambda: triad_row("cache", "STREAM triad in cache (12 MB)")),
    ("docs/performance.md", lambda: triad_row("memory", "STREAM triad from memory (480 MB)")),
    ("docs/performance.md", lambda: "stiffness kernel ({:.1f}-{:.1f} ms,".format(
        *threads_before("pair_stiffness_1", 1e3))),
    ("docs/performance.md", lambda: "the second thread gave {:.2f}-{:.2f}x. The threads".format(
        *threads_before("speedup_pair_stiffness"))),
    ("docs/performance.md", lambda: "at b44fd8c {:.2f}-{:.2f}x and {:.2f}-{:.2f}x)".format(
        *threads_before("speedup_pair_stiffness"), *threads_before("speedup_force_vector"))),
    ("docs/performance.md", lambda: "is {:.1f}-{:.1f}x in the elastic\nstep below".format(
        *pattern_ratio_range())),
    ("docs/performance.md", lambda: "still\n   {:.1f}-{:.1f}x DOLFINx's `create_matrix` at "
     "revision".format(*pattern_ratio_range())),
    ("docs/performance.md", lambda: "(together "
     f"{elastic_step(2, 'mpm')['ratio']['pattern_plus_stencil']:.1f}x / "
     f"{elastic_step(2, 'ugimp')['ratio']['pattern_plus_stencil']:.1f}x DOLFINx's"),
    # the stiff footing body on two-layer clay (materials.md 7)
    *[("docs/materials.md", lambda case=case: layered_row(case)) for case in LAYER_CASES],
    ("docs/materials.md", lambda: f"punching estimate: {punching_over_prandtl():.3f}"),
    ("docs/materials.md", lambda: f"**Uniform.** {layered('uniform')['end_over_prandtl']:.3f} "
     "(2 + pi) c_u at 0.06 B"),
    ("docs/materials.md", lambda: "The load is "
     f"{layered('strong_over_soft')['end_q_over_uniform']:.3f} times the uniform case's where "
     f"the punching-shear estimate (2 + pi) c_u2 + 2 c_u1 H1 / B of Meyerhof & Hanna (1978, "
     f"Can. Geotech. J. 15) gives {punching_over_prandtl():.3f}: "
     f"{100 * (1 - layered_ratio('strong_over_soft') / punching_over_prandtl()):.0f} % below"),
    ("docs/materials.md", lambda: "raw, without the uniform case's correction, "
     f"{layered_raw():.3f} of it"),
    ("docs/materials.md", lambda: "the load is "
     f"{layered('soft_over_strong')['end_q_over_uniform']:.3f} times the uniform case's"),
    ("docs/demos.md", lambda: "the strong-over-soft load is "
     f"{layered('strong_over_soft')['end_q_over_uniform']:.3f} times the uniform one against "
     f"the punching-shear estimate's {punching_over_prandtl():.3f}"),
    # the same, to 0.5 B at finite strain
    *[("docs/materials.md", lambda case=case: deep_row(case)) for case in LAYER_CASES],
    ("docs/materials.md", lambda: "q settles on a plateau of "
     f"{layered_deep('uniform')['end_over_prandtl']:.3f} (2 + pi) c_u at 0.5 B"),
    ("docs/materials.md", lambda: "it is "
     f"{layered_deep('soft_over_strong')['end_q_over_uniform']:.3f} times the uniform case's, "
     "where the strong layer alone would give c_u2 / c_u1 = 2"),
    ("docs/materials.md", lambda: "the load is "
     f"{layered_deep('strong_over_soft')['end_q_over_uniform']:.3f} times the uniform case's\n"
     "  (between"),
    ("docs/materials.md", lambda: "the uniform case by "
     f"{deep_dips('uniform')[0][2]:.1f} % at the\n  first crossing "
     f"({deep_dips('uniform')[0][1]:.3f} against {deep_dips('uniform')[0][0]:.3f}), "
     f"{deep_dips('uniform')[1][2]:.1f} % at the second and {deep_dips('uniform')[2][2]:.1f} % "
     "at the third"),
    ("docs/materials.md", lambda: f"soft\n  over strong by {dip_percents('soft_over_strong')};"
     f" strong over soft by {dip_percents('strong_over_soft')}"),
    ("docs/materials.md", lambda: "revision\n"
     + demo("layered_footing_deep")["provenance"]["revision"][:7] + ", one thread, "
     f"{demo('layered_footing_deep')['provenance']['wall_time_s']:.0f} s in all"),
    ("docs/demos.md", lambda: "soft over strong then carries "
     f"{layered_deep('soft_over_strong')['end_q_over_uniform']:.3f} times the uniform load"),
    # plane-strain compression to 20 % (section 7): w = 0.2 and w = 0.4
    *[("docs/gradient_plasticity.md",
       lambda label=label, cell=cell, stored=stored: cband_row(label, cell, stored))
      for label, cell in CBAND_ROWS for stored in CBAND_GRIDS],
    ("docs/gradient_plasticity.md", lambda: "On " + ", ".join(
        str(cband(g)["cells"]) for g in weak_square_grids()) + " cells the band starts at the "
     "weak square, inclined at " + "-".join(f"{v:.0f}" for v in (
         min(cband(g)["band_at"]["0.1"]["angle"] for g in weak_square_grids()),
         max(cband(g)["band_at"]["0.1"]["angle"] for g in weak_square_grids())))
     + " degrees at 5 %"),
    ("docs/gradient_plasticity.md", lambda: "its width at 5 % is " + listing(
        [cband(g)["band_at"]["0.1"]["width"] for g in weak_square_grids()], ".3f")),
    ("docs/gradient_plasticity.md", lambda: "limit {:.3f}, order {:.1f}, residual {:.1e}".format(
        *(weak_square_fit(lambda e: e["band_at"]["0.1"]["width"])[k]
          for k in ("limit", "order", "residual")))),
    ("docs/gradient_plasticity.md", lambda: "at 10 % its width still falls with h, "
     f"{cband('gradient_20')['band_at']['0.2']['width']:.3f} to "
     f"{cband('gradient_40')['band_at']['0.2']['width']:.3f}"),
    ("docs/gradient_plasticity.md", lambda: "On 28 cells crossing bands form first (at "
     f"{cband('gradient_28')['band_at']['0.1']['angle']:.0f} degrees at 5 %"),
    ("docs/gradient_plasticity.md", lambda: "**The local model's band follows the grid**: "
     + listing([cband(g)["band_at"]["0.1"]["width"] for g in ("local_20", "local_24",
                                                               "local_28")], ".3f")
     + " wide at 5 % on 20, 24, 28 cells, at " + listing(
         [cband(g)["band_at"]["0.1"]["angle"] for g in ("local_20", "local_24", "local_28")],
         ".0f") + " degrees"),
    ("docs/gradient_plasticity.md", lambda: "pushed out of the grid at "
     f"{50 * cband('local_28')['reached_u']:.0f} %"),
    ("docs/gradient_plasticity.md", lambda: "the median order per grid is " + "-".join(
        f"{v:.1f}" for v in (min(cband(g)["median_observed_order"] for g in gradient_grids()),
                             max(cband(g)["median_observed_order"] for g in gradient_grids())))
     + ", but such passes are few (" + "-".join(
        str(v) for v in (min(cband(g)["order_sub_steps"] for g in gradient_grids()),
                         max(cband(g)["order_sub_steps"] for g in gradient_grids())))
     + " of " + "-".join(
        str(v) for v in (min(cband(g)["substeps_past_peak"] for g in gradient_grids()),
                         max(cband(g)["substeps_past_peak"] for g in gradient_grids())))
     + " per grid;"),
    ("docs/gradient_plasticity.md", lambda: "a median of " + "-".join(
        f"{v:g}" for v in (
            min(cband(g)["median_iterations_past_peak"] for g in gradient_grids()),
            max(cband(g)["median_iterations_past_peak"] for g in gradient_grids())))
     + " Newton iterations per sub-step past the peak"),
    ("docs/demos.md", lambda: "its width at 5 % converges ("
     f"{cband(weak_square_grids()[0])['band_at']['0.1']['width']:.3f} to "
     f"{cband(weak_square_grids()[-1])['band_at']['0.1']['width']:.3f}) and so does the force "
     f"at 20 % ({cband(weak_square_grids()[0])['force_at']['0.4']:.3f} to "
     f"{cband(weak_square_grids()[-1])['force_at']['0.4']:.3f})"),
    ("docs/gradient_plasticity.md", lambda: "pooled over the six grids the median is "
     f"{np.median(pooled_fixed_set_orders()):.2f} ({len(pooled_fixed_set_orders())} passes, "
     f"the least {min(pooled_fixed_set_orders()):.2f})"),
    ("docs/gradient_plasticity.md", lambda: "the force at 20 % is " + listing(
        [cband(g)["force_at"]["0.4"] for g in weak_square_grids()], ".3f")),
    ("docs/gradient_plasticity.md", lambda: "limit {:.3f}, order {:.1f}, residual {:.1e})".format(
        *(weak_square_fit(lambda e: e["force_at"]["0.4"])[k]
          for k in ("limit", "order", "residual")))),
    # the footing punched into a softening clay
    *[("docs/gradient_plasticity.md", lambda label=label, cell=cell: punch_row(label, cell))
      for label, cell in PUNCH_ROWS],
    *[("docs/gradient_plasticity.md",
       lambda label=label, cell=cell: punch_row(label, cell, "footing_band_fbar"))
      for label, cell in FBAR_PUNCH_ROWS],
    ("docs/gradient_plasticity.md", lambda: "The first peak no longer depends on the grid**: "
     + ", ".join(first_peak(punch(g, "footing_band_fbar")).split()[0] for g in PUNCH_GRIDS)
     + " c_u at 0.01 B"),
    ("docs/demos.md", lambda: "the first peak is " + ", ".join(
        first_peak(punch(g, "footing_band_fbar")).split()[0] for g in PUNCH_GRIDS)
     + " c_u on the three grids"),
    ("docs/gradient_plasticity.md", lambda: "the perfectly plastic reference locks less ("
     + "{:.2f}-{:.2f}".format(*sorted(
         punch(g, "footing_band_fbar")["reference"]["locking_factor"] for g in PUNCH_GRIDS)[::2])
     + " (2 + pi) c_u at 0.02 B"),
    ("docs/gradient_plasticity.md", lambda: "a second, larger peak at "
     + "{:g}-{:g}".format(*[punch(g, "footing_band_fbar")["peak_at_penetration_over_B"]
                             for g in PUNCH_GRIDS][::2]) + " B"),
    ("docs/gradient_plasticity.md", lambda: "the load at 0.5 B (" + ", ".join(
        f"{punch(g, 'footing_band_fbar')['residual_q_over_cu']:.2f}" for g in PUNCH_GRIDS)
     + " c_u)"),
    ("docs/gradient_plasticity.md", lambda: "falls to " + punch_range("residual_over_peak")
     + " of the peak"),
    ("docs/demos.md", lambda: "ends at " + punch_range("residual_over_peak") + " of its peak"),
    ("docs/gradient_plasticity.md", lambda: "and at most " + str(max(
        punch(g)["max_newton_iterations_per_substep"] for g in PUNCH_GRIDS))
     + " Newton iterations in a sub-step"),
    ("docs/gradient_plasticity.md", lambda: "(their locking, "
     + punch_range("locking_factor", reference=True) + " (2 + pi) c_u there"),
    ("docs/gradient_plasticity.md", lambda: "(" + " and ".join(
        f"{punch(g)['residual_q_over_cu']:.2f}" for g in PUNCH_GRIDS[1:]) + " c_u)"),
    ("docs/gradient_plasticity.md", lambda: "its 2 x FWHM is "
     f"{demo('shear_band')['width_half_exact']:.3f} (section 2)"),
    ("docs/demos.md", lambda: "the gradient band (2 x FWHM normal to it) is "
     + band_widths("gradient") + " on 10x20 ... 30x60 against "
     f"{demo('shear_band')['width_half_exact']:.3f}"),
    ("docs/demos.md", lambda: "the local band " + band_widths("local") + " on 10x20, 20x40"),
    ("docs/theory.md", lambda: band_widths("gradient", " / ") + " at u = 9.8e-3 on 10x20 ... "
     f"30x60 against {demo('shear_band')['width_half_exact']:.3f}"),
    ("docs/finite_strain.md", lambda: "| 2 x 2 points, no F-bar | "
     + fbar_tips(False, (".3f", ".3f", ".3f")) + " |"),
    ("docs/finite_strain.md", lambda: "| 2 x 2 points, F-bar | "
     + fbar_tips(True, (".3f", ".4f", ".4f")) + " |"),
    ("docs/finite_strain.md", lambda: "| small strain, B-bar | " + fbar_peak("bbar_small")),
    ("docs/finite_strain.md", lambda: "| finite strain, F-bar (defaults) | "
     + fbar_peak("fbar_finite")),
    ("docs/finite_strain.md", lambda: "| finite strain, F-bar, `fbar_average = \"step\"` | "
     + fbar_peak("fbar_finite_step_average")),
    ("docs/finite_strain.md", lambda: "`fbar_split = \"plane\"`, `fbar_average = \"step\"` | "
     + fbar_peak("fbar_finite_plane_split_step_average")),
    ("docs/hard_cases.md", lambda: f"the same footing reaches "
     f"{fbar_peak('bbar_small_cell_patch')} c_u (B-bar) and "
     f"{fbar_peak('fbar_finite_cell_patch')} c_u (F-bar)"),
    ("docs/finite_strain.md", lambda: "| 2 x 2 points, F-bar, `patch = \"cell\"` | "
     + fbar_tips(True, (".3f", ".4f", ".4f"), "cell") + " |"),
    ("docs/finite_strain.md", lambda: "| 2 x 2 points, F-bar, `patch = \"nodal\"` | "
     + fbar_tips(True, (".3f", ".4f", ".4f"), "nodal") + " |"),
    ("docs/finite_strain.md", lambda: "| small strain, B-bar, `patch = \"cell\"` | "
     + fbar_peak("bbar_small_cell_patch") + " | " + fbar_excess("bbar_small_cell_patch")),
    ("docs/finite_strain.md", lambda: "| finite strain, F-bar, `patch = \"cell\"` | "
     + fbar_peak("fbar_finite_cell_patch") + " | " + fbar_excess("fbar_finite_cell_patch")
     + " (" + fbar_same_patch("cell") + " vs B-bar over cells) |"),
    ("docs/finite_strain.md", lambda: "| small strain, B-bar, `patch = \"nodal\"` | "
     + fbar_peak("bbar_small_nodal_patch") + " | " + fbar_excess("bbar_small_nodal_patch")),
    ("docs/finite_strain.md", lambda: "| finite strain, F-bar, `patch = \"nodal\"` | "
     + fbar_peak("fbar_finite_nodal_patch") + " | " + fbar_excess("fbar_finite_nodal_patch")
     + " (" + fbar_same_patch("nodal") + " vs B-bar over nodes) |"),
    ("docs/hard_cases.md", lambda: f"reaches {fbar_peak('fbar_finite')} c_u against "
     f"{fbar_peak('bbar_small')} c_u with B-bar"),
    ("docs/empty_cells.md", lambda: f"a crest settlement of "
     f"{flow()['flow']['crest_settlement_final']:.3f} H in {flow()['flow']['steps']} steps"),
    ("docs/demos.md", lambda: f"the crest settles by "
     f"{flow()['flow']['crest_settlement_final']:.3f} H in {flow()['flow']['steps']} steps"),
    ("docs/empty_cells.md", lambda: flow_stage_row(0)),
    ("docs/empty_cells.md", lambda: flow_stage_row(1)),
    ("docs/empty_cells.md", lambda: flow_stage_row(2)),
    ("docs/empty_cells.md", lambda: f"stays between {flow()['linear']['N_min']:.3f} and "
     f"{flow()['linear']['N_max']:.3f} up to a mean settlement of "
     f"{flow()['linear']['mean_settlement_final']:.2f} H"),
    ("docs/empty_cells.md", lambda: f"it reaches {flow()['flow']['N_max']:.3f}"),
    ("docs/empty_cells.md", lambda: f"The first step carries {flow()['flow']['N_first_step']:.3f}"),
    ("docs/empty_cells.md", lambda: f"{empty_cells_column('cpgimp_small', 'extend_headroom0')} "
     "on both grids"),
    ("docs/empty_cells.md", lambda: f"{empty_cells_column('ugimp_finite', 'extend_headroom0')} "
     "(difference"),
    ("docs/empty_cells.md", lambda: f"the errors are "
     f"{empty_cells_column('cpgimp_small', 'drop_headroom0')} (cpGIMP, small strain) and "
     f"{empty_cells_column('ugimp_finite', 'drop_headroom0')} (uGIMP, finite strain)"),
    ("docs/empty_cells.md", lambda: "is 8.6e-3" if round(load(
        "benchmarks/results/empty_cells.json")["flow_profile_threshold0.01_line_search"][
        "first_residuals"][1], 4) == 0.0086 else "not quoted"),
    ("docs/empty_cells.md", lambda: "stops at {:.2f} H; there the softest modes".format(load(
        "benchmarks/results/empty_cells.json")["flow_profile_threshold0.01_line_search"][
        "settlement_reached"])),
    ("docs/empty_cells.md", lambda: "stops ({:.2f} H, \"".format(load(
        "benchmarks/results/empty_cells.json")["flow_profile_threshold0.2"][
        "settlement_reached"])),
    ("docs/gradient_plasticity.md", lambda: "At the end it is inclined at "
     f"{dp_band('inclination_by_grid', '.1f')} degrees to the x axis"),
    ("docs/gradient_plasticity.md", lambda: "at u = 4e-3 at "
     f"{dp_band('inclination_at_compare_by_grid', '.1f')} degrees"),
    ("docs/gradient_plasticity.md", lambda: "the width normal to the band is "
     f"{dp_band('width_at_compare_by_grid')}: it falls under refinement"),
    ("docs/gradient_plasticity.md", lambda: "gives p = "
     f"{demo('dp_band')['width_fit']['at_compare']['p']:.1f} and q0 = "
     f"{demo('dp_band')['width_fit']['at_compare']['q0']:.3f}, against the full width at half "
     f"maximum {demo('dp_band')['fwhm_1d']:.3f} of the 1D zone"),
    ("docs/gradient_plasticity.md", lambda: f"band widens, {dp_band('width_by_grid')} (q0 = "
     f"{demo('dp_band')['width_fit']['end']['q0']:.3f})"),
    ("docs/gradient_plasticity.md", lambda: "is wider, "
     f"{dp_band('active_width_at_compare_by_grid')} at u = 4e-3 (not monotone) and "
     f"{dp_band('active_width_by_grid')} at the end"),
    ("docs/gradient_plasticity.md", lambda: "to at most "
     f"{sci(max(g['kuhn_tucker']['max_consistency'] for g in demo('dp_band')['grids'].values()))}"
     " of c0, with up to "
     f"{demo('dp_band')['grids']['30x60']['kuhn_tucker']['max_floored_points']:.0f} points"),
    ("docs/gradient_plasticity.md", lambda: "Peak platen force "
     f"{dp_band_grids('peak_force')}, end force {dp_band_grids('end_force')}"),
    ("docs/performance.md", lambda: "| local | {:.2f} | {} | {:.1f} | {:.2f} | {:.2f} | {:.2f} |"
     .format(*gradient_cost("gradient_cost", "local"))),
    ("docs/performance.md", lambda: "| gradient | {:.2f} | {} | {:.1f} | {:.2f} | {:.2f} | "
     "{:.2f} |".format(*gradient_cost("gradient_cost", "gradient"))),
    ("docs/performance.md", lambda: "costs {:.1f}x per iteration ({:.1f}x per plastic "
     "point-iteration)".format(
         load("benchmarks/results/gradient_cost.json")["results"]["ratios"]["cpu_per_iteration"],
         load("benchmarks/results/gradient_cost.json")["results"]["ratios"][
             "cpu_per_plastic_point_iteration"])),
    ("docs/performance.md", lambda: "the gradient run took {:.2f} s (assembly {:.2f} s, solve "
     "{:.2f} s wall), the local one {:.2f} s, against {:.2f} s and {:.2f} s at 938ba47".format(
         *[gradient_cost("gradient_cost_c191ce9", "gradient")[i] for i in (0, 3, 5)],
         gradient_cost("gradient_cost_c191ce9", "local")[0],
         gradient_cost("gradient_cost_reduction_map", "gradient")[0],
         gradient_cost("gradient_cost_reduction_map", "local")[0])),
    ("docs/performance.md", lambda: "the gradient run took {:.2f} s (material {:.2f} s, assembly "
     "{:.2f} s, solve {:.2f} s wall), the local one {:.2f} s: {:.1f}x per run".format(
         *[gradient_cost("gradient_cost_938ba47", "gradient")[i] for i in (0, 4, 3, 5)],
         gradient_cost("gradient_cost_938ba47", "local")[0],
         load("benchmarks/results/gradient_cost_938ba47.json")["results"]["ratios"]["cpu"])),
    ("docs/performance.md", lambda: "The material phase is {:.1f}x cheaper at e5e5da1 ({:.2f} s)"
     .format(gradient_cost("gradient_cost_938ba47", "gradient")[4]
             / gradient_cost("gradient_cost_e5e5da1", "gradient")[4],
             gradient_cost("gradient_cost_e5e5da1", "gradient")[4])),
    ("docs/performance.md", lambda: "the gradient run took {:.2f} s (assembly {:.2f} s), the "
     "local one {:.2f} s: {:.1f}x per run against {:.1f}x".format(
         *[gradient_cost("gradient_cost_e5e5da1", "gradient")[i] for i in (0, 3)],
         gradient_cost("gradient_cost_e5e5da1", "local")[0],
         load("benchmarks/results/gradient_cost_e5e5da1.json")["results"]["ratios"]["cpu"],
         load("benchmarks/results/gradient_cost_4f1137d.json")["results"]["ratios"]["cpu"])),
    ("docs/performance.md", lambda: "| {:.1f}x per plastic point-iteration, {:.1f}x per Newton "
     "iteration, the same iterations ({:.2f}x) | no | the factorisation of the 3x larger system "
     "({:.2f} s of {:.2f}, more than twice the whole local run; `gradient_solve.json`: {:.1f}x "
     "the local system's per factorisation), the coupled assembly ({:.2f} s) |".format(
         *[load("benchmarks/results/gradient_cost.json")["results"]["ratios"][k] for k in (
             "cpu_per_plastic_point_iteration", "cpu_per_iteration", "iterations")],
         gradient_cost("gradient_cost", "gradient")[5],
         gradient_cost("gradient_cost", "gradient")[0],
         gradient_solve("gradient")["mumps"]["seconds"]
         / gradient_solve("local")["mumps"]["seconds"],
         gradient_cost("gradient_cost", "gradient")[3])),
    ("docs/performance.md", lambda: "`benchmarks/results/gradient_cost_54b1638.json`) gave the "
     "gradient run {:.2f} s (assembly {:.2f} s) and the local one {:.2f} s".format(
         *[gradient_cost("gradient_cost_54b1638", "gradient")[i] for i in (0, 3)],
         gradient_cost("gradient_cost_54b1638", "local")[0])),
    ("docs/performance.md", lambda: "the ratio went from {:.1f}x to {:.1f}x".format(
        load("benchmarks/results/gradient_cost_54b1638.json")["results"]["ratios"]["cpu"],
        load("benchmarks/results/gradient_cost.json")["results"]["ratios"]["cpu"])),
    ("docs/performance.md", lambda: "the gradient run's assembly is {:.2f} s cheaper, and the "
     "local run {:.2f} s cheaper as a whole".format(
         gradient_cost("gradient_cost_54b1638", "gradient")[3]
         - gradient_cost("gradient_cost", "gradient")[3],
         gradient_cost("gradient_cost_54b1638", "local")[0]
         - gradient_cost("gradient_cost", "local")[0])),
    ("docs/performance.md", lambda: "(17b6bef, `benchmarks/results/gradient_cost_17b6bef.json`) "
     "gave {:.2f} s and {:.2f} s".format(gradient_cost("gradient_cost_17b6bef", "gradient")[0],
                                        gradient_cost("gradient_cost_17b6bef", "local")[0])),
    ("docs/performance.md", lambda: "of 9, the fifth load step's assembler): {:.1f} ms, against "
     "{:.1f} ms for PETSc's COO preallocation of the same pattern, which sorts {} entries into "
     "{}. The CSR matrix holds {} nonzeros".format(
         1e3 * gradient_solve("gradient")["pattern"]["csr"]["seconds"],
         1e3 * gradient_solve("gradient")["pattern"]["coo"]["seconds"],
         gradient_solve("gradient")["pattern"]["coo"]["coo_entries"],
         gradient_solve("gradient")["pattern"]["coo"]["nonzeros"],
         gradient_solve("gradient")["nonzeros"])),
    ("docs/performance.md", lambda: "{} rows and {} nonzeros against the local model's {} and {}"
     .format(gradient_solve("gradient")["rows"], gradient_solve("gradient")["nonzeros"],
             gradient_solve("local")["rows"], gradient_solve("local")["nonzeros"])),
    ("docs/performance.md", lambda: "MUMPS factorises and solves it in {:.2f} ms against {:.2f} "
     "ms, {:.1f}x. The solve is {:.2f} s of the {:.2f} s run".format(
         1e3 * gradient_solve("gradient")["mumps"]["seconds"],
         1e3 * gradient_solve("local")["mumps"]["seconds"],
         gradient_solve("gradient")["mumps"]["seconds"]
         / gradient_solve("local")["mumps"]["seconds"],
         gradient_cost("gradient_cost", "gradient")[5],
         gradient_cost("gradient_cost", "gradient")[0])),
    ("docs/performance.md", lambda: "need {}-{} Krylov iterations and take {:.1f}-{:.1f} ms".format(
        min(r["iterations"] for r in gradient_solve("gradient")["fieldsplit"].values()),
        max(r["iterations"] for r in gradient_solve("gradient")["fieldsplit"].values()),
        1e3 * min(r["seconds"] for r in gradient_solve("gradient")["fieldsplit"].values()),
        1e3 * max(r["seconds"] for r in gradient_solve("gradient")["fieldsplit"].values()))),
    ("docs/performance.md", lambda: "(`mat_mumps_icntl_8 = 4`) takes {:.2f} ms ({:.2f} ms for "
     "the local system)".format(1e3 * gradient_solve("gradient")["mumps_icntl_8_4"]["seconds"],
                                1e3 * gradient_solve("local")["mumps_icntl_8_4"]["seconds"])),
    ("docs/performance.md", lambda: "the CPU ratio of the five pairs of runs {:.1f}-{:.1f}"
     .format(min(load("benchmarks/results/gradient_cost.json")["results"]["cpu_ratio_per_pair"]),
             max(load("benchmarks/results/gradient_cost.json")["results"]["cpu_ratio_per_pair"]))),
    ("docs/performance.md", lambda: process_row("cold", "empty (the first run without "
                                                "`gimpx precompile`)", ".1f", ".2f", ".1f")),
    ("docs/performance.md", lambda: process_row("installed", "filled by `gimpx precompile` "
                                                "(the first run after `make install`)",
                                                ".2f", ".2f", ".2f")),
    ("docs/performance.md", lambda: process_row("warm", "warm (a later run)", ".2f", ".2f",
                                                ".2f")),
    ("docs/performance.md", lambda: "| 2D uGIMP | 1 000 000 | 502 002 | CG + GAMG | {} | "
     "{:.2f} s | {:.2f} s | {:.2f} GiB |".format(*default_step(0))),
    ("docs/performance.md", lambda: "| 3D uGIMP | 97 336 | 41 472 | CG + GAMG | {} | "
     "{:.2f} s | {:.2f} s | {:.2f} GiB |".format(*default_step(1))),
    ("docs/performance.md", lambda: "Wall time by phase (2D): locate {:.2f} s,\nmaterial "
     "{:.2f} s, assembly {:.2f} s (pattern included), solve {:.2f} s; (3D): locate {:.2f} s,\n"
     "material {:.2f} s, assembly {:.2f} s, solve {:.2f} s".format(
         *default_step_phases(0), *default_step_phases(1))),
    ("docs/performance.md", lambda: "step: {:.2f} s wall (2D, 1M)".format(
        load("benchmarks/results/default_step.json")["results"]["rows"][0]["setup"])),
    ("docs/performance.md", lambda: "took {:.2f} s and {:.2f} s and\npeaked at {:.2f} / {:.2f} "
     "GiB: the solve took {:.2f} s and {:.2f} s of them, the assembly {:.2f} s and\n{:.2f} s"
     .format(default_step(0, "default_step_b44fd8c")[1], default_step(1, "default_step_b44fd8c")[1],
             default_step(0, "default_step_b44fd8c")[3], default_step(1, "default_step_b44fd8c")[3],
             default_step_phases(0, "default_step_b44fd8c")[3],
             default_step_phases(1, "default_step_b44fd8c")[3],
             default_step_phases(0, "default_step_b44fd8c")[2],
             default_step_phases(1, "default_step_b44fd8c")[2])),
    ("docs/performance.md", lambda: f"CG + GAMG chosen: {default_step(0)[1]:.2f} s wall on an "
     f"idle machine, {default_step(0)[3]:.2f} GiB | yes | the solve "
     f"({default_step_phases(0)[3]:.2f} s) |"),
    ("docs/performance.md", lambda: f"CG + GAMG chosen: {default_step(1)[1]:.2f} s wall on an "
     f"idle machine | yes | the solve ({default_step_phases(1)[3]:.2f} s) |"),
    ("docs/performance.md", lambda: "which compiles all of them in {:.1f} s".format(
        load("benchmarks/results/process_cost.json")["results"]["installed"][
            "precompile_wall_s"])),
    ("docs/performance.md", lambda: "the stiffness kernel `_pair_stiffness` {:.1f} s and the "
     "Hencky kernel {:.1f} s".format(*[load("benchmarks/results/process_cost.json")[
         "results"]["cold"]["compile_s_by_kernel"][k] for k in ("_pair_stiffness",
                                                                 "_hencky")])),
    ("docs/gradient_plasticity.md", lambda: "**The developed band** ends at "
     f"{dp_band('active_inclination_by_grid', '.1f', 'dp_band_mpm')} degrees"),
    ("docs/gradient_plasticity.md", lambda: "The band of a lies at "
     f"{dp_band('inclination_by_grid', '.1f', 'dp_band_mpm')}: at its onset"),
    ("docs/gradient_plasticity.md", lambda: "at the end: "
     f"{dp_band('width_by_grid', '.3f', 'dp_band_mpm')}, falling under refinement"),
    ("docs/gradient_plasticity.md", lambda: "the three-grid fit q0 = {:.3f} (p = {:.1f})".format(
        demo("dp_band_mpm")["width_fit"]["end"]["q0"],
        demo("dp_band_mpm")["width_fit"]["end"]["p"])),
    ("docs/gradient_plasticity.md", lambda: "the peak force " + ", ".join(
        f"{g['peak_force']:.3f}" for g in demo("dp_band_mpm")["grids"].values())),
    ("docs/gradient_plasticity.md", lambda: "(the band of a "
     f"{dp_band('width_by_grid', '.3f', 'dp_band_mpm_to_0.05')} wide at the end, with "
     + ", ".join(f"{g['kuhn_tucker']['max_floored_points']:.0f}" for g in
                 list(demo("dp_band_mpm_to_0.05")["grids"].values())[:2]) + " and "
     f"{list(demo('dp_band_mpm_to_0.05')['grids'].values())[2]['kuhn_tucker']['max_floored_points']:.0f}"
     " points at the floor"),
    ("docs/gradient_plasticity.md", lambda: "The force at the end, " + ", ".join(
        f"{g['end_force']:.3f}" for g in demo("dp_band_mpm_to_0.05")["grids"].values())),
    ("docs/gradient_plasticity.md", lambda: "at u = 0.035, {} of the {} points (10 x 20) and {} "
     "of the {} (20 x 40) flow in the step".format(*far_step(0.035, "plastic_points"))),
    ("docs/gradient_plasticity.md", lambda: "fewer points flow ({}, {})".format(
        far_step(0.040, "plastic_points")[0], far_step(0.041, "plastic_points")[2])),
    *[("docs/materials.md", (lambda label=label: ppc_row(label)))
      for label in ("fixed, 1 point per cell", "fixed, 2 x 2 points",
                    "fixed, 2 x 2 points, B-bar over the groups",
                    "fixed, 2 x 2 points, B-bar over the cells", "MPM, 1 point per cell, B-bar",
                    "MPM, 2 x 2 points, B-bar over the groups",
                    "MPM, 2 x 2 points, B-bar over the cells")],
    ("docs/demos.md", lambda: "+{:.1f} % with B-bar on h = B/16, +{:.1f} % in the MPM set-up"
     .format(*[100 * demo("footing_frictional_ppc")["runs"][f"{k}, h = B/16"]["error_end"]
               for k in ("fixed, 2 x 2 points, B-bar over the groups",
                         "MPM, 2 x 2 points, B-bar over the groups")])),
    *[("docs/materials.md", (lambda label=label, name=name: patch_row(label, name)))
      for name in ("footing_frictional_patch", "footing_frictional_patch_phi10")
      for label in dict.fromkeys(r["case"] for r in demo(name)["runs"].values())],
    ("docs/materials.md", lambda: "(phi = 10: {} and {} at 0.008 B on B/16 and B/32)".format(
        *[patch_error(MPM_FACES, h, 8, "footing_frictional_patch_phi10") for h in (16, 32)])),
    *[("docs/materials.md", (lambda label=label, name=name: slope_patch_row(label, name)))
      for label, name in (("Mohr-Coulomb", "slope_safety_ppc2_centre_patch"),
                          ("Drucker-Prager (plane-strain fit)",
                           "slope_safety_ppc2_dp_centre_patch"),
                          ("Drucker-Prager, B-bar alone (each point's own dilatancy)",
                           "slope_safety_ppc2_dp_centre_local"))],
    ("docs/demos.md", lambda: "{} on h = B/16 and {} on B/32 (fixed points), and in the MPM "
     "set-up {} on B/32 on the plateau".format(
         patch_error("fixed, 2 x 2 points, dilatancy over the groups", 16, 8),
         patch_error("fixed, 2 x 2 points, dilatancy over the groups", 32, 8),
         patch_error(MPM_FACES, 32))),
    ("README.md", lambda: "the footing (phi = 20) within {} and the slope's F within {} on "
     "the finest "
     "grids, the MPM set-up's footing on its plateau within {}".format(
         patch_error("fixed, 2 x 2 points, dilatancy over the centres' cells", 32, 8)[1:],
         f"{100 * demo('slope_safety_ppc2_centre_patch')['runs']['n40']['vs_bishop']:.1f} %",
         patch_error(MPM_FACES, 32)[1:])),
    ("docs/materials.md", lambda: "the load on the plateau (0.008 B) is {}, {}, {} on the three "
     "grids (each point's own dilatancy: {}, {}, {})".format(
         *[patch_error(MPM_FACES, h)[:-2] for h in (8, 16)], patch_error(MPM_FACES, 32),
         *[patch_error(MPM_LOCAL, h)[:-2] for h in (8, 16)], patch_error(MPM_LOCAL, 32))),
    ("docs/materials.md", lambda: "centre passes the footing's edge (x = B/2) at {:.3f} B, where "
     "q is {}, and two steps later q jumps to {} ({} at 0.032 B)".format(*slide_smooth())),
    ("docs/materials.md", lambda: "the particles stay within {:.4f} B/2) it stays on its "
     "plateau, {} at 0.016 B and {} at 0.032 B".format(
         max(demo("footing_frictional_slide")["runs"]["rough"]["edge_centre_x_over_half_width"]),
         *[percent_of(demo("footing_frictional_slide")["runs"]["rough"]["error"][i])
           for i in (7, 15)])),
    ("docs/materials.md", lambda: "(on h = B/32 at 0.016 B, half a cell, "
     f"{patch_error(MPM_FACES, 32, 8)} with the averaged dilatancy and "
     f"{patch_error(MPM_LOCAL, 32, 8)} with each point's own)"),
    *[("docs/materials.md", (lambda label=label, name=name: slope_ppc_row(label, name)))
      for label, name in (("associated, no B-bar", "slope_safety_ppc2"),
                          ("psi = 0, no B-bar", "slope_safety_ppc2_psi0"),
                          ("associated, B-bar over the cells", "slope_safety_ppc2_bbar"),
                          ("psi = 0, B-bar over the cells", "slope_safety_ppc2_bbar_psi0"))],
    ("docs/demos.md", lambda: "the developed band ends at "
     f"{dp_band('active_inclination_by_grid', '.1f', 'dp_band_mpm')} degrees"),
    ("docs/demos.md", lambda: "The band of the accumulated plastic strain stays at the "
     f"{dp_band('inclination_by_grid', '.1f')} degrees"),
    ("docs/demos.md", lambda: "developed band (the last step's increment) ends inclined at "
     f"{dp_band('active_inclination_by_grid', '.1f')} degrees"),
    ("docs/demos.md", lambda: "near the "
     f"{demo('dp_band')['localisation']['angle_deg']:.2f} of the material's own bifurcation"),
    ("docs/gradient_plasticity.md", lambda: "At u = 4e-3 it lies at "
     f"{dp_band('active_inclination_at_compare_by_grid', '.1f')} degrees, at the end at "
     f"{dp_band('active_inclination_by_grid', '.1f')} (and "
     f"{dp_band_one('dp_band_40', 'active_inclination_by_grid', '.1f')} on 40 x 80"),
    ("docs/gradient_plasticity.md", lambda: "It lies at "
     f"{demo('dp_band')['localisation']['angle_deg']:.2f} degrees, with a critical plastic "
     f"modulus h_crit = {demo('dp_band')['localisation']['h_crit']:.2f}, above the model's "
     f"xi^2 H = {demo('dp_band')['localisation']['h_model']:.1f}"),
    ("docs/gradient_plasticity.md", lambda: "the cells' diagonals lie at "
     f"{demo('dp_band_aspect_1.5')['grids']['20x27']['cell_diagonal_deg']:.1f} and "
     f"{demo('dp_band_aspect_0.75')['grids']['20x53']['cell_diagonal_deg']:.1f} degrees. The "
     "developed band lies at "
     f"{dp_band_one('dp_band_aspect_1.5', 'active_inclination_by_grid', '.1f')} and "
     f"{dp_band_one('dp_band_aspect_0.75', 'active_inclination_by_grid', '.1f')}, the band of "
     f"a at {dp_band_one('dp_band_aspect_1.5', 'inclination_by_grid', '.1f')} and "
     f"{dp_band_one('dp_band_aspect_0.75', 'inclination_by_grid', '.1f')}, against "
     f"{demo('dp_band')['active_inclination_by_grid'][1]:.1f} and "
     f"{demo('dp_band')['inclination_by_grid'][1]:.1f} with square cells"),
    ("docs/gradient_plasticity.md", lambda: "the developed band lies at "
     f"{dp_band('active_inclination_by_grid', '.1f', 'dp_band_bbar')} and the band of a at "
     f"{dp_band('inclination_by_grid', '.1f', 'dp_band_bbar')}"),
    ("docs/gradient_plasticity.md", lambda: "the band of a is "
     f"{dp_band_one('dp_band_40', 'width_at_compare_by_grid')} wide at u = 4e-3 and "
     f"{dp_band_one('dp_band_40', 'width_by_grid')} at the end, its last increment "
     f"{dp_band_one('dp_band_40', 'active_width_by_grid')}"),
    ("docs/gradient_plasticity.md", lambda: "converges ("
     + ", ".join(f"{v:.3f}" for v in demo('dp_band')['width_at_compare_by_grid']
                 + demo('dp_band_40')['width_at_compare_by_grid']) + " and "
     + ", ".join(f"{v:.3f}" for v in demo('dp_band')['width_by_grid']
                 + demo('dp_band_40')['width_by_grid']) + " on the four grids)"),
    ("docs/performance.md", lambda: "on 20 x 40 cells ({} points, fixed points, {} load steps, "
     "{} Newton iterations), one thread, CPU time of the whole run, minima of three runs "
     "alternating (`benchmarks/results/gradient_pattern_reuse.json`): {:.2f} s rebuilding, "
     "{:.2f} s reusing, a ratio of {:.3f}".format(*gradient_reuse())),
    ("docs/demos.md", lambda: "Its width at u = 4e-3 falls under refinement, "
     f"{dp_band('width_at_compare_by_grid')}"),
]


@pytest.mark.parametrize("page, claim", CLAIMS,
                         ids=[f"{page}:{k}" for k, (page, _) in enumerate(CLAIMS)])
def test_published_number_is_the_stored_one(page, claim):
    text = " ".join((ROOT / page).read_text().split())  # line breaks as spaces
    expected = " ".join(claim().split())
    assert expected in text, f"{page} does not quote {expected!r} from its result file"


def test_there_are_stored_demo_results():
    names = {p.stem for p in DEMO_RESULTS}
    assert {"strip_footing", "shear_band", "shear_band_30", "cantilever"} <= names, names


DEMOS = sorted(p.stem for p in (ROOT / "demos").glob("*.py") if p.stem != "__init__")


@pytest.mark.parametrize("name", DEMOS)
def test_every_demo_has_a_stored_result_listed_with_its_command(name):
    """Each demo's numbers are stored in docs/results/NAME.json, made by that demo, and
    docs/results.md lists the file with the command that writes it."""
    path = ROOT / "docs" / "results" / f"{name}.json"
    assert path.exists(), f"no stored result of demos/{name}.py: run it and copy its result.json"
    record = json.loads(path.read_text())
    assert record.get("demo") == name, record.get("demo")
    assert record["provenance"]["command"].startswith(f"python demos/{name}.py")
    text = (ROOT / "docs" / "results.md").read_text()
    row = next((line for line in text.splitlines()
                if line.startswith(f"| `docs/results/{name}.json` |")), None)
    assert row is not None, f"docs/results.md lists no row for {name}.json"
    assert f"`python demos/{name}.py" in row, row


def _git(*args: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None


@pytest.mark.parametrize("path", DEMO_RESULTS, ids=[p.stem for p in DEMO_RESULTS])
def test_stored_demo_result_names_a_committed_revision_and_its_command(path):
    record = json.loads(path.read_text())["provenance"]
    assert re.fullmatch(r"[0-9a-f]{40}", record["revision"]), record
    assert record["dirty"] is False, "the run's code (gimpx/, demos/) had uncommitted changes"
    assert re.fullmatch(r"python demos/\w+\.py( .*)?", record["command"]), record["command"]
    for key in ("machine", "threads", "date", "ranks", "wall_time_s"):
        assert record[key] is not None, key
    git = _git("rev-parse", "--is-inside-work-tree")
    if git is None or git.returncode != 0:
        pytest.skip("not a git checkout: the revision cannot be looked up")
    known = _git("cat-file", "-e", f"{record['revision']}^{{commit}}")
    if known.returncode != 0:
        pytest.skip(f"revision {record['revision']} is not in this clone (shallow?)")
    # the demo's code at that revision is a committed file
    shown = _git("show", f"{record['revision']}:{record['command'].split()[1]}")
    assert shown.returncode == 0, shown.stderr


def slope_ppc_row(label: str, name: str) -> str:
    """The start of a row of docs/materials.md's table of the slope with 2 x 2 points."""
    runs = demo(name)["runs"]
    return f"| {label} | " + " | ".join(
        f"{runs[n]['factor_of_safety']:.3f} ({100 * runs[n]['vs_bishop']:+.1f} %)"
        for n in ("n10", "n20")) + " |"


def gradient_reuse() -> tuple:
    """Points, steps, iterations, CPU minima and their ratio of
    benchmarks/results/gradient_pattern_reuse.json."""
    r = load("benchmarks/results/gradient_pattern_reuse.json")["results"]
    return (r["reuse"]["points"], r["reuse"]["steps"], r["reuse"]["iterations"],
            r["rebuild"]["cpu_s_min"], r["reuse"]["cpu_s_min"],
            r["cpu_ratio_reuse_over_rebuild"])


def percent_of(x: float) -> str:
    return f"{100 * x:+.1f} %"


def slide_smooth() -> tuple:
    """The smooth run of docs/results/footing_frictional_slide.json: the settlement at which
    the outermost footing particle's centre passes x = B/2, the error there, two steps later
    and at the end."""
    run = demo("footing_frictional_slide")["runs"]["smooth"]
    k = next(i for i, x in enumerate(run["edge_centre_x_over_half_width"]) if x > 1.0)
    return (run["settlement_over_B"][k], percent_of(run["error"][k]),
            percent_of(run["error"][k + 2]), percent_of(run["error"][-1]))


MPM_FACES = "MPM, 2 x 2 points, dilatancy over the centres' cells, footing on the top faces"
MPM_LOCAL = ("MPM, 2 x 2 points, B-bar over the centres' cells, local dilatancy, footing on "
             "the top faces")


def patch_row(label: str, name: str = "footing_frictional_patch") -> str:
    """A row of docs/materials.md's table of docs/results/NAME.json: the error at half the
    settlement / at its end per grid."""
    record = demo(name)
    cells = []
    for h in (8, 16, 32):
        q = record["runs"][f"{label}, h = B/{h}"]["q"]
        if len(q) <= 4:
            cells.append(f"stopped at {record['settlement_over_B'] * (len(q) - 1) / 8:.3f} B")
            continue
        end = f"{100 * (q[-1] / record['N_c'] - 1):+.1f} %" if len(q) == 9 else "stopped"
        cells.append(f"{100 * (q[4] / record['N_c'] - 1):+.1f} % / {end}")
    return f"| {label} | " + " | ".join(cells) + " |"


def slope_patch_row(label: str, name: str) -> str:
    """The start of a row of docs/materials.md's table of the slope with the dilatancy
    averaged."""
    runs = demo(name)["runs"]
    return f"| {label} | " + " | ".join(
        f"{runs[n]['factor_of_safety']:.3f} ({100 * runs[n]['vs_bishop']:+.1f} %)"
        if n in runs else "-" for n in ("n10", "n20", "n40")) + " |"


def patch_error(label: str, h: int, step: int = 4,
                name: str = "footing_frictional_patch") -> str:
    """The footing's error at ``step`` of the run of docs/results/NAME.json."""
    record = demo(name)
    q = record["runs"][f"{label}, h = B/{h}"]["q"][step]
    return f"{100 * (q / record['N_c'] - 1):+.1f} %"


def ppc_row(label: str) -> str:
    """A row of docs/materials.md's table of docs/results/footing_frictional_ppc.json."""
    runs = demo("footing_frictional_ppc")["runs"]
    cells = [runs[f"{label}, h = B/{h}"] for h in (8, 16)]
    return f"| {label} | " + " | ".join(
        f"{r['q_end']:.3f} ({100 * r['error_end']:+.1f} %)" for r in cells) + " |"


def far_step(u: float, key: str) -> tuple:
    """Per grid (10 x 20, 20 x 40) of docs/results/dp_band_mpm_to_0.05.json: the Kuhn-Tucker
    report ``key`` of the step at top displacement u, and the grid's points."""
    out = []
    for grid in ("10x20", "20x40"):
        g = demo("dp_band_mpm_to_0.05")["grids"][grid]
        i = min(range(len(g["u"])), key=lambda k: abs(g["u"][k] - u))
        out += [f"{g['kuhn_tucker_per_step'][key][i]:.0f}", str(g["points"])]
    return tuple(out)


def default_step(i: int, name: str = "default_step") -> tuple:
    """CG iterations, step wall and CPU seconds and peak GiB of benchmarks/results/
    default_step.json's row ``i`` (``name``: or a run kept from an earlier revision)."""
    r = load(f"benchmarks/results/{name}.json")["results"]["rows"][i]
    return (r["ksp_iterations"][0], r["step"], r["step_cpu"], r["peak_rss_mib"] / 1024.0)


def default_step_phases(i: int, name: str = "default_step") -> tuple:
    """Locate, material, assembly and solve wall seconds of a default_step row."""
    r = load(f"benchmarks/results/{name}.json")["results"]["rows"][i]["phases"]
    return r["locate_basis"], r["material"], r["assembly"], r["solve"]


def process_row(kind: str, label: str, wall: str, times: str, run: str) -> str:
    """A row of docs/performance.md's table of benchmarks/results/process_cost.json."""
    r = load("benchmarks/results/process_cost.json")["results"]
    k, warm = r[kind], r["warm"]["wall_s"]
    compiling = f"{k['compile_s']:.1f} s" if k["compile_s"] > 0 else "0"
    ratio = "1x" if kind == "warm" else f"{k['wall_s'] / warm:.{1 if kind == 'cold' else 2}f}x"
    return (f"| {label} | {k['wall_s']:{wall}} s | {min(k['wall_s_all']):{wall}}-"
            f"{max(k['wall_s_all']):{wall}} s | {k['cpu_s']:{wall}} s | {k['import_s']:{times}} s"
            f" | {k['run_s']:{run}} s | {compiling} | {ratio} |")


#: result files of a benchmark run at another revision for comparison, and their benchmark
BENCHMARK_OF_COMPARISON = {"gradient_cost_c191ce9": "gradient_cost",
                           "gradient_cost_938ba47": "gradient_cost",
                           "gradient_cost_e5e5da1": "gradient_cost",
                           "gradient_cost_reduction_map": "gradient_cost",
                           "kernel_threads_run2": "kernel_threads",
                           "kernel_threads_run3": "kernel_threads",
                           "default_step_0436cf7": "default_step",
                           "default_step_b44fd8c": "default_step",
                           "elastic_step_vs_dolfinx_5bdb3b9": "elastic_step_vs_dolfinx",
                           "elastic_step_vs_dolfinx_cea072c": "elastic_step_vs_dolfinx",
                           "elastic_step_vs_dolfinx_keep_freed": "elastic_step_vs_dolfinx",
                           "elastic_step_vs_dolfinx_f0b081e": "elastic_step_vs_dolfinx",
                           "gradient_cost_4f1137d": "gradient_cost",
                           "material_update_run2": "material_update",
                           "material_update_keep_freed": "material_update",
                           "material_update_keep_freed_run2": "material_update",
                           "material_update_4bf3a50": "material_update",
                           "gradient_cost_54b1638": "gradient_cost",
                           "gradient_cost_17b6bef": "gradient_cost",
                           "kernel_threads_b44fd8c": "kernel_threads",
                           "kernel_threads_5d4c857": "kernel_threads",
                           "kernel_threads_5d4c857_run2": "kernel_threads",
                           "kernel_threads_5d4c857_run3": "kernel_threads",
                           "kernel_threads_b44fd8c_run2": "kernel_threads",
                           "kernel_threads_b44fd8c_run3": "kernel_threads"}


@pytest.mark.parametrize("name", ["accuracy_vs_time", "throughput_vs_dolfinx", "scaling",
                                  "physics_cost", "strong_scaling", "elastic_step_vs_dolfinx",
                                  "material_update_dp", "gradient_cost", "material_update",
                                  "material_update_run2", "material_update_keep_freed",
                                  "material_update_keep_freed_run2", "material_update_4bf3a50",
                                  "gradient_cost_c191ce9", "gradient_cost_938ba47",
                                  "gradient_cost_e5e5da1", "gradient_cost_reduction_map",
                                  "process_cost", "kernel_threads", "kernel_threads_run2",
                                  "kernel_threads_run3", "default_step",
                                  "default_step_0436cf7", "elastic_step_vs_dolfinx_5bdb3b9",
                                  "default_step_b44fd8c",
                                  "elastic_step_vs_dolfinx_cea072c",
                                  "elastic_step_vs_dolfinx_keep_freed",
                                  "elastic_step_vs_dolfinx_f0b081e",
                                  "gradient_cost_4f1137d", "gradient_cost_54b1638",
                                  "gradient_cost_17b6bef", "gradient_solve",
                                  "kernel_threads_b44fd8c",
                                  "kernel_threads_b44fd8c_run2", "kernel_threads_b44fd8c_run3",
                                  "kernel_threads_5d4c857", "kernel_threads_5d4c857_run2",
                                  "kernel_threads_5d4c857_run3"])
def test_benchmark_result_is_listed_with_its_command_and_revision(name):
    """docs/performance.md names each benchmark file with the command that regenerates it (the
    one the file records, if it does; its output folder aside) and the revision the file
    records."""
    data = load(f"benchmarks/results/{name}.json")
    text = (ROOT / "docs" / "performance.md").read_text()
    row = next((line for line in text.splitlines()
                if line.startswith(f"| `benchmarks/results/{name}.json`")), None)
    assert row is not None, f"docs/performance.md lists no row for {name}.json"
    command = data["parameters"].get("command") if isinstance(data.get("parameters"),
                                                              dict) else None
    command = command.strip() if command else command  # (a trailing space of no arguments)
    script = (command.split()[1] if command
              else f"benchmarks/{BENCHMARK_OF_COMPARISON.get(name, name)}.py")
    assert f"python {script}" in row
    if command and "--out" not in command:
        assert f"`{command}`" in row
    assert data["gimpx_revision"] in row
    assert data["machine"]["gimpx_revision_start"] in row
