"""Mohr-Coulomb: element tests against closed forms (triaxial compression and extension,
plane strain, dilatancy), the edge and apex returns, the consistent tangent against finite
differences in every return region (small strain and through the Hencky update), a
plane-strain block in the solver, parameter and TOML checks."""

import numpy as np
import pytest

from gimpx import BackgroundGrid, Dirichlet, Loading, MaterialPoints, Scene
from gimpx.assembly import particle_force, particle_stiffness
from gimpx.errors import GimpxError
from gimpx.kinematics.hencky import hencky_update, increment_gradient
from gimpx.materials import MohrCoulomb
from gimpx.materials.mohr_coulomb import (
    APEX,
    EDGE_COMPRESSION,
    EDGE_EXTENSION,
    ELASTIC,
    MAIN_PLANE,
)
from gimpx.solver import Solver

E, NU, C = 1.0e4, 0.3, 10.0
K_BULK = E / (3 * (1 - 2 * NU))


def n_phi(phi_deg):
    """N_phi = (1 + sin phi) / (1 - sin phi), written out by hand."""
    s = np.sin(np.radians(phi_deg))
    return (1 + s) / (1 - s)


def drive(material, controls, steps, p0, state=None):
    """Mixed strain/stress control of one material point (3D, diagonal tensors).

    Starts from the isotropic stress -p0 (elastic strain -p0 / (3K) I, through the material),
    then for each step adds the strain increments ``controls`` (dict axis -> d eps per step)
    on the strain-controlled axes; the other diagonal stresses are held at -p0 by Newton on
    their strains with the material's own tangent. Returns the list of (strain, stress, state)
    after each step."""
    K = material.bulk_modulus
    eps = np.zeros((1, 3, 3))
    eps[0] = -p0 / (3 * K) * np.eye(3)
    state = material.initial_state(1) if state is None else state
    free = [i for i in range(3) if i not in controls]
    out = []
    for _ in range(steps):
        for i, d in controls.items():
            eps[0, i, i] += d
        for _ in range(50):
            r = material.update(eps, state, 3)
            res = np.array([r.stress[0, i, i] + p0 for i in free])
            if np.abs(res).max() < 1e-12 * max(p0, C):
                break
            J = np.array([[r.tangent[0, i, i, j, j] for j in free] for i in free])
            du = np.linalg.solve(J, -res)
            for k, j in enumerate(free):
                eps[0, j, j] += du[k]
        else:
            raise AssertionError("element Newton did not converge")
        state = r.state
        out.append((eps.copy(), r.stress.copy(), state))
    return out


# -- closed forms ------------------------------------------------------------------------------
def test_closed_forms_by_hand():
    """N_phi and the Coulomb line against the Mohr circle touching the strength envelope."""
    phi, c, s3 = 30.0, 2.0, -5.0
    s1 = s3 * n_phi(phi) - 2 * c * np.sqrt(n_phi(phi))  # the axial (most compressive) stress
    # Mohr circle through (s1, s3): centre m, radius r; tangent to tau = c - sigma tan(phi)
    m, r = 0.5 * (s1 + s3), 0.5 * (s3 - s1)
    t = np.radians(phi)
    assert r == pytest.approx((c - m * np.tan(t)) * np.cos(t), rel=1e-13)
    assert n_phi(30.0) == pytest.approx(3.0, rel=1e-14)


@pytest.mark.parametrize("phi,psi", [(30.0, 30.0), (30.0, 5.0), (20.0, 0.0)])
def test_triaxial_compression_limit(phi, psi):
    """Radial stress -p0, axial compression: the axial stress reaches -p0 N - 2 c sqrt(N) on
    the triaxial-compression edge (s1 = s2) and stays there (measured error < 1e-14)."""
    p0 = 50.0
    m = MohrCoulomb(E, NU, C, phi, psi)
    m.check()
    path = drive(m, {0: -2e-4}, 80, p0)
    limit = -p0 * n_phi(phi) - 2 * C * np.sqrt(n_phi(phi))
    axial = np.array([s[0, 0, 0] for _, s, _ in path])
    assert axial[0] > 0.5 * limit  # elastic first: the check can fail
    assert np.abs(axial[-10:] / limit - 1).max() < 1e-12
    eps, state_n = path[-1][0], path[-2][2]  # the trial of the last step
    region = m.regions(eps - state_n["plastic_strain"], state_n)[0]
    # without dilation the flow on the edge is not unique: the element Newton may find the
    # main-plane solution with sigma_1 = sigma_2 as well
    assert region == EDGE_COMPRESSION or (psi == 0.0 and region == MAIN_PLANE)


@pytest.mark.parametrize("phi,psi", [(30.0, 30.0), (25.0, 10.0)])
def test_triaxial_extension_limit(phi, psi):
    """Radial stress -p0, axial extension: the axial stress reaches -p0 / N + 2 c / sqrt(N)
    on the triaxial-extension edge (s2 = s3)."""
    p0 = 50.0
    m = MohrCoulomb(E, NU, C, phi, psi)
    path = drive(m, {0: 2e-4}, 80, p0)
    limit = -p0 / n_phi(phi) + 2 * C / np.sqrt(n_phi(phi))
    axial = np.array([s[0, 0, 0] for _, s, _ in path])
    assert np.abs(axial[-10:] / limit - 1).max() < 1e-12
    eps, state_n = path[-1][0], path[-2][2]  # the trial of the last step
    assert m.regions(eps - state_n["plastic_strain"], state_n)[0] == EDGE_EXTENSION


@pytest.mark.parametrize("phi,psi", [(30.0, 30.0), (30.0, 10.0), (20.0, 0.0)])
def test_plane_strain_limit_and_dilatancy(phi, psi):
    """sigma_xx = -p0, eps_zz = 0, eps_yy decreasing: the main plane (sigma_zz intermediate),
    sigma_yy = -p0 N - 2 c sqrt(N), no plastic eps_zz, and the dilatancy ratio
    d eps_v^p / d gamma^p = sin(psi) with gamma^p = eps_xx^p - eps_yy^p."""
    p0 = 30.0
    m = MohrCoulomb(E, NU, C, phi, psi)
    K = m.bulk_modulus
    # start isotropic, then hold eps_zz and drive eps_yy
    path = drive(m, {1: -2e-4, 2: 0.0}, 60, p0)
    syy = np.array([s[0, 1, 1] for _, s, _ in path])
    limit = -p0 * n_phi(phi) - 2 * C * np.sqrt(n_phi(phi))
    assert np.abs(syy[-10:] / limit - 1).max() < 1e-12
    ep_a, ep_b = path[-5][2]["plastic_strain"][0], path[-1][2]["plastic_strain"][0]
    d = ep_b - ep_a
    assert abs(d[2, 2]) < 1e-12 * abs(d[1, 1])
    ratio = np.trace(d) / (d[0, 0] - d[1, 1])
    assert ratio == pytest.approx(np.sin(np.radians(psi)), abs=1e-10)
    sxx, szz = path[-1][1][0, 0, 0], path[-1][1][0, 2, 2]
    assert sxx > szz > syy[-1]
    eps, state_n = path[-1][0], path[-2][2]  # the trial of the last step
    assert m.regions(eps - state_n["plastic_strain"], state_n)[0] == MAIN_PLANE
    del K


def test_cohesion_hardening_and_residual():
    """With H the triaxial limit follows c(a): axial = -p0 N - 2 c(a) sqrt(N) with
    c(a) = max(c0 + H a, c_r), a from the state (hardening and softening to the floor)."""
    p0, phi = 20.0, 30.0
    for H, c_r in ((200.0, 0.0), (-250.0, 4.0)):
        m = MohrCoulomb(E, NU, C, phi, 10.0, hardening=H, residual_cohesion=c_r)
        m.check()
        path = drive(m, {0: -2e-4}, 120, p0)
        for _, s, st in path[40:]:
            a = st["eq_plastic_strain"][0]
            c = max(C + H * a, c_r)
            expected = -p0 * n_phi(phi) - 2 * c * np.sqrt(n_phi(phi))
            assert s[0, 0, 0] == pytest.approx(expected, rel=1e-11)
        a_end = path[-1][2]["eq_plastic_strain"][0]
        if H < 0:
            assert C + H * a_end < c_r  # the floor was reached
        else:
            assert H * a_end > 0.05 * C  # hardened measurably


# -- return regions ----------------------------------------------------------------------------
def principal_planes(stress, phi, c):
    """f_13, f_12, f_23 of the ordered principal stresses, by hand."""
    s = np.sort(np.linalg.eigvalsh(stress))[:, ::-1]
    sp, cp = np.sin(np.radians(phi)), np.cos(np.radians(phi))
    f = lambda i, j: (s[:, i] - s[:, j]) + (s[:, i] + s[:, j]) * sp - 2 * c * cp  # noqa: E731
    return s, f(0, 2), f(0, 1), f(1, 2)


def rotated(principal, rng):
    n = principal.shape[0]
    q = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    return np.einsum("pia,pa,pja->pij", q, principal, q)


def test_edge_and_apex_returns_lie_on_their_surfaces(rng):
    phi, psi = 30.0, 10.0
    m = MohrCoulomb(E, NU, C, phi, psi)
    state = m.initial_state(4)
    # principal trial strains: main plane, compression edge (e1 = e2), extension edge
    # (e2 = e3), apex (large tension)
    e = np.array([[3e-3, 0.0, -1e-2], [3e-3, 3e-3, -1.2e-2], [1e-2, -8e-3, -8e-3],
                  [5e-2, 4.9e-2, 4.8e-2]])
    eps = rotated(e, rng)
    regions = m.regions(eps, state)
    assert list(regions) == [MAIN_PLANE, EDGE_COMPRESSION, EDGE_EXTENSION, APEX]
    r = m.update_elastic(eps, state, 3)
    s, f13, f12, f23 = principal_planes(r.stress, phi, C)
    scale = 2 * C
    assert np.abs(f13).max() < 1e-12 * scale
    assert abs(f23[1]) < 1e-12 * scale and abs(s[1, 0] - s[1, 1]) < 1e-12 * scale
    assert abs(f12[2]) < 1e-12 * scale and abs(s[2, 1] - s[2, 2]) < 1e-12 * scale
    cot = 1 / np.tan(np.radians(phi))
    np.testing.assert_allclose(s[3], C * cot, rtol=1e-13)  # the apex: p = c cot(phi)
    assert abs(f12[3]) < 1e-12 * scale and abs(f23[3]) < 1e-12 * scale
    # the main-plane point keeps its eigenvectors and ordering
    assert s[0, 0] > s[0, 1] > s[0, 2]
    # an elastic state stays elastic
    small = rotated(np.array([[1e-5, 0.0, -1e-5]]), rng)
    assert m.regions(small, m.initial_state(1))[0] == ELASTIC


def fd_tangent(material, eps, state, h=1e-7):
    out = np.zeros((eps.shape[0], 3, 3, 3, 3))
    for k in range(3):
        for l in range(3):
            e = np.zeros((3, 3))
            e[k, l] += 0.5 * h
            e[l, k] += 0.5 * h
            plus = material.update_elastic(eps + e, state, 3).stress
            minus = material.update_elastic(eps - e, state, 3).stress
            out[..., k, l] = (plus - minus) / (2 * h)
    return out


def random_strains(rng, n, scale):
    x = scale * rng.normal(size=(n, 3, 3))
    return 0.5 * (x + x.transpose(0, 2, 1))


@pytest.mark.parametrize("H,c_r", [(0.0, 0.0), (300.0, 0.0), (-100.0, 3.0)])
@pytest.mark.parametrize("psi", [30.0, 8.0, 0.0])
def test_tangent_against_finite_differences_in_every_region(rng, H, c_r, psi):
    """Relative error of the tangent against central differences (h = 1e-7 on strains of
    1e-3, relative to max(|D|, E)): measured <= 6e-9 in every region (elastic 1e-10, main
    plane 6e-9, edges 5e-10, apex 2e-10); the limit D_aa - D_ab for repeated principal strains
    (exact edge and isotropic trial states) is checked too."""
    m = MohrCoulomb(E, NU, C, 30.0, psi, hardening=H, residual_cohesion=c_r)
    m.check()
    n = 300
    eps = random_strains(rng, n, 3e-3)
    # repeated principal values: e1 = e2 (compression edge or elastic), e2 = e3, all equal
    eps[:6] = rotated(np.array([[2e-3, 2e-3, -5e-3], [-1e-4, -1e-4, -2e-4],
                                [5e-3, -2e-3, -2e-3], [1e-4, 2e-5, 2e-5],
                                [-1e-3, -1e-3, -1e-3], [1e-1, 1e-1, 1e-1]]), rng)
    state = m.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 0.1, n)
    regions = m.regions(eps, state)
    r = m.update_elastic(eps, state, 3)
    fd = fd_tangent(m, eps, state)
    diff = np.linalg.norm((r.tangent - fd).reshape(n, -1), axis=1)
    ref = np.linalg.norm(fd.reshape(n, -1), axis=1)
    err = diff / np.maximum(ref, E)  # relative to the elastic scale (the apex tangent may be 0)
    for region in (ELASTIC, MAIN_PLANE, EDGE_COMPRESSION, EDGE_EXTENSION, APEX):
        assert np.count_nonzero(regions == region) >= 3, (region, np.bincount(regions))
        assert err[regions == region].max() < 1e-7, (region, err[regions == region].max())
    assert err[:6].max() < 1e-7
    # plane strain is the restriction of the 3D tangent
    r2 = m.update_elastic(eps, state, 2)
    np.testing.assert_array_equal(r2.tangent, r.tangent[:, :2, :2, :2, :2])


def test_perturbed_tangent_is_caught(rng, monkeypatch):
    """The finite-difference check fails for a tangent that lacks the eigenvector terms."""
    import gimpx.materials.mohr_coulomb as mc

    m = MohrCoulomb(E, NU, C, 30.0, 10.0)
    eps = random_strains(rng, 50, 3e-3)
    state = m.initial_state(50)
    good = m.update_elastic(eps, state, 3).tangent
    fd = fd_tangent(m, eps, state)
    monkeypatch.setattr(mc, "EQUAL_GAP", np.inf)  # always the limit: wrong for distinct values
    bad = m.update_elastic(eps, state, 3).tangent
    plastic = m.regions(eps, state) != ELASTIC
    err_good = np.linalg.norm((good - fd)[plastic]) / np.linalg.norm(fd[plastic])
    err_bad = np.linalg.norm((bad - fd)[plastic]) / np.linalg.norm(fd[plastic])
    assert err_good < 1e-7 and err_bad > 1e-3


# -- finite strain -------------------------------------------------------------------------------
def fd_stiffness(material, G_n, du, F_n, be_n, v_n, state, dim, h=1e-7):
    def force(d):
        r = hencky_update(material, increment_gradient(G_n, d), G_n, F_n, be_n, v_n, state, dim)
        return particle_force(r.gradients, r.stress, r.volume)

    n, nn, d = du.shape
    K = np.zeros((n, nn * d, nn * d))
    for c in range(nn * d):
        e = np.zeros(nn * d)
        e[c] = h
        e = e.reshape(nn, d)
        K[:, :, c] = (force(du + e) - force(du - e)) / (2 * h)
    return K


@pytest.mark.parametrize("dim,nn", [(2, 9), (3, 8)])
def test_finite_strain_tangent_against_fd(rng, dim, nn):
    """The Hencky particle stiffness with Mohr-Coulomb against central differences of the
    particle force, at |grad du| up to 0.6 (measured 1.6e-9 in 2D, 3.4e-9 in 3D); several
    return regions (main plane, edges, apex)."""
    m = MohrCoulomb(E, NU, 20.0, 30.0, 10.0, hardening=100.0)
    n = 24
    G_n = rng.normal(size=(n, nn, dim))
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    F_n[:, :dim, :dim] += 0.05 * rng.normal(size=(n, dim, dim))
    be_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    v_n = rng.uniform(0.5, 2.0, n)
    du = 0.02 * rng.normal(size=(n, nn, dim))
    du[: n // 3] *= 4.0  # larger increments: edges and apex
    state = m.initial_state(n)
    r = hencky_update(m, increment_gradient(G_n, du), G_n, F_n, be_n, v_n, state, dim)
    K = particle_stiffness(r.gradients, r.tangent, r.volume)
    fd = fd_stiffness(m, G_n, du, F_n, be_n, v_n, state, dim)
    err = np.linalg.norm(K - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    dF = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    dF[:, :dim, :dim] += increment_gradient(G_n, du)
    b_tr = dF @ be_n @ dF.transpose(0, 2, 1)
    lam, q = np.linalg.eigh(b_tr)
    eps_tr = np.einsum("pia,pa,pja->pij", q, 0.5 * np.log(lam), q)
    regions = m.regions(eps_tr, state)
    assert len(set(regions.tolist()) & {MAIN_PLANE, APEX}) == 2, np.bincount(regions)
    assert np.all(err < 1e-7), err


# -- the solver: plane-strain compression of a block -----------------------------------------
def mc_block(material, cells=(2, 2), factors=(0.5, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)):
    """A unit plane-strain block on rollers (x = 0, y = 0), compressed by a smooth platen on
    y = 1; factor 1 is the elastic estimate of the limit strain."""
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], list(cells))
    points = MaterialPoints.seed(grid, 2, 0.0)
    q = 2 * C * np.sqrt(n_phi(material.friction_angle))
    delta = (1 - material.nu**2) * q / material.E
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller"),
               Dirichlet(1, 1.0, "displacement", components=[1], value=-delta,
                         name="platen")]
    return Scene(grid=grid, points=points, material=material, effects=effects, scheme="mpm",
                 loading=Loading(factors_=list(factors)), name="mc_block")


def test_block_reaches_the_plane_strain_limit():
    """Unconfined plane strain: |sigma_yy| = 2 c sqrt(N_phi) = 2 c cos(phi) / (1 - sin(phi)).
    Measured: particles 4e-15, platen reaction / W 5e-8 (the volume update at strains of
    3e-6). The homogeneous response is piecewise linear in the strain, so with the consistent
    tangent Newton is exact after one iteration on every plastic step and after two on the
    step that crosses first yield (an inconsistent tangent would need many more)."""
    E_block = 1e9
    m = MohrCoulomb(E_block, NU, C, 30.0, 10.0)
    scene = mc_block(m)
    scene.validate()
    solver = Solver(scene)
    limit = 2 * C * np.sqrt(n_phi(30.0))
    assert limit == pytest.approx(2 * C * np.cos(np.pi / 6) / (1 - 0.5), rel=1e-14)
    reactions = []
    for k, lam in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(float(lam), k)
        reactions.append(-record.reactions["platen"][1])
        assert record.iterations <= (2 if k == 2 else 1), record.residuals
        assert record.residuals[-1] < 1e-13, record.residuals
    assert reactions[0] < 0.6 * limit  # elastic at factor 0.5
    assert abs(reactions[-1] / limit - 1) < 1e-6, reactions[-1] / limit - 1
    syy = -solver.points.stress[:, 1, 1]
    assert np.abs(syy / limit - 1).max() < 1e-12
    assert np.count_nonzero(solver.points.state["eq_plastic_strain"]) == solver.points.count


# -- parameters and TOML -----------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    (dict(cohesion=0.0), "cohesion must be finite and > 0"),
    (dict(friction_angle=95.0), "friction angle must lie in"),
    (dict(dilation_angle=40.0), "dilation angle must lie in"),
    (dict(residual_cohesion=20.0), "residual cohesion"),
    (dict(nu=0.5), "Poisson's ratio"),
    (dict(hardening=-1e9), "too negative"),
])
def test_bad_parameters(kwargs, match):
    args = dict(E=E, nu=NU, cohesion=C, friction_angle=30.0, dilation_angle=10.0)
    args.update(kwargs)
    with pytest.raises(GimpxError, match=match):
        MohrCoulomb(**args).check()


def test_dim_one_and_bad_state():
    m = MohrCoulomb(E, NU, C, 30.0)
    with pytest.raises(GimpxError, match="dim 2 .* or 3"):
        m.update_elastic(np.zeros((1, 3, 3)), m.initial_state(1), 1)
    with pytest.raises(GimpxError, match="lacks"):
        m.update(np.zeros((1, 3, 3)), {}, 3)


def test_toml_names():
    from gimpx.scene.toml import MATERIALS, _build

    m = _build("material", {"type": "mohr_coulomb", "E": E, "nu": NU, "cohesion": C,
                            "friction_angle": 30.0, "dilation_angle": 5.0,
                            "hardening": -10.0, "residual_cohesion": 1.0}, MATERIALS)
    assert isinstance(m, MohrCoulomb) and m.dilation_angle == 5.0
    with pytest.raises(GimpxError, match="match"):
        _build("material", {"type": "mohr_coulomb", "E": E, "nu": NU, "cohesion": C,
                            "friction_angle": 30.0, "match": "outer"}, MATERIALS)


def test_elastic_points_keep_their_strain_exactly(rng):
    """Elastic trial states: elastic strain = the input bit for bit, plastic strain unchanged."""
    m = MohrCoulomb(E, NU, C, 30.0, 10.0)
    eps = random_strains(rng, 40, 3e-3)
    state = m.initial_state(40)
    r = m.update(eps, state, 3)
    elastic = m.regions(eps, state) == ELASTIC
    assert 5 <= np.count_nonzero(elastic) < 40
    np.testing.assert_array_equal(r.elastic_strain[elastic], eps[elastic])
    np.testing.assert_array_equal(r.state["plastic_strain"][elastic], 0.0)
    assert np.all(np.abs(r.state["plastic_strain"][~elastic]).max(axis=(1, 2)) > 1e-8)
