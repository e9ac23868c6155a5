"""Hencky finite-strain update: tensor log/exp and its derivative, the consistent tangent
against finite differences, objectivity, the small-strain limit, uniaxial stretch and path
independence of elasticity."""

import importlib

import numpy as np
import pytest

from gimpx.assembly import particle_force, particle_stiffness
from gimpx.errors import ConvergenceError, GimpxError
from gimpx.kinematics.hencky import (
    dlog_db,
    hencky_update,
    increment_gradient,
    log_divided_difference,
    sym_exp,
    sym_log,
)
from gimpx.materials import LinearElastic

E, NU = 1.0e4, 0.3


def rotation(axis, angle):
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def random_rotations(rng, n):
    return np.stack([rotation(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(n)])


def spd_with(eigenvalues, q):
    return np.einsum("pia,pa,pja->pij", q, eigenvalues, q)


def plane(tensors):
    """Make (N, 3, 3) tensors plane: zero xz, yz, zx, zy (the zz entry is kept)."""
    out = tensors.copy()
    out[:, 2, :2] = 0.0
    out[:, :2, 2] = 0.0
    return out


def update(material, G_n, du, F_n, be_n, v_n, state, dim):
    return hencky_update(material, increment_gradient(G_n, du), G_n, F_n, be_n, v_n, state, dim)


def force(r):
    return particle_force(r.gradients, r.stress, r.volume)


# -- tensor functions ---------------------------------------------------------------------------
def test_sym_log_exp_known_values_and_series(rng):
    lam = rng.uniform(0.3, 3.0, size=(5, 3))
    diag = np.einsum("pa,ab->pab", lam, np.eye(3))
    np.testing.assert_allclose(sym_log(diag), np.einsum("pa,ab->pab", np.log(lam), np.eye(3)),
                               rtol=0, atol=1e-14)
    q = random_rotations(rng, 5)
    b = spd_with(lam, q)
    np.testing.assert_allclose(sym_log(b), spd_with(np.log(lam), q), atol=1e-13)
    np.testing.assert_allclose(sym_exp(sym_log(b)), b, rtol=0, atol=1e-13 * np.abs(b).max())
    e = 0.5 * (b + b.transpose(0, 2, 1)) - 1.5 * np.eye(3)
    np.testing.assert_allclose(sym_log(sym_exp(e)), e, atol=1e-13)
    # power series of log(I + X) and exp(X), no spectral decomposition involved
    x = rng.normal(size=(4, 3, 3))
    x = 0.05 * (x + x.transpose(0, 2, 1))
    log_series = np.zeros_like(x)
    exp_series = np.broadcast_to(np.eye(3), x.shape).copy()
    power, factorial = np.broadcast_to(np.eye(3), x.shape).copy(), 1.0
    for k in range(1, 40):
        power = power @ x
        factorial *= k
        log_series += (-1) ** (k + 1) * power / k
        exp_series += power / factorial
    np.testing.assert_allclose(sym_log(np.eye(3) + x), log_series, rtol=0, atol=1e-15)
    np.testing.assert_allclose(sym_exp(x), exp_series, rtol=0, atol=1e-14)


def test_log_divided_difference_near_equal():
    a = np.array([2.0, 2.0, 2.0, 2.0, 1.0])
    b = a * (1.0 + np.array([0.0, 1e-13, 1e-9, 3e-6, 0.5]))
    got = log_divided_difference(a, b)
    expected = np.log(a / b) / (a - b + (a == b))  # only the last entry is well conditioned
    expected[:4] = 1.0 / np.sqrt(a[:4] * b[:4])  # logarithmic mean ~ geometric mean, O(x^2)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert np.all(np.isfinite(got))


def fd_dlog(b, h=1e-6):
    """Central differences of log b w.r.t. symmetric perturbations of b_kl."""
    out = np.zeros((b.shape[0], 3, 3, 3, 3))
    for k in range(3):
        for m in range(3):
            e = np.zeros((3, 3))
            e[k, m] += 0.5 * h
            e[m, k] += 0.5 * h
            out[:, :, :, k, m] = (sym_log(b + e) - sym_log(b - e)) / (2 * h)
    return out


@pytest.mark.parametrize("case", ["random", "two_equal", "nearly_equal", "identity"])
def test_dlog_db_against_finite_differences(rng, case):
    q = random_rotations(rng, 4)
    lam = {
        "random": rng.uniform(0.4, 2.5, size=(4, 3)),
        "two_equal": np.tile([1.7, 1.7, 0.6], (4, 1)),
        "nearly_equal": np.tile([1.7, 1.7 * (1 + 1e-9), 0.6], (4, 1)),
        "identity": np.ones((4, 3)),
    }[case]
    b = spd_with(lam, q)
    L = dlog_db(b)
    fd = fd_dlog(b)
    err = np.linalg.norm(L - fd) / np.linalg.norm(fd)
    assert err < 1e-6, err
    np.testing.assert_allclose(L, L.transpose(0, 1, 2, 4, 3), atol=1e-15)  # symmetric in kl
    if case == "identity":
        sym = 0.5 * (np.einsum("ik,jl->ijkl", np.eye(3), np.eye(3))
                     + np.einsum("il,jk->ijkl", np.eye(3), np.eye(3)))
        np.testing.assert_allclose(L, np.broadcast_to(sym, L.shape), atol=1e-15)


# -- the consistent tangent -----------------------------------------------------------------------
def von_mises_or_skip(sigma_y, hardening):
    try:
        module = importlib.import_module("gimpx.materials.von_mises")
    except ImportError:
        pytest.skip("gimpx.materials.von_mises is not available")
    cls = getattr(module, "VonMises", None)
    if cls is None:
        pytest.skip("gimpx.materials.von_mises has no VonMises")
    material = cls(E, NU, sigma_y, hardening)
    material.check()
    return material


def committed_state(rng, n, dim, elastic):
    """A nontrivial start of step: F_n with det != 1, be_n, v_n unrelated to det F_n."""
    F_n = np.eye(3) + 0.15 * rng.normal(size=(n, 3, 3))
    if dim == 2:
        F_n = plane(F_n)
        F_n[:, 2, 2] = 1.0
    if elastic:
        be_n = F_n @ F_n.transpose(0, 2, 1)
    else:
        be_n = spd_with(rng.uniform(0.8, 1.25, size=(n, 3)), random_rotations(rng, n))
        be_n = plane(be_n) if dim == 2 else be_n
    return F_n, be_n, rng.uniform(0.5, 2.0, size=n)


def fd_stiffness(material, G_n, du, F_n, be_n, v_n, state, dim, h=1e-6):
    n, nn, d = du.shape
    K = np.zeros((n, nn * d, nn * d))
    for c in range(nn * d):
        e = np.zeros(nn * d)
        e[c] = h
        e = e.reshape(nn, d)
        plus = force(update(material, G_n, du + e, F_n, be_n, v_n, state, dim))
        minus = force(update(material, G_n, du - e, F_n, be_n, v_n, state, dim))
        K[:, :, c] = (plus - minus) / (2 * h)
    return K


def tangent_error(material, rng, dim, nn, scale, elastic, n=3):
    """Relative error of the particle stiffness against central differences of the force,
    the stiffness, the trial elastic left Cauchy-Green tensor, the response and the largest
    eigenvalue magnitude of grad du (the size of the strain)."""
    G_n = rng.normal(size=(n, nn, dim))
    F_n, be_n, v_n = committed_state(rng, n, dim, elastic)
    du = scale * rng.normal(size=(n, nn, dim))
    state = material.initial_state(n)
    r = update(material, G_n, du, F_n, be_n, v_n, state, dim)
    K = particle_stiffness(r.gradients, r.tangent, r.volume)
    fd = fd_stiffness(material, G_n, du, F_n, be_n, v_n, state, dim)
    err = np.linalg.norm(K - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    grad = increment_gradient(G_n, du)
    dF = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    dF[:, :dim, :dim] += grad
    b_tr = dF @ be_n @ dF.transpose(0, 2, 1)
    return err, K, b_tr, r, np.abs(np.linalg.eigvals(grad)).max()


@pytest.mark.parametrize("dim,nn", [(2, 4), (2, 9), (3, 8)])
def test_tangent_linear_elastic_against_fd(rng, dim, nn):
    err, K, b_tr, r, strain = tangent_error(LinearElastic(E, NU), rng, dim, nn, 0.06, True)
    assert 0.1 < strain < 0.6, strain  # finite strain, not the small-strain limit
    assert np.all(err < 1e-5), err
    np.testing.assert_allclose(r.be, b_tr, atol=1e-12)  # elastic: be = trial
    # hyperelastic: the stiffness is the Hessian of the stored energy
    sym = np.linalg.norm(K - K.transpose(0, 2, 1), axis=(1, 2)) / np.linalg.norm(K, axis=(1, 2))
    assert np.all(sym < 1e-12), sym


@pytest.mark.parametrize("hardening", [0.0, 0.05 * E])
@pytest.mark.parametrize("dim,nn", [(2, 9), (3, 8)])
def test_tangent_von_mises_against_fd(rng, dim, nn, hardening):
    material = von_mises_or_skip(0.01 * E, hardening)
    err, _, b_tr, r, strain = tangent_error(material, rng, dim, nn, 0.06, False)
    # plastic flow happened at every point: be differs from the trial tensor
    change = np.linalg.norm(r.be - b_tr, axis=(1, 2)) / np.linalg.norm(b_tr, axis=(1, 2))
    assert np.all(change > 1e-3), change
    assert 0.1 < strain < 0.6, strain
    assert np.all(err < 1e-5), err


# -- physics --------------------------------------------------------------------------------------
def test_rigid_rotation_is_stress_free_and_objective(rng):
    material = LinearElastic(E, NU)
    n = 2
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    R = rotation([0, 0, 1], np.pi / 3)
    grad = np.broadcast_to((R - np.eye(3))[:2, :2], (n, 2, 2))
    G_n = rng.normal(size=(n, 4, 2))
    r = hencky_update(material, grad, G_n, eye, eye, np.ones(n), {}, 2)
    assert np.abs(r.stress).max() < 1e-12 * E
    np.testing.assert_allclose(r.volume, 1.0, rtol=1e-14)
    # pre-stretched (with shear), committed, then rotated rigidly: sigma -> R sigma R^T
    for dim, R in ((2, rotation([0, 0, 1], np.pi / 3)),
                   (3, rotation(rng.normal(size=3), 1.1))):
        grad1 = 0.2 * rng.normal(size=(n, dim, dim))
        G_n = rng.normal(size=(n, 8, dim))
        s1 = hencky_update(material, grad1, G_n, eye, eye, np.ones(n), {}, dim)
        grad2 = np.broadcast_to((R - np.eye(3))[:dim, :dim], (n, dim, dim))
        s2 = hencky_update(material, grad2, s1.gradients, s1.F, s1.be, s1.volume, {}, dim)
        rotated = R @ s1.stress @ R.T
        assert np.abs(s2.stress - rotated).max() < 1e-12 * np.abs(s1.stress).max()
        np.testing.assert_allclose(s2.volume, s1.volume, rtol=1e-13)


@pytest.mark.parametrize("dim", [2, 3])
def test_small_strain_limit(rng, dim):
    material = LinearElastic(E, NU)
    n = 4
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    grad = 1e-7 * rng.normal(size=(n, dim, dim))
    r = hencky_update(material, grad, rng.normal(size=(n, 4, dim)), eye, eye, np.ones(n), {},
                      dim)
    eps = np.zeros((n, 3, 3))
    eps[:, :dim, :dim] = 0.5 * (grad + grad.transpose(0, 2, 1))
    small = material.update(eps, {}, dim).stress
    err = np.linalg.norm(r.stress - small, axis=(1, 2)) / np.linalg.norm(small, axis=(1, 2))
    assert np.all(err < 1e-6), err


@pytest.mark.parametrize("dim", [2, 3])
def test_uniaxial_stretch(dim):
    material = LinearElastic(E, 0.0)
    stretch = np.array([0.5, 0.9, 1.0, 1.3, 2.0])
    n = stretch.size
    eye = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    grad = np.zeros((n, dim, dim))
    grad[:, 0, 0] = stretch - 1.0
    G_n = np.ones((n, 4, dim))
    r = hencky_update(material, grad, G_n, eye, eye, np.full(n, 2.0), {}, dim)
    np.testing.assert_allclose(r.kirchhoff[:, 0, 0], E * np.log(stretch), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(r.stress[:, 0, 0], E * np.log(stretch) / stretch, rtol=1e-12,
                               atol=1e-9)
    others = r.stress.copy()
    others[:, 0, 0] = 0.0
    assert np.abs(others).max() < 1e-12 * E
    np.testing.assert_allclose(r.volume, 2.0 * stretch, rtol=1e-14)
    np.testing.assert_allclose(r.gradients[:, :, 0], np.repeat(1.0 / stretch[:, None], 4, axis=1),
                               rtol=1e-14)


@pytest.mark.parametrize("dim,nn", [(2, 9), (3, 8)])
def test_two_increments_equal_one(rng, dim, nn):
    material = LinearElastic(E, NU)
    n = 3
    G_n = rng.normal(size=(n, nn, dim))
    F_n, be_n, v_n = committed_state(rng, n, dim, elastic=True)
    du1, du2 = 0.04 * rng.normal(size=(2, n, nn, dim))
    s1 = update(material, G_n, du1, F_n, be_n, v_n, {}, dim)
    s2 = update(material, s1.gradients, du2, s1.F, s1.be, s1.volume, {}, dim)
    one = update(material, G_n, du1 + du2, F_n, be_n, v_n, {}, dim)
    scale = np.abs(one.stress).max()
    assert scale > 1e-2 * E
    assert np.abs(s2.stress - one.stress).max() < 1e-10 * scale
    assert np.abs(s2.be - one.be).max() < 1e-10
    np.testing.assert_allclose(s2.F, one.F, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s2.volume, one.volume, rtol=1e-12)
    np.testing.assert_allclose(s2.gradients, one.gradients, rtol=0, atol=1e-10)
    f2, f1 = force(s2), force(one)
    assert np.abs(f2 - f1).max() < 1e-10 * np.abs(f1).max()
    assert np.abs(s2.tangent - one.tangent).max() < 1e-10 * np.abs(one.tangent).max()


# -- errors ---------------------------------------------------------------------------------------
def test_errors(rng):
    material = LinearElastic(E, NU)
    eye = np.broadcast_to(np.eye(3), (1, 3, 3)).copy()
    with pytest.raises(GimpxError, match="finite strain needs a 2D or 3D grid"):
        hencky_update(material, np.zeros((1, 1, 1)), np.ones((1, 2, 1)), eye, eye, np.ones(1),
                      {}, 1)
    inverted = np.array([[[-2.0, 0.0], [0.0, 0.0]]])  # dF_xx = -1
    with pytest.raises(ConvergenceError, match="inverted"):
        hencky_update(material, inverted, np.ones((1, 4, 2)), eye, eye, np.ones(1), {}, 2)
    with pytest.raises(ConvergenceError, match="NaN"):
        hencky_update(material, np.full((1, 2, 2), np.nan), np.ones((1, 4, 2)), eye, eye,
                      np.ones(1), {}, 2)
