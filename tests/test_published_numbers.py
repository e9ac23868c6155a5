"""The numbers the README and docs/ publish come from stored result files.

Each stored demo result (docs/results/*.json) names the committed revision, the command, the
machine, the threads and the date of its run; each quoted number below is the value of its
file, formatted as the page prints it. A number that changes in a re-run must change on the
page too, and a page may not quote a number its file does not hold.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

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


GRADIENT_GRIDS = ["20x40", "30x60", "40x80"]
LOCAL_GRIDS = ["10x20", "20x40", "30x60", "40x80"]

#: (page, the text it must contain, built from the stored value)
CLAIMS = [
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
    ("docs/gradient_plasticity.md", lambda: " | ".join(
        f"**{band('gradient', g):.3f}**" for g in GRADIENT_GRIDS)),
    ("docs/gradient_plasticity.md",
     lambda: f"gradient band width**: {widths('gradient', GRADIENT_GRIDS, ', ')}"),
    ("docs/gradient_plasticity.md", lambda: f"local band**: {widths('local', LOCAL_GRIDS, ', ')}"),
    ("docs/gradient_plasticity.md",
     lambda: f"width {band('gradient', '50x100', name='shear_band_50'):.3f} "
     f"({band('gradient', '50x100', 'width_half_over_w', 'shear_band_50'):.3f} w)"),
    ("docs/gradient_plasticity.md", lambda: "50 x 100: "
     f"{100 * (band('gradient', '50x100', 'width_half_over_w', 'shear_band_50') - 1):+.1f} %"),
    ("docs/demos.md",
     lambda: f"is {widths('gradient', GRADIENT_GRIDS, ', ')} on 20x40, 30x60, 40x80"),
    ("docs/demos.md", lambda: f"({widths('local', LOCAL_GRIDS, ', ')})"),
    ("docs/demos.md", lambda: f"gives {band('gradient', '50x100', name='shear_band_50'):.3f} "
     f"({band('gradient', '50x100', 'width_half_over_w', 'shear_band_50'):.3f} w)"),
    ("docs/theory.md", lambda: widths("gradient", GRADIENT_GRIDS, " / ")
     + f" / {band('gradient', '50x100', name='shear_band_50'):.3f} on 20x40 ... 50x100"),
]


@pytest.mark.parametrize("page, claim", CLAIMS,
                         ids=[f"{page}:{k}" for k, (page, _) in enumerate(CLAIMS)])
def test_published_number_is_the_stored_one(page, claim):
    text = " ".join((ROOT / page).read_text().split())  # line breaks as spaces
    expected = " ".join(claim().split())
    assert expected in text, f"{page} does not quote {expected!r} from its result file"


def test_there_are_stored_demo_results():
    names = {p.stem for p in DEMO_RESULTS}
    assert {"strip_footing", "shear_band", "shear_band_50", "cantilever"} <= names, names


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


@pytest.mark.parametrize("name", ["accuracy_vs_time", "throughput_vs_dolfinx", "scaling",
                                  "physics_cost", "strong_scaling"])
def test_benchmark_result_is_listed_with_its_command_and_revision(name):
    """docs/performance.md names each benchmark file with the command that regenerates it and
    the revision the file records."""
    data = load(f"benchmarks/results/{name}.json")
    text = (ROOT / "docs" / "performance.md").read_text()
    row = next((line for line in text.splitlines()
                if line.startswith(f"| `benchmarks/results/{name}.json`")), None)
    assert row is not None, f"docs/performance.md lists no row for {name}.json"
    assert f"python benchmarks/{name}.py" in row
    assert data["gimpx_revision"] in row
    assert data["machine"]["gimpx_revision_start"] in row
