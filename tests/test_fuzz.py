"""Random scenes, valid and invalid, through Scene.from_dict and a run.

Each scene either runs (and then no output array holds NaN or Inf) or is refused with a
GimpxError / ConvergenceError whose message is not empty. Any other exception is a defect of
the input checks; so is a case that takes more than MAX_CASE_SECONDS.
"""

from __future__ import annotations

import copy
import faulthandler
import time
import traceback
from collections import Counter

import numpy as np
import pytest
from test_validation import BASE

import gimpx
from gimpx._dolfinx import PETSc
from gimpx.io import point_arrays

SEED = 20261213
CASES = 200
MAX_CASE_SECONDS = 5.0
MAX_TOTAL_SECONDS = 60.0


# -- a valid random scene -------------------------------------------------------------------------
def valid_scene(rng: np.random.Generator) -> dict:
    """A small scene that should run: a body resting on the lower planes of the grid.

    The body spans at least one cell per axis (so that it holds points for any number per
    cell); a lateral side on the grid's upper plane is held by a roller (a free side there
    would push points out of the grid); a von Mises yield stress is above twice the body's
    self-weight stress rho g H (a body that cannot carry its weight has no solution).
    """
    dim = int(rng.integers(1, 4))
    cells = rng.integers(1, 4 if dim < 3 else 3, size=dim)
    lower = np.round(rng.uniform(-1.0, 1.0, dim), 3)
    spacing = np.round(rng.uniform(0.5, 1.5, dim), 3)
    upper = lower + cells * spacing
    full = rng.random() < 0.5
    top = upper if full else lower + np.round(rng.uniform(0.3, 1.0, dim), 3) * (upper - lower)
    top = np.maximum(top, lower + spacing)
    body = {"points_per_cell": int(rng.integers(1, 3)),
            "density": float(np.round(rng.uniform(0.0, 100.0), 2)),
            "box": {"lower": lower.tolist(), "upper": top.tolist()}}
    E = float(10 ** rng.uniform(4, 6))
    nu = 0.0 if dim == 1 else float(np.round(rng.uniform(-0.2, 0.45), 3))
    if rng.random() < 0.6:
        material = {"type": "linear_elastic", "E": E, "nu": nu}
    else:
        material = {"type": "von_mises", "E": E, "nu": nu,
                    "sigma_y": float(10 ** rng.uniform(1, 3)
                                     + 2.0 * body["density"] * 10.0 * (top[-1] - lower[-1])),
                    "hardening": float(np.round(rng.uniform(0.0, 0.1 * E), 1))}
    g = [0.0] * dim
    g[-1] = -10.0
    effects: list[dict] = [{"type": "gravity", "g": g}]
    last = dim - 1
    effects.append({"type": "dirichlet", "axis": last, "position": float(lower[last]),
                    "kind": "fixed"})
    for axis in range(dim - 1):
        if rng.random() < 0.8:
            effects.append({"type": "dirichlet", "axis": axis, "position": float(lower[axis]),
                            "kind": "roller"})
        if top[axis] >= upper[axis] - 1e-9:
            effects.append({"type": "dirichlet", "axis": axis, "position": float(upper[axis]),
                            "kind": "roller"})
    if full and rng.random() < 0.5:
        effects.append({"type": "dirichlet", "axis": last, "position": float(upper[last]),
                        "kind": "displacement", "components": [last],
                        "value": float(-0.01 * (upper[last] - lower[last]))})
    if rng.random() < 0.3:
        force = [0.0] * dim
        force[-1] = float(-rng.uniform(0.0, 10.0))
        effects.append({"type": "point_load", "force": force,
                        "near": (0.5 * (lower + top)).tolist()})
    if dim > 1 and rng.random() < 0.15:
        effects.append({"type": "finite_strain"})
    data = {
        "grid": {"lower": lower.tolist(), "upper": upper.tolist(), "cells": cells.tolist()},
        "body": [body],
        "material": material,
        "effects": effects,
        "method": {"scheme": str(rng.choice(["mpm", "ugimp", "cpgimp"]))},
        "loading": {"steps": int(rng.integers(1, 4))},
    }
    if rng.random() < 0.3:
        # finite strain moves the points: fixing them is refused (a mistake, not a valid scene)
        finite = {"type": "finite_strain"} in effects
        data["method"]["move_points"] = bool(rng.random() < 0.5) or finite
    if rng.random() < 0.2:
        data["loading"] = {"factors": np.round(np.sort(rng.uniform(0, 1, int(rng.integers(1, 4)))),
                                               3).tolist()}
    if rng.random() < 0.2:
        data["solver"] = {"rtol": 1e-8, "max_iterations": int(rng.integers(5, 30)),
                          "max_cuts": int(rng.integers(0, 4))}
    return data


# -- mutations: each makes a plausible mistake ----------------------------------------------------
BAD_NUMBERS = [0.0, -1.0, float("nan"), float("inf"), -float("inf"), "1e6", None, [1.0], 1e300]


def _pick(rng, values):
    return values[int(rng.integers(len(values)))]


def _effect(data, kind):
    return [e for e in data["effects"] if isinstance(e, dict) and e.get("type") == kind]


def m_material_value(rng, data):
    key = _pick(rng, ["E", "nu", "sigma_y", "hardening"])
    data["material"][key] = _pick(rng, [*BAD_NUMBERS, 0.5, -1.0, 0.49999])


def m_material_type(rng, data):
    data["material"]["type"] = _pick(rng, ["linear_elastc", "hencky", "", 3, None])


def m_scheme(rng, data):
    data["method"]["scheme"] = _pick(rng, ["gimp", "GIMP", "", 3, None, "cpgimp "])


def m_move_points(rng, data):
    data["method"]["move_points"] = _pick(rng, ["no", 0, 1, None, float("nan")])


def m_unknown_key(rng, data):
    section = _pick(rng, ["", "grid", "material", "method", "loading", "body", "effect"])
    key = _pick(rng, ["cell", "Young", "schem", "step", "densty", "typ", "foo"])
    if section == "":
        data[key] = 1
    elif section == "body":
        data["body"][0][key] = 1
    elif section == "effect":
        data["effects"][0][key] = 1
    else:
        data.setdefault(section, {})[key] = 1


def m_missing_constraint(rng, data):
    keep = [e for e in data["effects"] if e.get("type") != "dirichlet"]
    constraints = [e for e in data["effects"] if e.get("type") == "dirichlet"]
    drop = int(rng.integers(len(constraints)))
    data["effects"] = keep + constraints[:drop] + constraints[drop + 1:]


def m_missing_section(rng, data):
    del data[_pick(rng, ["grid", "material", "body"])]


def m_section_type(rng, data):
    key = _pick(rng, ["grid", "material", "body", "effects", "loading", "method", "solver"])
    data[key] = _pick(rng, ["steel", 3, [], [1, 2], None])


def m_grid(rng, data):
    grid = data["grid"]
    key = _pick(rng, ["lower", "upper", "cells"])
    dim = len(grid["cells"])
    choice = int(rng.integers(6))
    if choice == 0:
        grid[key] = grid[key] + [1]  # one entry too many
    elif choice == 1:
        grid[key] = [_pick(rng, BAD_NUMBERS) for _ in range(dim)]
    elif choice == 2:
        grid[key] = [0] * dim
    elif choice == 3:
        grid[key] = [1.5] * dim if key == "cells" else grid["lower" if key == "upper" else "upper"]
    elif choice == 4:
        grid[key] = _pick(rng, ["1", None, 2.0])
    else:
        grid[key] = [[1.0]] * dim


def m_body(rng, data):
    body = data["body"][0]
    choice = int(rng.integers(7))
    grid = data["grid"]
    if choice == 0:
        body["points_per_cell"] = _pick(rng, [0, -1, 2.5, "2", None, [2] * 4, float("nan")])
    elif choice == 1:
        body["density"] = _pick(rng, BAD_NUMBERS)
    elif choice == 2:  # outside the grid
        shift = [u - lo + 1.0 for lo, u in zip(grid["lower"], grid["upper"], strict=True)]
        body["box"] = {"lower": [lo + s for lo, s in zip(grid["lower"], shift, strict=True)],
                       "upper": [u + s for u, s in zip(grid["upper"], shift, strict=True)]}
    elif choice == 3:
        body["box"] = {"lower": body["box"]["upper"], "upper": body["box"]["lower"]}
    elif choice == 4:
        body["box"] = {"lower": body["box"]["lower"] + [0.0], "upper": body["box"]["upper"]}
    elif choice == 5:
        body["box"] = {"lower": [float("nan")] * len(grid["cells"]),
                       "upper": body["box"]["upper"]}
    else:
        data["body"] = _pick(rng, [[], [body, {"points_per_cell": 1}], {}, [None]])


def m_gravity(rng, data):
    for e in _effect(data, "gravity"):
        e["g"] = _pick(rng, [[0.0] * 4, [float("nan")] * len(e["g"]), "down", None, [],
                             [float("inf")] * len(e["g"]), [1e300] * len(e["g"])])


def m_dirichlet(rng, data):
    e = _pick(rng, _effect(data, "dirichlet"))
    key = _pick(rng, ["position", "axis", "kind", "components", "value", "within"])
    values = {
        "position": [float("nan"), float("inf"), 1e-3 + e["position"], "0", None, 1e300],
        "axis": [5, -1, "x", 1.5, None, float("nan")],
        "kind": ["pinned", "", None, 1],
        "components": [[7], [], "x", None, [0, 0], [float("nan")]],
        "value": [float("nan"), float("inf"), "1", None, [1.0, 2.0]],
        "within": [[[0.0], [1.0]], [[1e9] * 3, [2e9] * 3], "all", [[0.0]]],
    }
    e[key] = _pick(rng, values[key])


def m_point_load(rng, data):
    dim = len(data["grid"]["cells"])
    entry = {"type": "point_load", "force": [1.0] * dim}
    choice = int(rng.integers(6))
    if choice == 0:
        entry["ids"] = [10**9]
    elif choice == 1:
        entry["near"] = [0.0] * (dim + 1)
    elif choice == 2:
        entry["ids"], entry["near"] = [0], [0.0] * dim
    elif choice == 3:
        entry["ids"] = ["a"]
    elif choice == 4:
        entry["force"], entry["ids"] = [float("nan")] * dim, [0]
    data["effects"].append(entry)  # choice 5: neither ids nor near


def m_effect_type(rng, data):
    data["effects"].append(_pick(rng, [{"type": "gravty"}, {"g": [0, 1]}, "gravity", None,
                                       {"type": "finite_strain", "on": True}]))


def m_loading(rng, data):
    if rng.random() < 0.5:
        data["loading"] = {"steps": _pick(rng, [0, -1, 2.5, "3", None, float("nan")])}
    else:
        data["loading"] = {"factors": _pick(rng, [[], [float("nan")], [0.5, float("inf")],
                                                  "abc", [None], [[0.5]], 0.5, [1e300]])}


def m_solver(rng, data):
    key = _pick(rng, ["rtol", "max_iterations", "max_cuts", "petsc_options"])
    values = {
        "rtol": [0.0, 2.0, float("nan"), "tight", None],
        "max_iterations": [0, -1, 2.5, "10", None],
        "max_cuts": [-1, 1.5, "2", None],
        "petsc_options": ["abc", {"ksp_type": "nonexistent_ksp"}, {"pc_type": 3},
                          {"ksp_type": "cg", "pc_type": "none", "ksp_max_it": 1}],
    }
    data.setdefault("solver", {})[key] = _pick(rng, values[key])


def m_output(rng, data):
    data["output"] = {_pick(rng, ["every", "grid_fields"]): _pick(rng, [0, -1, 1.5, "2", None])}


def m_finite_strain_1d(rng, data):
    data["effects"].append({"type": "finite_strain"})


def m_huge(rng, data):
    if rng.random() < 0.5:
        data["material"]["E"] = _pick(rng, [1e-300, 1e-12, 1e300])
    else:
        data["body"][0]["density"] = _pick(rng, [1e12, 1e300])


MUTATIONS = [m_material_value, m_material_type, m_scheme, m_move_points, m_unknown_key,
             m_missing_constraint, m_missing_section, m_section_type, m_grid, m_body, m_gravity,
             m_dirichlet, m_point_load, m_effect_type, m_loading, m_solver, m_output,
             m_finite_strain_1d, m_huge]


def random_case(rng: np.random.Generator) -> tuple[dict, list[str]]:
    data = valid_scene(rng)
    n = int(rng.choice([0, 0, 1, 1, 1, 2, 3]))
    names = []
    for _ in range(n):
        mutation = MUTATIONS[int(rng.integers(len(MUTATIONS)))]
        try:
            mutation(rng, data)
        except (KeyError, IndexError, TypeError, AttributeError, ValueError):
            continue  # an earlier mutation removed what this one changes
        names.append(mutation.__name__)
    return data, names


# -- running a case -------------------------------------------------------------------------------
def run_case(data: dict, directory=None) -> tuple[str, Exception | None]:
    """'ran', 'refused' (GimpxError) or 'failed' (ConvergenceError), with the exception;
    anything else raises."""
    try:
        scene = gimpx.Scene.from_dict(copy.deepcopy(data))
        solver = scene.run(directory=directory)
    except gimpx.GimpxError as exc:
        assert str(exc).strip(), "a GimpxError with an empty message"
        return "refused", exc
    except gimpx.ConvergenceError as exc:
        assert str(exc).strip(), "a ConvergenceError with an empty message"
        return "failed", exc
    arrays = point_arrays(solver.points)
    for name in ("stress", "displacement", "volume", "strain", "F"):
        assert np.all(np.isfinite(arrays[name])), f"{name} has NaN or Inf after a run"
    for name, value in solver.points.state.items():
        assert np.all(np.isfinite(value)), f"state '{name}' has NaN or Inf after a run"
    return "ran", None


#: the known reasons why a valid scene may not converge: (name, test on the scene and error)
KNOWN_FAILURES = (
    # one point per cell integrates each cell's Q1 stiffness at one point: its hourglass
    # modes are zero-energy, and a grid that no boundary condition pins makes the tangent
    # singular. This holds for GIMP too: a uGIMP (or undeformed cpGIMP) domain that is the
    # whole cell, centred in it, reaches only the cell's own nodes, and its weights and
    # gradients are those of the Q1 functions at the centre (the average of the hat over the
    # cell is its value at the centre). Whether the factorisation then reports the singular
    # pivot depends on round-off (one machine's MUMPS factorises these scenes, another's not,
    # and the order of the matrix's rows decides it too); a singular pivot not reported
    # leaves Newton without a useful correction, so it stops at its cap
    ("one point per cell: hourglass modes, singular tangent",
     lambda data, exc: data["body"][0]["points_per_cell"] == 1
     and ("linear solver failed" in str(exc)
          or "iterations with relative residual" in str(exc))),
    # a scene's own Newton cap below 10 iterations on a von Mises body
    ("a Newton cap below 10 iterations on a plastic body",
     lambda data, exc: data["material"]["type"] == "von_mises"
     and data.get("solver", {}).get("max_iterations", 25) < 10
     and "iterations with relative residual" in str(exc)),
)


def known_failure(data: dict, exc: Exception) -> str | None:
    """The name of the known cause of a valid scene's ConvergenceError, or None."""
    for name, applies in KNOWN_FAILURES:
        if applies(data, exc):
            return name
    return None


def raised_at(exc: BaseException) -> str:
    """'file:line function' of the innermost gimpx frame of the traceback."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if "gimpx" in f.filename and "test_fuzz" not in f.filename]
    if not frames:
        return "?"
    f = frames[-1]
    return f"{f.filename[f.filename.rfind('gimpx'):]}:{f.lineno} {f.name}"


@pytest.fixture
def clean_petsc_options():
    yield
    options = PETSc.Options()
    for key in list(options.getAll()):
        if key.startswith("gimpx_"):
            options.delValue(key)


def test_random_scenes_run_or_are_refused_cleanly(tmp_path, clean_petsc_options):
    """Every valid scene (no mutation applied) runs, or fails to converge for a known cause
    of KNOWN_FAILURES (counted by cause); a valid scene refused, or failing for another
    reason, is a defect. A mutated scene runs, is refused with a GimpxError or fails with a
    ConvergenceError; any other exception is a defect. Measured with SEED: 56 valid scenes,
    53 ran, 3 failed (one point per cell: MPM, and uGIMP in 3D, whose singular pivot this
    machine's MUMPS reports; another reported only the MPM one); 144 mutated, 129
    refused."""
    rng = np.random.default_rng(SEED)
    outcomes: Counter[str] = Counter()
    causes: Counter[str] = Counter()
    defects: dict[tuple[str, str], tuple[int, list[str], str, dict]] = {}
    slow: list[tuple[int, float, list[str]]] = []
    # a case stuck in compiled code cannot be interrupted: dump the stacks and exit instead
    faulthandler.dump_traceback_later(10 * MAX_TOTAL_SECONDS, exit=True)
    t_total = time.perf_counter()
    try:
        for case in range(CASES):
            data, mutations = random_case(rng)
            valid = not mutations
            directory = tmp_path / f"case{case}" if rng.random() < 0.05 else None
            t0 = time.perf_counter()
            try:
                outcome, exc = run_case(data, directory)
            except Exception as exc:  # noqa: BLE001 - every other type is a defect to report
                message = str(exc).splitlines()[0][:120] if str(exc) else ""
                key = (type(exc).__name__, raised_at(exc))
                defects.setdefault(key, (case, mutations, message, data))
            else:
                outcomes[("valid " if valid else "mutated ") + outcome] += 1
                if valid and outcome != "ran":
                    cause = known_failure(data, exc) if outcome == "failed" else None
                    if cause is None:
                        key = (f"valid scene {outcome}", str(exc).splitlines()[0][:120])
                        defects.setdefault(key, (case, mutations, str(exc)[:120], data))
                    else:
                        causes[cause] += 1
            elapsed = time.perf_counter() - t0
            if elapsed > MAX_CASE_SECONDS:
                slow.append((case, elapsed, mutations))
            # keep PETSc's option database clean between cases
            options = PETSc.Options()
            for key in list(options.getAll()):
                if key.startswith("gimpx_"):
                    options.delValue(key)
    finally:
        faulthandler.cancel_dump_traceback_later()
    total = time.perf_counter() - t_total

    report = "\n".join(
        f"  {kind} at {where}: {message}\n    case {case}, mutations {mutations}\n"
        f"    data {data!r}"
        for (kind, where), (case, mutations, message, data) in sorted(defects.items())
    )
    assert not defects, f"{len(defects)} kinds of defect:\n{report}"
    assert not slow, f"cases over {MAX_CASE_SECONDS} s: {slow}"
    assert total < MAX_TOTAL_SECONDS, f"{CASES} cases took {total:.1f} s"
    # every valid scene is accounted for: it ran or failed for a known cause
    valid = outcomes["valid ran"] + outcomes["valid failed"]
    assert outcomes["valid refused"] == 0
    assert outcomes["valid failed"] == sum(causes.values()), (outcomes, causes)
    # the generator must exercise both sides
    assert valid >= CASES // 5 and outcomes["valid ran"] >= 0.9 * valid, (outcomes, causes)
    assert outcomes["mutated refused"] >= CASES // 5, outcomes


# -- plausible mistakes, one at a time ------------------------------------------------------------
COLUMN = BASE  # the valid column scene of test_validation
NAN, INF = float("nan"), float("inf")
MISTAKES = {
    "material type None": ("material", "type", None),
    "material type 3": ("material", "type", 3),
    "material E list": ("material", "E", [1.0]),
    "grid cells nested": ("grid", "cells", [[1], [12]]),
    "grid upper nan": ("grid", "upper", [NAN, 12]),
    "body list empty": ("", "body", []),
    "points_per_cell str": ("body", "points_per_cell", "2"),
    "density str": ("body", "density", "80"),
    "box with 3 coordinates": ("body", "box", {"lower": [0, 0, 0], "upper": [1, 10]}),
    "gravity str": ("effects", "g", "down"),
    "dirichlet position nan": ("dirichlet", "position", NAN),
    "dirichlet position inf": ("dirichlet", "position", INF),
    "dirichlet axis str": ("dirichlet", "axis", "x"),
    "dirichlet within str": ("dirichlet", "within", "all"),
    "point_load ids str": ("point_load", "ids", ["a"]),
    "loading steps str": ("", "loading", {"steps": "abc"}),
    "loading steps None": ("", "loading", {"steps": None}),
    "loading steps nan": ("", "loading", {"steps": NAN}),
    "loading factors str": ("", "loading", {"factors": "abc"}),
    "loading factors scalar": ("", "loading", {"factors": 0.5}),
    "solver rtol None": ("solver", "rtol", None),
    "solver rtol str": ("solver", "rtol", "tight"),
    "solver max_iterations 2.5": ("solver", "max_iterations", 2.5),
    "solver max_cuts str": ("solver", "max_cuts", "2"),
    "solver petsc_options str": ("solver", "petsc_options", "abc"),
    "solver unknown ksp_type": ("solver", "petsc_options", {"ksp_type": "nonexistent_ksp"}),
    "output every None": ("output", "every", None),
}


@pytest.mark.parametrize("name", list(MISTAKES))
def test_plausible_mistake_is_refused_with_a_gimpx_error(name, clean_petsc_options):
    where, key, value = MISTAKES[name]
    data = copy.deepcopy(COLUMN)
    if where == "":
        data[key] = value
    elif where == "body":
        data["body"][0][key] = value
    elif where == "effects":
        data["effects"][0][key] = value
    elif where == "dirichlet":
        data["effects"][1][key] = value
    elif where == "point_load":
        data["effects"].append({"type": "point_load", "force": [0.0, 1.0], key: value})
    else:
        data.setdefault(where, {})[key] = value
    with pytest.raises(gimpx.GimpxError) as err:
        gimpx.Scene.from_dict(data).run()
    assert str(err.value).strip()
