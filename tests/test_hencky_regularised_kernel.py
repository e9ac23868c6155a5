"""The compiled regularised von Mises update (gradient plasticity) against its numpy
reference (1e-12 relative to the largest entry of each array): the whole Hencky update with
the coupling in the current configuration (plane strain with 9 and 16 stencil nodes, 3D with
27 and 64; random increments and committed states with elastic points, plastic points on the
hardening and the softening branch, at the residual strength and on the floor of the
regularised yield stress; repeated eigenvalues of b^e_tr), the small-strain return (1D, plane
strain, 3D); the dispatch (size, ``compiled``, subclasses and linear elasticity on the numpy
path) and the errors on both paths; and a whole finite-strain run of the gradient model with
the same Newton iterations."""

import numpy as np
import pytest
from conftest import both, rel, sym

from gimpx import problems
from gimpx.dispatch import SMALL
from gimpx.errors import GimpxError
from gimpx.kinematics import hencky
from gimpx.kinematics.hencky import hencky_update
from gimpx.materials import LinearElastic, VonMises, kernels
from gimpx.materials import von_mises as vm
from gimpx.materials.base import Nonlocal

pytestmark = pytest.mark.skipif(kernels.numba is None, reason="needs numba")

TOL = 1e-12
E, NU, SY = 1.0e4, 0.3, 50.0
CHI = 1500.0  # the coupling modulus H_chi (> -H of the softening material)
# The coupling holds the unit normal n = dev(eps_tr) / |dev(eps_tr)|, which float64 gives to
# about 1e-16 / |dev(eps_tr)| from b^e_tr (either path): the residual strength keeps the
# deviatoric trial strain of every flowing point above r / (sqrt(6) mu) = 2e-3 (the numpy
# reference's own error is then below 2e-13).
RESIDUAL = 0.4 * SY

MATERIALS = {
    # hardening, with a residual strength for the floor of the regularised yield stress
    "hardening": lambda: VonMises(E, NU, SY, hardening=500.0, residual_yield=RESIDUAL),
    "softening": lambda: VonMises(E, NU, SY, hardening=-800.0, residual_yield=RESIDUAL),
}

HENCKY_KEYS = ("stress", "tangent", "gradients", "volume", "be", "F", "kirchhoff",
               "elastic_strain")
COUPLING_KEYS = ("kappa", "dkappa_dstrain", "dkappa_dkbar", "dstress_dkbar")


def rotations(rng, n, dim):
    """Random rotations (N, 3, 3), about z in plane strain."""
    if dim == 2:
        t = rng.uniform(0.0, 2.0 * np.pi, n)
        q = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        q[:, 0, 0], q[:, 0, 1], q[:, 1, 0], q[:, 1, 1] = np.cos(t), -np.sin(t), np.sin(t), np.cos(t)
        return q
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    return q * np.sign(np.linalg.det(q))[:, None, None]


def committed_state(material, rng, n):
    """A committed state: eps_bar_p from none to past the residual strength, per-point
    sigma_y0, a plastic strain history."""
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.choice([0.0, 1e-3, 0.01, 0.05], n)
    state["sigma_y0"][:] = SY * rng.uniform(0.5, 1.5, n)
    state["plastic_strain"][:] = sym(rng.normal(size=(n, 3, 3))) * 1e-3
    return state


def nonlocal_input(rng, state):
    """kappa_bar near a_n (small micro-forces) and far from it (beyond the strength: the
    floor of the regularised yield stress)."""
    n = state["eq_plastic_strain"].size
    spread = rng.choice([2e-3, 3e-2], n)
    return Nonlocal(state["eq_plastic_strain"] + rng.normal(size=n) * spread, CHI)


def rotated_stretches(rng, n, dim, scale):
    """R U (N, 3, 3): random rotations R of stretches U = 1 + sym(noise) ``scale``."""
    stretch = np.broadcast_to(np.eye(3), (n, 3, 3)) + sym(rng.normal(size=(n, 3, 3))) * scale
    if dim == 2:
        stretch[:, 2, :2] = stretch[:, :2, 2] = 0.0
    return rotations(rng, n, dim) @ stretch


def hencky_inputs(rng, n, dim, nn):
    """Increment gradients from elastic (1e-4) to large (2e-2), basis gradients, and a
    committed F_n (rotated stretches of 5e-2), be_n (an elastic one of up to 1e-3, below
    the yield strain) and v_n."""
    scale = rng.choice([1e-4, 5e-4, 3e-3, 2e-2], n)[:, None, None]
    grad = rng.normal(size=(n, dim, dim)) * scale
    G_n = rng.normal(size=(n, nn, dim))
    F_n = rotated_stretches(rng, n, dim, 0.05)
    Fe_n = rotated_stretches(rng, n, dim, rng.choice([0.0, 3e-4, 1e-3], n)[:, None, None])
    be_n = Fe_n @ Fe_n.transpose(0, 2, 1)
    return grad, G_n, F_n, be_n, rng.uniform(0.5, 2.0, n)


def assert_same(compiled, reference, keys):
    for key in keys:
        assert rel(getattr(compiled, key), getattr(reference, key)) < TOL, key
    assert list(compiled.state) == list(reference.state)
    for key in reference.state:
        assert rel(compiled.state[key], reference.state[key]) < TOL, key
    assert reference.coupling is not None and compiled.coupling is not None
    for key in COUPLING_KEYS:
        assert rel(getattr(compiled.coupling, key), getattr(reference.coupling, key)) < TOL, key


def cases(material, state, reference, kappa_bar):
    """Point counts of each case of the regularised return: elastic, flowed on the linear
    branch of sigma_y, at the residual strength, and on the floor of the regularised yield
    stress."""
    new = reference.state
    flowed = new["eq_plastic_strain"] > state["eq_plastic_strain"]
    floored = flowed & material.floored_by_regularisation(new, kappa_bar, CHI)
    residual = flowed & ~floored & material.at_residual_strength(new)
    return {"elastic": np.count_nonzero(~flowed),
            "linear": np.count_nonzero(flowed & ~floored & ~residual),
            "residual": np.count_nonzero(residual), "floored": np.count_nonzero(floored)}


def assert_every_case(count, n, name):
    """The points reach every case of the regularised return (:func:`cases`): elastic, the
    linear branch and the floor, and (softening) the residual strength."""
    assert count["elastic"] > 0.1 * n and count["linear"] > 0.1 * n, count
    assert count["floored"] > 0.01 * n, count
    if name == "softening":
        assert count["residual"] > 0.02 * n, count


@pytest.fixture
def counted(monkeypatch):
    """Calls of the compiled Hencky kernel from hencky_update: True for a regularised one."""
    calls = []
    real = kernels.hencky_von_mises

    def counting(*args, **kwargs):
        calls.append(len(args) > 12 and args[12] is not None)
        return real(*args, **kwargs)

    monkeypatch.setattr(hencky, "hencky_von_mises", counting)
    return calls


@pytest.mark.parametrize(("dim", "nn"), [(2, 9), (2, 16), (3, 27), (3, 64)])
@pytest.mark.parametrize("name", list(MATERIALS))
def test_regularised_hencky_equals_numpy(rng, counted, name, dim, nn):
    material = MATERIALS[name]()
    n = 2500
    args = hencky_inputs(rng, n, dim, nn)
    state = committed_state(material, rng, n)
    reg = nonlocal_input(rng, state)
    reference, compiled = both(
        material, lambda m: hencky_update(m, *args, state, dim, regularisation=reg))
    assert counted == [True]  # the compiled run took the regularised kernel, numpy did not
    assert_same(compiled, reference, HENCKY_KEYS)
    assert compiled.coupling.dkappa_dstrain.shape == (n, dim, dim)
    assert compiled.coupling.dstress_dkbar.shape == (n, dim, dim)
    assert_every_case(cases(material, state, reference, reg.kappa_bar), n, name)


@pytest.mark.parametrize("dim", [2, 3])
def test_regularised_hencky_repeated_eigenvalues_equal_numpy(rng, dim):
    """One step from the reference configuration with F = R diag(l1, l2, l3) R^T (or R diag
    F): uniaxial and equibiaxial stretches (two equal eigenvalues of b^e_tr), isotropic ones
    (three in 3D) and gaps of 1e-13 to 1e-4 around the Taylor branch of the divided
    differences, stretched far enough to flow."""
    material = MATERIALS["softening"]()
    diagonals = []
    for lam in (1.004, 0.996, 1.02, 0.98):
        diagonals += [(lam, 1.0, 1.0), (1.0, lam, 1.0), (lam, lam, 1.0)]
        if dim == 3:
            diagonals += [(1.0, 1.0, lam), (lam, lam, lam)]
    for gap in (1e-13, 1e-10, 1e-7, 1e-5, 1e-4):
        diagonals += [(1.01, 1.01 * (1 + gap), 0.99), (1.01, 1.01 * (1 + gap), 1.0)]
    F = np.array([np.diag(d) for d in diagonals])
    if dim == 2:
        F[:, 2, 2] = 1.0
    n0 = F.shape[0]
    reps = -(-SMALL // n0)
    q = rotations(rng, n0 * reps, dim)
    F = np.concatenate([F] * reps)
    half = F.shape[0] // 2
    F[:half] = q[:half] @ F[:half] @ q[:half].transpose(0, 2, 1)
    F[half:] = q[half:] @ F[half:]
    n = F.shape[0]
    grad = (F - np.eye(3))[:, :dim, :dim]
    G_n = rng.normal(size=(n, 9 if dim == 2 else 27, dim))
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    state = committed_state(material, rng, n)
    state["plastic_strain"][:] = 0.0
    reg = nonlocal_input(rng, state)
    args = (grad, G_n, eye, eye.copy(), np.ones(n))
    reference, compiled = both(
        material, lambda m: hencky_update(m, *args, state, dim, regularisation=reg))
    assert_same(compiled, reference, HENCKY_KEYS)
    count = cases(material, state, reference, reg.kappa_bar)
    assert count["linear"] > 0.1 * n and count["floored"] > 0.01 * n, count


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("name", list(MATERIALS))
def test_regularised_small_strain_equals_numpy(rng, name, dim):
    material = MATERIALS[name]()
    n = 3000
    state = committed_state(material, rng, n)
    reg = nonlocal_input(rng, state)
    strain = sym(rng.normal(size=(n, 3, 3))) * rng.choice([1e-4, 2e-3, 2e-2], n)[:, None, None]
    if dim == 2:
        strain[:, 2, :] = strain[:, :, 2] = 0.0
    reference, compiled = both(material, lambda m: m.update(strain, state, dim, reg))
    assert_same(compiled, reference, ("stress", "tangent", "elastic_strain"))
    assert compiled.coupling.dkappa_dstrain.shape == (n, dim, dim)
    assert_every_case(cases(material, state, reference, reg.kappa_bar), n, name)
    # without regularisation the kernel's coupling is not computed
    local = material.update(strain, state, dim)
    assert local.coupling is None


def test_dispatch(rng, counted, monkeypatch):
    """Regularised updates: below SMALL points numpy, from SMALL on the compiled kernels;
    ``compiled`` forces either; a subclass of VonMises runs numpy; linear elasticity, which
    has no regularised return, runs numpy, whose ``update_elastic`` refuses the input."""
    material = MATERIALS["softening"]()
    for n, expected in ((SMALL - 1, []), (SMALL, [True])):
        counted.clear()
        state = committed_state(material, rng, n)
        hencky_update(material, *hencky_inputs(rng, n, 2, 9), state, 2,
                      regularisation=nonlocal_input(rng, state))
        assert counted == expected
    for compiled, expected in ((True, [True]), (False, [])):
        counted.clear()
        state = committed_state(material, rng, 10)
        hencky_update(material, *hencky_inputs(rng, 10, 3, 27), state, 3, compiled=compiled,
                      regularisation=nonlocal_input(rng, state))
        assert counted == expected

    class Weaker(VonMises):
        def yield_stress(self, eq_plastic_strain, sigma_y0):
            return 0.5 * super().yield_stress(eq_plastic_strain, sigma_y0)

    sub = Weaker(E, NU, SY, hardening=-800.0, residual_yield=RESIDUAL)
    sub.compiled = True
    counted.clear()
    n = SMALL
    state = committed_state(sub, rng, n)
    hencky_update(sub, *hencky_inputs(rng, n, 2, 9), state, 2,
                  regularisation=nonlocal_input(rng, state))
    assert counted == []
    counted.clear()
    with pytest.raises(TypeError):
        hencky_update(LinearElastic(E, NU), *hencky_inputs(rng, n, 2, 9), {}, 2, compiled=True,
                      regularisation=Nonlocal(np.zeros(n), CHI))
    assert counted == []
    # small strain: VonMises.update_elastic calls von_mises_small with the shift
    small = []
    real = vm.von_mises_small
    monkeypatch.setattr(vm, "von_mises_small",
                        lambda *a, **k: small.append(a[-1] is not None) or real(*a, **k))
    for n, expected in ((SMALL - 1, []), (SMALL, [True])):
        small.clear()
        state = committed_state(material, rng, n)
        material.update(np.zeros((n, 3, 3)), state, 3, nonlocal_input(rng, state))
        assert small == expected


def test_errors_on_both_paths(rng):
    material = MATERIALS["softening"]()
    n = SMALL
    state = committed_state(material, rng, n)
    args = hencky_inputs(rng, n, 3, 27)
    strain = np.zeros((n, 3, 3))
    for compiled in (False, True):
        material.compiled = compiled
        for bad in (Nonlocal(np.zeros(n - 1), CHI), Nonlocal(np.zeros(n), 0.0)):
            with pytest.raises(GimpxError, match="kappa_bar of shape"):
                hencky_update(material, *args, state, 3, regularisation=bad)
            with pytest.raises(GimpxError, match="kappa_bar of shape"):
                material.update(strain, state, 3, bad)
        with pytest.raises(GimpxError, match="lacks"):
            hencky_update(material, *args, {}, 3, regularisation=Nonlocal(np.zeros(n), CHI))


def test_gradient_run_agrees_with_the_numpy_path(counted):
    """The finite-strain gradient model of a softening block (moving points): the same
    Newton iterations in every step and the stresses to 1e-11 relative, the compiled
    regularised Hencky kernel running every update of the compiled run."""
    solvers, calls = [], []
    for compiled in (False, True):
        counted.clear()
        problem = problems.shear_band_block(
            3, gradient=True, width=0.6, hardening=-20.0,
            displacements=[2.0e-3, 2.6e-3, 3.2e-3], empty_cells=1, residual_yield=0.3,
            move_points=True, finite_strain=True, imperfection=0.4)
        problem.scene.material.compiled = compiled
        solvers.append(problem.scene.run())
        calls.append(list(counted))
    reference, compiled = solvers
    iterations = [r.iterations for r in reference.history]
    assert [r.iterations for r in compiled.history] == iterations
    assert max(iterations) > 3  # plastic steps
    assert calls[0] == [] and len(calls[1]) >= sum(iterations) and all(calls[1])
    assert rel(compiled.points.stress, reference.points.stress) < 1e-11
    a = reference.points.state["eq_plastic_strain"]
    assert np.count_nonzero(a) > a.size // 2
    assert rel(compiled.points.state["eq_plastic_strain"], a) < 1e-10
