"""The compiled material updates against their numpy references (1e-12 relative to the largest
entry): small-strain von Mises in 1D, plane strain and 3D (elastic and plastic points,
hardening, softening to the residual floor, per-point sigma_y0), linear elasticity, and the
whole Hencky update (random states, rotations of F, repeated and nearly repeated eigenvalues
of b^e); closed forms of the compiled Hencky update; the dispatch (size, the ``compiled``
switch, user materials on the numpy path); and whole runs that agree with the numpy path to
round-off with the same Newton iterations."""

import numpy as np
import pytest
from conftest import both, rel, sym

import gimpx
from gimpx.dispatch import SMALL, use_compiled
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.kinematics import hencky
from gimpx.kinematics.hencky import hencky_update, hencky_update_numpy
from gimpx.materials import LinearElastic, Material, MaterialResponse, VonMises, kernels
from gimpx.problems import compression_block

pytestmark = pytest.mark.skipif(kernels.numba is None, reason="needs numba")

TOL = 1e-12
E, NU, SY = 1.0e4, 0.3, 20.0


def rotation(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_rotations(rng, n, dim=3):
    if dim == 2:
        t = rng.uniform(0, 2 * np.pi, n)
        q = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        q[:, 0, 0], q[:, 0, 1], q[:, 1, 0], q[:, 1, 1] = np.cos(t), -np.sin(t), np.sin(t), np.cos(t)
        return q
    return np.stack([rotation(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(n)])


def softening():
    """Softening to a residual floor: H < 0, residual 0.25 sigma_y."""
    return VonMises(E, NU, SY, hardening=-800.0, residual_yield=0.25 * SY)


MATERIALS = {
    "perfect": lambda: VonMises(E, NU, SY),
    "hardening": lambda: VonMises(E, NU, SY, hardening=500.0),
    "softening": softening,
}


def vm_state(material, rng, n):
    """A committed state: some points far along the softening branch (at the floor), per-point
    sigma_y0, some plastic strain history."""
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.choice([0.0, 1e-3, 0.05, 1.0], n)
    state["sigma_y0"][:] = SY * rng.uniform(0.5, 1.5, n)
    ep = rng.normal(size=(n, 3, 3)) * 1e-3
    state["plastic_strain"][:] = 0.5 * (ep + ep.transpose(0, 2, 1))
    return state


def assert_same(compiled, reference, keys):
    for key in keys:
        assert rel(getattr(compiled, key), getattr(reference, key)) < TOL, key
    assert list(compiled.state) == list(reference.state)
    for key in reference.state:
        assert rel(compiled.state[key], reference.state[key]) < TOL, key


# -- small strain ------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("name", list(MATERIALS))
def test_small_strain_von_mises_equals_numpy(rng, dim, name):
    material = MATERIALS[name]()
    n = 3000
    state = vm_state(material, rng, n)
    scale = rng.choice([1e-4, 2e-3, 2e-2], n)[:, None, None]  # elastic and plastic points
    strain = sym(rng.normal(size=(n, 3, 3))) * scale
    if dim == 2:
        strain[:, 2, :] = strain[:, :, 2] = 0.0
    reference, compiled = both(material, lambda m: m.update(strain, state, dim))
    assert_same(compiled, reference, ("stress", "tangent", "elastic_strain"))
    a, a_n = reference.state["eq_plastic_strain"], state["eq_plastic_strain"]
    assert 0.2 * n < np.count_nonzero(a > a_n) < 0.9 * n  # both branches are covered
    if name == "softening":  # some points end on the residual floor
        floor = state["sigma_y0"] + material.hardening * a <= material.residual_yield
        assert np.count_nonzero(floor & (a > a_n)) > 10


def test_small_strain_von_mises_on_the_yield_surface(rng):
    """Points exactly on the yield surface (the committed state of a plastic point) take the
    plastic branch with zero flow in both paths: the elasto-plastic tangent."""
    material = VonMises(E, NU, SY, hardening=300.0)
    n = 2500
    state = material.initial_state(n)
    strain = sym(rng.normal(size=(n, 3, 3))) * 1e-2
    first = material.update(strain, state, 3)
    state = first.state
    reference, compiled = both(material, lambda m: m.update(strain, state, 3))
    assert_same(compiled, reference, ("stress", "tangent", "elastic_strain"))
    assert np.allclose(compiled.state["eq_plastic_strain"], state["eq_plastic_strain"],
                       rtol=1e-12)
    # 1 : C : 1 = 9 K whatever the (deviatoric) return; the elasto-plastic tangent differs
    # from the elastic one at the points that yielded
    bulk = np.einsum("piikk->p", compiled.tangent)
    assert np.allclose(bulk, 9.0 * material.bulk_modulus, rtol=1e-12)
    yielded = first.state["eq_plastic_strain"] > 0
    assert np.count_nonzero(yielded) > n // 4
    elastic = VonMises(E, NU, 1e30).update(strain, VonMises(E, NU, 1e30).initial_state(n), 3)
    softer = np.einsum("pijij->p", elastic.tangent - compiled.tangent)
    assert np.all(softer[yielded] > 1.0) and np.allclose(softer[~yielded], 0.0, atol=1e-9)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_small_strain_linear_elastic_equals_numpy(rng, dim):
    material = LinearElastic(E, NU)
    n = 2500
    strain = sym(rng.normal(size=(n, 3, 3))) * 1e-3
    reference, compiled = both(material, lambda m: m.update(strain, {}, dim))
    assert rel(compiled.stress, reference.stress) < TOL
    assert np.array_equal(compiled.tangent, reference.tangent)
    assert compiled.state == {} and compiled.elastic_strain is None


def test_one_d_softening_limit_is_refused_on_both_paths():
    material = VonMises(E, 0.0, SY, hardening=-1.5 * E)  # -3 mu = -1.5 E: fine in 3D only
    state = material.initial_state(3000)
    strain = np.zeros((3000, 3, 3))
    for compiled in (False, True):
        material.compiled = compiled
        with pytest.raises(GimpxError, match="must exceed -E"):
            material.update(strain, state, 1)


# -- Hencky ------------------------------------------------------------------------------------
def hencky_inputs(rng, n, dim, scale=None):
    """Increment gradients, basis gradients and a committed F_n, be_n, v_n (rotated); the
    strains of the points range from elastic (1e-4) to large (0.1) unless ``scale`` is given."""
    nn = 9 if dim == 2 else 27
    if scale is None:
        scale = rng.choice([1e-4, 5e-4, 2e-2, 0.1], n)[:, None, None]
    grad = rng.normal(size=(n, dim, dim)) * scale
    G_n = rng.normal(size=(n, nn, dim))
    stretch = np.broadcast_to(np.eye(3), (n, 3, 3)) + sym(rng.normal(size=(n, 3, 3))) * scale
    if dim == 2:
        stretch[:, 2, :2] = stretch[:, :2, 2] = 0.0
    F_n = random_rotations(rng, n, dim) @ stretch
    be_n = F_n @ F_n.transpose(0, 2, 1)
    v_n = rng.uniform(0.5, 2.0, n)
    return grad, G_n, F_n, be_n, v_n


HENCKY_KEYS = ("stress", "tangent", "gradients", "volume", "be", "F", "kirchhoff",
               "elastic_strain")


def hencky_both(material, args, state, dim):
    return both(material, lambda m: hencky_update(m, *args, state, dim))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ["elastic", *MATERIALS])
def test_hencky_equals_numpy(rng, dim, name):
    material = LinearElastic(E, NU) if name == "elastic" else MATERIALS[name]()
    n = 2500
    args = hencky_inputs(rng, n, dim)
    state = vm_state(material, rng, n) if name != "elastic" else {}
    reference, compiled = hencky_both(material, args, state, dim)
    assert_same(compiled, reference, HENCKY_KEYS)
    if name != "elastic":
        plastic = reference.state["eq_plastic_strain"] > state["eq_plastic_strain"]
        assert 0.1 * n < np.count_nonzero(plastic) < 0.95 * n


def repeated_cases(dim):
    """Deformation gradients F (one load step from the reference) whose b^e has repeated or
    nearly repeated eigenvalues: pure rotations (b = I), uniaxial stretch (two equal),
    equibiaxial, isotropic, and gaps of 1e-13 to 1e-4 (both sides of the Taylor branch)."""
    cases = [np.eye(3)]
    for angle in (0.3, 1.0, np.pi / 2, 2.5):
        cases.append(rotation([0, 0, 1], angle) if dim == 2
                     else rotation([1.0, 2.0, -0.5], angle))
    for lam in (1.2, 0.8, 1.0 + 1e-9):
        cases.append(np.diag([lam, 1.0, 1.0]))
        cases.append(np.diag([1.0, lam, 1.0]))
        cases.append(np.diag([lam, lam, 1.0]))
        if dim == 3:
            cases.append(np.diag([lam, lam, lam]))
    for gap in (1e-13, 1e-10, 1e-7, 3e-6, 1e-5, 2e-5, 1e-4):
        cases.append(np.diag([1.1, 1.1 * (1 + gap), 0.9]))
        cases.append(np.diag([1.1, 1.1 * (1 + gap), 1.1 * (1 - gap)]) if dim == 3
                     else np.diag([1.1, 1.1 * (1 + gap), 1.0]))
    out = []
    for f in cases:
        for angle in (0.0, 0.7, 2.0):  # rotated copies: the eigenbasis is not the grid's
            r = rotation([0, 0, 1], angle) if dim == 2 else rotation([0.3, -1.0, 0.2], angle)
            out.append(r @ f @ r.T if angle else f)
            out.append(r @ f)
    return np.array(out)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ["elastic", "hardening", "softening"])
def test_hencky_repeated_eigenvalues_equal_numpy(rng, dim, name):
    material = LinearElastic(E, NU) if name == "elastic" else MATERIALS[name]()
    F = repeated_cases(dim)
    reps = -(-SMALL // F.shape[0])
    F = np.concatenate([F] * reps)
    n = F.shape[0]
    nn = 9 if dim == 2 else 27
    grad = (F - np.eye(3))[:, :dim, :dim]
    G_n = rng.normal(size=(n, nn, dim))
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    state = vm_state(material, rng, n) if name != "elastic" else {}
    if state:
        state["plastic_strain"][:] = 0.0
    args = (grad, G_n, eye, eye.copy(), np.ones(n))
    reference, compiled = hencky_both(material, args, state, dim)
    assert_same(compiled, reference, HENCKY_KEYS)
    # a pure rotation from the reference configuration is stress free
    rotations = np.flatnonzero(np.all(np.isclose(np.einsum("pij,pkj->pik", F, F), np.eye(3),
                                                 rtol=0.0, atol=1e-14), axis=(1, 2)))
    assert rotations.size > 5
    assert np.abs(compiled.stress[rotations]).max() < 1e-12 * E


def test_hencky_uniaxial_stretch_closed_form():
    """Compiled linear elastic Hencky under F = diag(l, 1, 1): tau_xx = (lam + 2 mu) log l,
    tau_yy = tau_zz = lam log l, sigma = tau / l; the force v sigma G = v_n sigma G_n gives
    A_xxxx = d sigma_xx / d log l = (lam + 2 mu) / l - sigma_xx."""
    material = LinearElastic(E, NU)
    lam_, mu = material.lame
    stretch = np.linspace(0.6, 1.6, SMALL)
    n = stretch.size
    grad = np.zeros((n, 2, 2))
    grad[:, 0, 0] = stretch - 1.0
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    r = hencky_update(material, grad, np.ones((n, 4, 2)), eye, eye.copy(), np.ones(n), {}, 2,
                      compiled=True)
    log = np.log(stretch)
    assert np.allclose(r.kirchhoff[:, 0, 0], (lam_ + 2 * mu) * log, rtol=1e-13, atol=1e-10)
    assert np.allclose(r.kirchhoff[:, 1, 1], lam_ * log, rtol=1e-13, atol=1e-10)
    assert np.allclose(r.kirchhoff[:, 2, 2], lam_ * log, rtol=1e-13, atol=1e-10)
    assert np.allclose(r.stress[:, 0, 0], (lam_ + 2 * mu) * log / stretch, rtol=1e-13,
                       atol=1e-10)
    assert np.allclose(r.tangent[:, 0, 0, 0, 0], (lam_ + 2 * mu) / stretch - r.stress[:, 0, 0],
                       rtol=1e-12)
    assert np.allclose(r.volume, stretch, rtol=1e-15)
    assert np.allclose(r.gradients[:, :, 0], 1.0 / stretch[:, None], rtol=1e-15)
    assert np.allclose(r.be[:, 0, 0], stretch**2, rtol=1e-14)


def test_hencky_tangent_is_the_derivative_of_the_force(rng):
    """The compiled tangent against central differences of the compiled internal force
    f_ai = v sigma_ij G_aj (plastic points, 3D): perturbing grad_du_kl by e is the spatial
    increment dh_km = e dF^-1_lm, and df_ai = v G_aj A_ijkm dh_km."""
    material = VonMises(E, NU, SY, hardening=200.0)
    n = SMALL
    grad, G_n, F_n, be_n, v_n = hencky_inputs(rng, n, 3, scale=0.02)
    state = material.initial_state(n)
    base = hencky_update(material, grad, G_n, F_n, be_n, v_n, state, 3, compiled=True)
    assert np.count_nonzero(base.state["eq_plastic_strain"]) > n // 2
    dF_inv = np.linalg.inv(np.eye(3) + grad)
    h = 1e-7

    def force(g):
        r = hencky_update(material, g, G_n, F_n, be_n, v_n, state, 3, compiled=True)
        return np.einsum("p,pij,paj->pai", r.volume, r.stress, r.gradients)

    for k in range(3):
        for l in range(3):
            plus, minus = grad.copy(), grad.copy()
            plus[:, k, l] += h
            minus[:, k, l] -= h
            fd = (force(plus) - force(minus)) / (2 * h)
            pred = np.einsum("p,paj,pijm,pm->pai", base.volume, base.gradients,
                             base.tangent[:, :, :, k, :], dF_inv[:, l, :])
            assert np.abs(fd - pred).max() < 1e-6 * np.abs(pred).max(), (k, l)


# -- dispatch, user materials, errors ----------------------------------------------------------
def test_close_threshold_is_the_references():
    assert kernels.CLOSE == hencky._CLOSE


class Doubled(LinearElastic):
    """A user material derived from LinearElastic: twice its stress (numpy only)."""

    def update_elastic(self, strain, state, dim):
        r = super().update_elastic_numpy(strain, state, dim)
        return MaterialResponse(2.0 * r.stress, 2.0 * r.tangent)


class Neo(Material):
    """A user material that is not a gimpx class at all."""

    def update_elastic(self, strain, state, dim):
        return LinearElastic(E, NU).update_elastic_numpy(strain, state, dim)


def test_user_materials_take_the_numpy_path(rng):
    n = 2 * SMALL
    args = hencky_inputs(rng, n, 2)
    doubled = Doubled(E, NU)
    assert doubled.kernel_parameters() is None
    plain = hencky_update_numpy(LinearElastic(E, NU), *args, {}, 2)
    for compiled in (None, True):
        r = hencky_update(doubled, *args, {}, 2, compiled=compiled)
        assert rel(r.kirchhoff, 2.0 * plain.kirchhoff) < 1e-14
        r = hencky_update(Neo(), *args, {}, 2, compiled=compiled)
        assert rel(r.kirchhoff, plain.kirchhoff) < 1e-14


def test_dispatch_by_size(monkeypatch, rng):
    """Below SMALL points the numpy reference runs, from SMALL on the compiled kernel."""
    calls = []
    real = kernels.hencky_von_mises
    monkeypatch.setattr(hencky, "hencky_von_mises",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    material = LinearElastic(E, NU)
    for n, expected in ((SMALL - 1, 0), (SMALL, 1)):
        calls.clear()
        hencky_update(material, *hencky_inputs(rng, n, 2), {}, 2)
        assert len(calls) == expected and use_compiled(n, None) == bool(expected)
    calls.clear()
    hencky_update(material, *hencky_inputs(rng, 10, 2), {}, 2, compiled=True)
    assert len(calls) == 1


def test_compiled_hencky_errors(rng):
    material = VonMises(E, NU, SY)
    n = SMALL
    grad, G_n, F_n, be_n, v_n = hencky_inputs(rng, n, 3)
    state = material.initial_state(n)
    bad = grad.copy()
    bad[7] = -2.0 * np.eye(3)
    for compiled in (False, True):
        with pytest.raises(ConvergenceError, match="1 material point.s. inverted in the step"):
            hencky_update(material, bad, G_n, F_n, be_n, v_n, state, 3, compiled=compiled)
    be_bad = be_n.copy()
    be_bad[3] = -np.eye(3)
    for compiled in (False, True):
        with pytest.raises(ConvergenceError, match="not positive definite at 1 point"):
            hencky_update(material, grad, G_n, F_n, be_bad, v_n, state, 3, compiled=compiled)
    F_bad = F_n.copy()
    F_bad[5] = np.nan
    be_bad = be_n.copy()
    be_bad[5] = np.nan
    with pytest.raises(ConvergenceError, match="NaN or Inf"):
        hencky_update(material, grad, G_n, F_bad, be_bad, v_n, state, 3, compiled=True)
    with pytest.raises(GimpxError, match="lacks"):
        hencky_update(material, grad, G_n, F_n, be_n, v_n, {}, 3, compiled=True)


# -- whole runs --------------------------------------------------------------------------------
def run_pair(make):
    """The same scene run with the numpy and the compiled material updates."""
    out = []
    for compiled in (False, True):
        problem = make()
        problem.scene.material.compiled = compiled
        solver = problem.scene.run()
        out.append(solver)
    return out


@pytest.mark.parametrize("finite", [False, True])
def test_runs_agree_with_the_numpy_path(finite):
    """A plastic compression block (small strain and Hencky): stresses to 1e-12 relative,
    state to round-off, and the same Newton iterations in every step."""
    def make():
        problem = compression_block("ugimp", E=1e4, sigma_y=10.0, hardening=100.0,
                                    cells=(4, 4), factors=(0.5, 2.0, 6.0, 12.0))
        if finite:
            problem.scene.effects.append(gimpx.FiniteStrain())
        return problem

    reference, compiled = run_pair(make)
    assert [r.iterations for r in compiled.history] == [r.iterations for r in reference.history]
    assert rel(compiled.points.stress, reference.points.stress) < TOL
    a = reference.points.state["eq_plastic_strain"]
    assert np.count_nonzero(a) == a.size
    assert rel(compiled.points.state["eq_plastic_strain"], a) < 1e-10
