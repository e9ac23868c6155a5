"""The compiled Drucker-Prager return map against its numpy reference (1e-12 relative to the
largest entry): random trial strains over every return region (elastic, cone, apex), plane
strain and 3D, associated and non-associated flow (with and without dilation), hardening and
softening past the residual cohesion, per-point cohesion, local and regularised (the
coupling, the floor of the regularised cohesion); the region codes; the Hencky update through
``update_elastic``; the dispatch (size, ``compiled``, subclasses on the numpy path) and the
errors; and whole runs of a softening block with the same Newton iterations."""

import numpy as np
import pytest
from conftest import both, rel

from gimpx.dispatch import SMALL
from gimpx.errors import GimpxError
from gimpx.kinematics.hencky import hencky_update
from gimpx.materials import DruckerPrager, dp_kernels
from gimpx.materials import drucker_prager as dp
from gimpx.materials.base import Nonlocal
from gimpx.problems import shear_band_block

pytestmark = pytest.mark.skipif(dp_kernels.numba is None, reason="needs numba")

TOL = 1e-12
E, NU, C = 1.0e4, 0.3, 10.0
CHI = 300.0  # the coupling modulus of the regularised returns

MATERIALS = {
    # associated, perfectly plastic
    "associated": lambda: DruckerPrager(E, NU, C, 30.0),
    # non-associated with hardening, the outer fit
    "hardening": lambda: DruckerPrager(E, NU, C, 35.0, 10.0, match="outer", hardening=400.0),
    # non-associated softening to the residual cohesion, the inner fit
    "softening": lambda: DruckerPrager(E, NU, C, 30.0, 15.0, match="inner", hardening=-600.0,
                                       residual_cohesion=3.0),
    # no dilation (the apex keeps a), softening
    "no_dilation": lambda: DruckerPrager(E, NU, C, 25.0, 0.0, hardening=-300.0,
                                         residual_cohesion=2.0),
}


def dp_state(material, rng, n):
    """A committed state: some points far along the softening branch, per-point cohesion, a
    plastic strain history."""
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.choice([0.0, 1e-3, 0.01, 0.5], n)
    state["cohesion0"][:] = C * rng.uniform(0.5, 1.5, n)
    ep = rng.normal(size=(n, 3, 3)) * 1e-3
    state["plastic_strain"][:] = 0.5 * (ep + ep.transpose(0, 2, 1))
    return state


def trial_strains(rng, n, dim):
    """Symmetric strains (N, 3, 3) of mixed deviatoric and volumetric size, compression and
    tension: elastic, cone and apex returns."""
    eps = rng.normal(size=(n, 3, 3)) * rng.choice([1e-4, 2e-3, 2e-2], n)[:, None, None]
    eps = 0.5 * (eps + eps.transpose(0, 2, 1))
    eps[:, [0, 1, 2], [0, 1, 2]] += (rng.normal(size=n)
                                     * rng.choice([1e-4, 1e-2], n))[:, None]
    if dim == 2:
        eps[:, 2, :] = eps[:, :, 2] = 0.0
    return eps


def assert_same(compiled, reference):
    for key in ("stress", "tangent", "elastic_strain"):
        assert rel(getattr(compiled, key), getattr(reference, key)) < TOL, key
    assert list(compiled.state) == list(reference.state)
    for key in reference.state:
        assert rel(compiled.state[key], reference.state[key]) < TOL, key
    assert (compiled.coupling is None) == (reference.coupling is None)
    if reference.coupling is not None:
        for key in ("kappa", "dkappa_dstrain", "dkappa_dkbar", "dstress_dkbar"):
            assert rel(getattr(compiled.coupling, key), getattr(reference.coupling, key)) < TOL, key


@pytest.mark.parametrize("regularised", [False, True])
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", list(MATERIALS))
def test_return_map_equals_numpy(rng, name, dim, regularised):
    material = MATERIALS[name]()
    material.check()
    n = 3000
    state = dp_state(material, rng, n)
    eps = trial_strains(rng, n, dim)
    nonlocal_input = None
    if regularised:
        kappa_bar = state["eq_plastic_strain"] + rng.normal(size=n) * 0.02
        nonlocal_input = Nonlocal(kappa_bar, CHI)
    reference, compiled = both(
        material, lambda m: m.update_elastic(eps, state, dim, regularisation=nonlocal_input))
    assert_same(compiled, reference)
    assert compiled.tangent.shape == (n, dim, dim, dim, dim)
    # every region occurs
    region = material.regions(eps, state, regularisation=nonlocal_input)
    counts = np.bincount(region, minlength=3)
    assert np.all(counts > 0.1 * n), counts
    # the cohesion's branches: softening on the linear branch and past the residual
    a_n, a = state["eq_plastic_strain"], reference.state["eq_plastic_strain"]
    flowed = a > a_n
    h, c_r = material.hardening, material.residual_cohesion
    if h < 0.0:
        residual = state["cohesion0"] + h * a <= c_r
        assert np.count_nonzero(flowed & residual) > 20
        assert np.count_nonzero(flowed & ~residual) > 20
    elif h > 0.0:
        assert np.count_nonzero(flowed) > 0.1 * n
    if regularised and h < 0.0:  # the floor of the regularised cohesion is reached
        floored = material.floored_by_regularisation(reference.state, kappa_bar, CHI)
        assert np.count_nonzero(floored & (region != dp.ELASTIC)) > 10


@pytest.mark.parametrize("regularised", [False, True])
def test_kernel_regions_equal_numpy(rng, regularised):
    """The region the kernel reports is the numpy return's, point by point."""
    material = MATERIALS["softening"]()
    n = 2500
    state = dp_state(material, rng, n)
    eps = trial_strains(rng, n, 3)
    kappa_bar = state["eq_plastic_strain"] + rng.normal(size=n) * 0.02
    nonlocal_input = Nonlocal(kappa_bar, CHI) if regularised else None
    chi, shift = material._nonlocal_input(state, n, nonlocal_input)
    out = dp_kernels.drucker_prager_small(
        eps, state["plastic_strain"], state["eq_plastic_strain"], state["cohesion0"],
        material.return_map_parameters(), 3, chi, shift if regularised else None)
    expected = material.regions(eps, state, regularisation=nonlocal_input)
    assert np.array_equal(out["region"], expected)
    assert set(np.unique(expected)) == {dp.ELASTIC, dp.CONE, dp.APEX}


def test_points_on_the_yield_surface(rng):
    """The committed state of a plastic point (on the surface to round-off) takes the plastic
    branch with zero flow in both paths: the same (elasto-plastic) tangent, softer than the
    elastic one after a cone return."""
    material = MATERIALS["hardening"]()
    n = 2500
    state = material.initial_state(n)
    eps = trial_strains(rng, n, 3)
    first = material.update_elastic(eps, state, 3)
    reference, compiled = both(
        material, lambda m: m.update_elastic(first.elastic_strain, first.state, 3))
    assert_same(compiled, reference)
    yielded = first.state["eq_plastic_strain"] > 0.0
    cone = material.regions(eps, state) == dp.CONE
    assert np.count_nonzero(cone) > n // 10
    elastic = 9.0 * material.bulk_modulus
    # 1 : C : 1 = 9 K at the elastic points, 9 K (1 - K eta eta_bar A) on the cone
    bulk = np.einsum("piikk->p", compiled.tangent)
    assert np.allclose(bulk[~yielded], elastic, rtol=1e-12)
    assert np.all(bulk[cone] < elastic * (1.0 - 1e-3))


def test_yield_tolerance_is_the_references():
    assert dp_kernels.YIELD_TOLERANCE == dp.YIELD_TOLERANCE


@pytest.mark.parametrize("dim", [2, 3])
def test_hencky_update_takes_the_compiled_return(rng, monkeypatch, dim):
    """At finite strain the Hencky update calls ``update_elastic``, which runs the compiled
    return; the result equals the numpy path's."""
    material = MATERIALS["softening"]()
    n = 2500
    nn = 9 if dim == 2 else 27
    grad = rng.normal(size=(n, dim, dim)) * rng.choice([1e-4, 3e-3, 3e-2], n)[:, None, None]
    G_n = rng.normal(size=(n, nn, dim))
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    state = dp_state(material, rng, n)
    state["plastic_strain"][:] = 0.0
    calls = []
    real = dp.drucker_prager_small
    monkeypatch.setattr(dp, "drucker_prager_small",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    reference, compiled = both(
        material, lambda m: hencky_update(m, grad, G_n, eye, eye.copy(), np.ones(n), state,
                                          dim))
    assert len(calls) == 1
    for key in ("stress", "tangent", "kirchhoff", "be", "elastic_strain"):
        assert rel(getattr(compiled, key), getattr(reference, key)) < TOL, key
    for key in reference.state:
        assert rel(compiled.state[key], reference.state[key]) < TOL, key
    assert np.count_nonzero(reference.state["eq_plastic_strain"]
                            > state["eq_plastic_strain"]) > 0.1 * n


def test_dispatch(rng, monkeypatch):
    """Below SMALL points numpy runs, from SMALL on the kernel; ``compiled`` forces either;
    a subclass always runs numpy."""
    calls = []
    real = dp.drucker_prager_small
    monkeypatch.setattr(dp, "drucker_prager_small",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    material = MATERIALS["associated"]()
    for n, expected in ((SMALL - 1, 0), (SMALL, 1)):
        calls.clear()
        material.update(trial_strains(rng, n, 3), material.initial_state(n), 3)
        assert len(calls) == expected
    for compiled, expected in ((True, 1), (False, 0)):
        calls.clear()
        material.compiled = compiled
        material.update(trial_strains(rng, 10, 2), material.initial_state(10), 2)
        assert len(calls) == expected

    class Stronger(DruckerPrager):
        def cohesion_of(self, eq_plastic_strain, cohesion0):
            return 2.0 * super().cohesion_of(eq_plastic_strain, cohesion0)

    sub = Stronger(E, NU, C, 30.0)
    sub.compiled = True
    assert sub.return_map_parameters() is None
    calls.clear()
    n = 2 * SMALL
    sub.update(trial_strains(rng, n, 3), sub.initial_state(n), 3)
    assert not calls


def test_errors_on_both_paths(rng):
    material = MATERIALS["softening"]()
    n = SMALL
    state = material.initial_state(n)
    eps = trial_strains(rng, n, 3)
    for compiled in (False, True):
        material.compiled = compiled
        with pytest.raises(GimpxError, match="supports dim 2"):
            material.update_elastic(eps, state, 1)
        with pytest.raises(GimpxError, match="lacks"):
            material.update_elastic(eps, {}, 3)
        with pytest.raises(GimpxError, match="kappa_bar of shape"):
            material.update_elastic(eps, state, 3, Nonlocal(np.zeros(n - 1), CHI))
        with pytest.raises(GimpxError, match="kappa_bar of shape"):
            material.update_elastic(eps, state, 3, Nonlocal(np.zeros(n), 0.0))
    material.compiled = True
    with pytest.raises(GimpxError, match="shape"):
        material.update_elastic(eps[:, :2, :2], state, 3)


@pytest.mark.parametrize("gradient", [False, True])
def test_runs_agree_with_the_numpy_path(gradient):
    """A softening block (elastic, then softening to the residual cohesion): stresses to
    1e-12 relative and the same Newton iterations in every step, local and with gradient
    plasticity."""
    solvers = []
    for compiled in (False, True):
        material = DruckerPrager(1000.0, 0.3, 0.3, 30.0, 10.0, hardening=-20.0,
                                 residual_cohesion=0.09)
        material.compiled = compiled
        problem = shear_band_block(3, gradient=gradient, material=material,
                                   displacements=[1e-3, 2e-3, 3e-3, 5e-3, 8e-3])
        solvers.append(problem.scene.run())
    reference, compiled = solvers
    iterations = [r.iterations for r in reference.history]
    assert [r.iterations for r in compiled.history] == iterations
    assert iterations[0] == 1 and max(iterations) > 3  # elastic, then plastic steps
    assert rel(compiled.points.stress, reference.points.stress) < TOL
    state = reference.points.state
    assert rel(compiled.points.state["eq_plastic_strain"], state["eq_plastic_strain"]) < 1e-10
    assert np.count_nonzero(state["cohesion0"] - 20.0 * state["eq_plastic_strain"] <= 0.09) > 5
