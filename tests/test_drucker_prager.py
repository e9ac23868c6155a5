"""Drucker-Prager: element tests against Mohr-Coulomb closed forms for each fit of the cone
(outer: triaxial compression, inner: triaxial extension, plane strain: the plane-strain limit),
the dilatancy, the apex return, the consistent tangent against finite differences (small
strain and through the Hencky update), a plane-strain block in the solver with quadratic
Newton, parameter and TOML checks."""

import numpy as np
import pytest

from gimpx import BackgroundGrid, Dirichlet, Loading, MaterialPoints, Scene
from gimpx.assembly import particle_force, particle_stiffness
from gimpx.errors import GimpxError
from gimpx.kinematics.hencky import hencky_update, increment_gradient
from gimpx.materials import DruckerPrager
from gimpx.problems import run_footing
from gimpx.solver import Solver, convergence_rate

E, NU, C = 1.0e4, 0.3, 10.0


def n_phi(phi_deg):
    """N_phi = (1 + sin phi) / (1 - sin phi)."""
    s = np.sin(np.radians(phi_deg))
    return (1 + s) / (1 - s)


def drive(material, controls, steps, p0):
    """Mixed control of one point (3D, diagonal): from the isotropic stress -p0, add the strain
    increments ``controls`` (axis -> d eps per step); the other diagonal stresses are held at
    -p0 by Newton on their strains with the material's tangent. Returns [(eps, stress, state)]
    after each step."""
    K = material.bulk_modulus
    eps = np.zeros((1, 3, 3))
    eps[0] = -p0 / (3 * K) * np.eye(3)
    state = material.initial_state(1)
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


def sqrt_j2(stress):
    s = stress - np.trace(stress, axis1=1, axis2=2)[:, None, None] * np.eye(3) / 3
    return np.sqrt(0.5 * np.einsum("pij,pij->p", s, s))


# -- the fits against Mohr-Coulomb ------------------------------------------------------------
def test_cone_constants_by_hand():
    """phi = 30 (sin = 1/2, cos = sqrt(3)/2), outer: eta = 3 / (2.5 sqrt 3), xi = 3 / 2.5."""
    m = DruckerPrager(E, NU, C, 30.0, match="outer")
    eta, xi, eta_bar = m.constants
    assert eta == pytest.approx(1.2 / np.sqrt(3.0), rel=1e-14)
    assert xi == pytest.approx(1.2, rel=1e-14)
    inner = DruckerPrager(E, NU, C, 30.0, match="inner").constants
    assert inner[0] == pytest.approx(3 / (3.5 * np.sqrt(3.0)), rel=1e-14)
    assert inner[1] == pytest.approx(3 / 3.5, rel=1e-14)
    assert eta_bar == eta
    m = DruckerPrager(E, NU, C, 30.0, 10.0, match="plane_strain")
    t = np.tan(np.radians(30.0))
    assert m.constants[0] == pytest.approx(3 * t / np.sqrt(9 + 12 * t * t), rel=1e-14)
    assert m.constants[1] == pytest.approx(3 / np.sqrt(9 + 12 * t * t), rel=1e-14)
    t = np.tan(np.radians(10.0))
    assert m.constants[2] == pytest.approx(3 * t / np.sqrt(9 + 12 * t * t), rel=1e-14)


@pytest.mark.parametrize("psi", [30.0, 10.0, 0.0])
def test_outer_cone_is_exact_in_triaxial_compression(psi):
    """Radial stress -p0, axial compression: the limit axial stress -p0 N - 2 c sqrt(N)
    (Mohr-Coulomb) for the outer fit (measured error 1e-16)."""
    p0, phi = 50.0, 30.0
    m = DruckerPrager(E, NU, C, phi, psi, match="outer")
    m.check()
    path = drive(m, {0: -2e-4}, 80, p0)
    axial = np.array([s[0, 0, 0] for _, s, _ in path])
    limit = -p0 * n_phi(phi) - 2 * C * np.sqrt(n_phi(phi))
    assert axial[0] > 0.5 * limit
    assert np.abs(axial[-10:] / limit - 1).max() < 1e-12
    # the other fits differ measurably on this path
    inner = drive(DruckerPrager(E, NU, C, phi, psi, match="inner"), {0: -2e-4}, 80, p0)
    assert abs(inner[-1][1][0, 0, 0] / limit - 1) > 0.05


def test_inner_cone_is_exact_in_triaxial_extension():
    """Radial stress -p0, axial extension: the axial stress -p0 / N + 2 c / sqrt(N)."""
    p0, phi = 50.0, 25.0
    m = DruckerPrager(E, NU, C, phi, 5.0, match="inner")
    path = drive(m, {0: 2e-4}, 80, p0)
    axial = np.array([s[0, 0, 0] for _, s, _ in path])
    limit = -p0 / n_phi(phi) + 2 * C / np.sqrt(n_phi(phi))
    assert np.abs(axial[-10:] / limit - 1).max() < 1e-12


def test_plane_strain_fit_reaches_the_mohr_coulomb_limit():
    """sigma_xx = -p0, eps_zz = 0, eps_yy decreasing, associated: sigma_yy tends to the
    Mohr-Coulomb limit -p0 N - 2 c sqrt(N) as the plastic eps_zz rate vanishes (measured
    5e-12 after 200 steps of 2e-4, the first-yield strain being ~1e-2)."""
    p0, phi = 30.0, 30.0
    m = DruckerPrager(E, NU, C, phi, match="plane_strain")
    path = drive(m, {1: -2e-4, 2: 0.0}, 400, p0)
    syy = np.array([s[0, 1, 1] for _, s, _ in path])
    limit = -p0 * n_phi(phi) - 2 * C * np.sqrt(n_phi(phi))
    assert abs(syy[-1] / limit - 1) < 1e-9, syy[-1] / limit - 1
    assert abs(syy[60] / limit - 1) > 1e-4  # the approach is gradual: the check can fail


@pytest.mark.parametrize("match", ["plane_strain", "outer", "inner"])
@pytest.mark.parametrize("psi", [30.0, 12.0, 0.0])
def test_dilatancy_ratio(match, psi):
    """On the cone, d eps_v^p / |d e^p| = sqrt(2) eta_bar(psi) at every plastic step; with
    the plane-strain fit in plane strain the limit ratio d eps_v^p / (d eps_xx^p - d eps_yy^p)
    is sin(psi) (eta_bar / sqrt(1 - eta_bar^2 / 3) = sin(psi), by hand)."""
    m = DruckerPrager(E, NU, C, 30.0, psi, match=match)
    eta_bar = m.constants[2]
    path = drive(m, {1: -1e-3, 2: 0.0}, 400, 30.0)
    for k in (200, 399):
        d = path[k][2]["plastic_strain"][0] - path[k - 1][2]["plastic_strain"][0]
        dev = d - np.trace(d) * np.eye(3) / 3
        assert np.linalg.norm(dev) > 0
        assert np.trace(d) / np.linalg.norm(dev) == pytest.approx(np.sqrt(2) * eta_bar,
                                                                  rel=1e-9, abs=1e-12)
    if match == "plane_strain":
        # the plastic eps_zz rate has died out (measured 0 after 0.2 strain; 1e-6 at 0.1)
        assert abs(d[2, 2]) < 1e-10 * abs(d[1, 1])
        s = np.sin(np.radians(psi))
        assert np.trace(d) / (d[0, 0] - d[1, 1]) == pytest.approx(s, rel=1e-12, abs=1e-14)


def test_cohesion_hardening_and_residual():
    """The outer fit in triaxial compression follows c(a): axial = -p0 N - 2 c(a) sqrt(N),
    c(a) = max(c0 + H a, c_r), a = xi * sum(Dg) from the state."""
    p0, phi = 20.0, 30.0
    for H, c_r in ((200.0, 0.0), (-150.0, 4.0)):
        m = DruckerPrager(E, NU, C, phi, 10.0, match="outer", hardening=H,
                          residual_cohesion=c_r)
        m.check()
        path = drive(m, {0: -2e-4}, 150, p0)
        for _, s, st in path[50:]:
            c = max(C + H * st["eq_plastic_strain"][0], c_r)
            expected = -p0 * n_phi(phi) - 2 * c * np.sqrt(n_phi(phi))
            assert s[0, 0, 0] == pytest.approx(expected, rel=1e-11)
        a_end = path[-1][2]["eq_plastic_strain"][0]
        assert (C + H * a_end < c_r) if H < 0 else (H * a_end > 0.05 * C)


# -- the apex ------------------------------------------------------------------------------------
@pytest.mark.parametrize("psi", [30.0, 10.0, 0.0])
def test_apex_return(psi):
    """Trial states beyond the apex return to p = (xi / eta) c, s = 0, f = 0; a state near the
    apex but inside the cone's normal region stays on the cone (s != 0)."""
    m = DruckerPrager(E, NU, C, 30.0, psi, match="outer", hardening=50.0)
    eta, xi, eta_bar = m.constants
    eps = np.zeros((3, 3, 3))
    eps[0] = 1e-2 * np.eye(3)
    eps[1] = 1e-2 * np.eye(3) + 1e-4 * np.array([[1, 2, 0], [2, -1, 0], [0, 0, 0]])
    eps[2] = 5e-4 * np.eye(3) + 2e-3 * np.array([[1, 0, 0], [0, -1, 0], [0, 0, 0]])
    state = m.initial_state(3)
    r = m.update_elastic(eps, state, 3)
    j2 = sqrt_j2(r.stress)
    assert j2[0] < 1e-12 * C and j2[1] < 1e-12 * C  # apex
    assert j2[2] > 1e-3 * C  # cone
    f = m.yield_function(r.stress, r.state)
    assert np.abs(f).max() < 1e-12 * C
    p = np.trace(r.stress[:2], axis1=1, axis2=2) / 3
    c = C + 50.0 * r.state["eq_plastic_strain"][:2]
    np.testing.assert_allclose(p, xi / eta * c, rtol=1e-13)
    if psi > 0:  # the hardening variable grows by (xi / eta_bar) D eps_v^p at the apex
        dv = np.trace(r.state["plastic_strain"][0])
        assert r.state["eq_plastic_strain"][0] == pytest.approx(xi / eta_bar * dv, rel=1e-12)
    else:
        assert r.state["eq_plastic_strain"][0] == 0.0


# -- the consistent tangent ----------------------------------------------------------------------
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


def regions(material, eps, state, response):
    """0 elastic, 1 cone, 2 apex, from the response (s = 0 at the apex)."""
    apex = sqrt_j2(response.stress) < 1e-12 * C  # elastic points have s != 0 here
    plastic = response.state["eq_plastic_strain"] != state["eq_plastic_strain"]
    return np.where(apex, 2, np.where(plastic, 1, 0))


@pytest.mark.parametrize("match", ["plane_strain", "outer", "inner"])
@pytest.mark.parametrize("H,c_r,psi", [(0.0, 0.0, 30.0), (300.0, 0.0, 10.0),
                                       (-100.0, 3.0, 20.0), (0.0, 0.0, 0.0)])
def test_tangent_against_finite_differences_in_every_region(rng, match, H, c_r, psi):
    """Relative error (to max(|D|, E)) against central differences with h = 1e-7 on strains
    of 3e-3: measured 1.4e-11 (elastic), 7.5e-10 (cone), 4e-11 (apex)."""
    m = DruckerPrager(E, NU, C, 30.0, psi, match=match, hardening=H, residual_cohesion=c_r)
    m.check()
    n = 300
    x = 3e-3 * rng.normal(size=(n, 3, 3))
    eps = 0.5 * (x + x.transpose(0, 2, 1))
    state = m.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 0.1, n)
    r = m.update_elastic(eps, state, 3)
    reg = regions(m, eps, state, r)
    fd = fd_tangent(m, eps, state)
    diff = np.linalg.norm((r.tangent - fd).reshape(n, -1), axis=1)
    err = diff / np.maximum(np.linalg.norm(fd.reshape(n, -1), axis=1), E)
    for k in (0, 1, 2):
        assert np.count_nonzero(reg == k) >= 5, np.bincount(reg)
        assert err[reg == k].max() < 1e-8, (k, err[reg == k].max())
    if psi != 30.0:  # non-associated: the tangent is not symmetric
        t = r.tangent[reg == 1].reshape(-1, 9, 9)
        assert np.abs(t - t.transpose(0, 2, 1)).max() > 1e-3 * E
    r2 = m.update_elastic(eps, state, 2)
    np.testing.assert_array_equal(r2.tangent, r.tangent[:, :2, :2, :2, :2])


def test_perturbed_tangent_is_caught(rng, monkeypatch):
    """The finite-difference check fails for a tangent without the n x 1 coupling terms."""
    m = DruckerPrager(E, NU, C, 30.0, 10.0)
    x = 3e-3 * rng.normal(size=(60, 3, 3))
    eps = 0.5 * (x + x.transpose(0, 2, 1))
    state = m.initial_state(60)
    r = m.update_elastic(eps, state, 3)
    fd = fd_tangent(m, eps, state)
    cone = regions(m, eps, state, r) == 1
    assert np.linalg.norm((r.tangent - fd)[cone]) < 1e-8 * np.linalg.norm(fd[cone])
    bad = r.tangent.copy()
    eye = np.eye(3)
    bad[cone] += 1e-3 * E * np.einsum("ij,kl->ijkl", eye, eye)
    assert np.linalg.norm((bad - fd)[cone]) > 1e-4 * np.linalg.norm(fd[cone])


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
    """The Hencky particle stiffness with Drucker-Prager (non-associated, hardening) against
    central differences of the particle force at |grad du| up to ~0.6 (measured 3e-9 in 2D,
    8e-9 in 3D);
    cone and apex points."""
    m = DruckerPrager(E, NU, 20.0, 30.0, 10.0, match="outer", hardening=100.0)
    n = 24
    G_n = rng.normal(size=(n, nn, dim))
    F_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    F_n[:, :dim, :dim] += 0.05 * rng.normal(size=(n, dim, dim))
    be_n = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    v_n = rng.uniform(0.5, 2.0, n)
    du = 0.02 * rng.normal(size=(n, nn, dim))
    du[: n // 3] *= 4.0
    state = m.initial_state(n)
    r = hencky_update(m, increment_gradient(G_n, du), G_n, F_n, be_n, v_n, state, dim)
    K = particle_stiffness(r.gradients, r.tangent, r.volume)
    fd = fd_stiffness(m, G_n, du, F_n, be_n, v_n, state, dim)
    err = np.linalg.norm(K - fd, axis=(1, 2)) / np.linalg.norm(fd, axis=(1, 2))
    plastic = r.state["eq_plastic_strain"] > 0
    apex = sqrt_j2(r.kirchhoff) < 1e-12 * C
    assert np.count_nonzero(plastic & ~apex) >= 3 and np.count_nonzero(apex) >= 3
    assert np.all(err < 1e-7), err


# -- the solver ----------------------------------------------------------------------------------
def test_block_plane_strain_limit_and_quadratic_newton():
    """Unconfined plane-strain block, plane-strain fit, associated: the platen pressure tends
    to 2 c sqrt(N_phi) (measured -1.6e-4 at 4, -5e-6 at 6, 7e-7 at 16 times the elastic
    estimate of the limit displacement: the approach is gradual, see the element test, and the
    last digits are the volume update), Newton of order >= 1.8 on every plastic step
    (measured 2.00-2.02)."""
    E_block = 1e9
    m = DruckerPrager(E_block, NU, C, 30.0, match="plane_strain")
    limit = 2 * C * np.sqrt(n_phi(30.0))
    delta = (1 - NU**2) * limit / E_block
    grid = BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [2, 2])
    effects = [Dirichlet(0, 0.0, "roller"), Dirichlet(1, 0.0, "roller"),
               Dirichlet(1, 1.0, "displacement", components=[1], value=-delta, name="platen")]
    scene = Scene(grid=grid, points=MaterialPoints.seed(grid, 2, 0.0), material=m,
                  effects=effects, scheme="mpm",
                  loading=Loading(factors_=[0.5, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0]))
    scene.validate()
    solver = Solver(scene)
    rates, reactions = [], []
    for k, lam in enumerate(scene.loading.factors(), start=1):
        record = solver.advance(float(lam), k)
        reactions.append(-record.reactions["platen"][1])
        r = [x for x in record.residuals[1:] if x > 1e-13]
        if len(r) >= 3:
            rates.append(convergence_rate(record.residuals[1:]))
    assert len(rates) >= 3, rates
    assert min(rates) >= 1.8, rates
    assert abs(reactions[-1] / limit - 1) < 2e-6, reactions[-1] / limit - 1
    assert abs(reactions[3] / limit - 1) > 1e-3


# -- parameters and TOML -----------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    (dict(match="middle"), "unknown Drucker-Prager match 'middle'"),
    (dict(cohesion=-1.0), "cohesion must be finite and > 0"),
    (dict(friction_angle=90.0), "friction angle must lie in"),
    (dict(dilation_angle=-1.0), "dilation angle must lie in"),
    (dict(residual_cohesion=11.0), "residual cohesion"),
    (dict(E=0.0), "Young's modulus"),
    (dict(hardening=-1e9), "too negative"),
])
def test_bad_parameters(kwargs, match):
    args = dict(E=E, nu=NU, cohesion=C, friction_angle=30.0, dilation_angle=10.0)
    args.update(kwargs)
    with pytest.raises(GimpxError, match=match):
        DruckerPrager(**args).check()


def test_dim_one_and_bad_state():
    m = DruckerPrager(E, NU, C, 30.0)
    with pytest.raises(GimpxError, match="dim 2 .* or 3"):
        m.update_elastic(np.zeros((1, 3, 3)), m.initial_state(1), 1)
    state = m.initial_state(2)
    with pytest.raises(GimpxError, match="shape"):
        m.update(np.zeros((1, 3, 3)), state, 3)


def test_toml_scene_with_drucker_prager(tmp_path):
    from gimpx.scene.toml import scene_arguments

    text = """
[grid]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
cells = [2, 2]

[[body]]
points_per_cell = 2
density = 0.0

[material]
type = "drucker_prager"
E = 1.0e4
nu = 0.3
cohesion = 10.0
friction_angle = 30.0
dilation_angle = 5.0
match = "inner"
hardening = -10.0
residual_cohesion = 2.0
"""
    import tomllib

    args = scene_arguments(tomllib.loads(text))
    m = args["material"]
    assert isinstance(m, DruckerPrager)
    assert (m.match, m.dilation_angle, m.residual_cohesion) == ("inner", 5.0, 2.0)


# -- Prandtl-Reissner's footing (demos/footing_frictional.py, coarse grids) ---------------------
def test_prandtl_reissner_factor_against_tables():
    """N_c = 8.35 (phi = 10 deg) and 14.83 (20 deg), the tabulated Prandtl-Reissner values."""
    from demos.footing_frictional import prandtl_reissner

    assert prandtl_reissner(10.0) == pytest.approx(8.35, abs=0.006)
    assert prandtl_reissner(20.0) == pytest.approx(14.83, abs=0.01)


def test_footing_on_frictional_soil_coarse_grids():
    """Plane-strain-fitted Drucker-Prager, phi = 20 deg, h = B/4 and B/8: the plateau
    pressure within 5 % of c N_c and closer on the finer grid (measured +4.17 %, +2.2 %)."""
    from demos.footing_frictional import frictional_footing, prandtl_reissner

    errors = []
    for n in (2, 4):
        _, rows = run_footing(frictional_footing("dp", 20.0, n))
        assert rows["failure"] is None
        assert abs(rows["q"][-1] / rows["q"][-2] - 1) < 1e-4  # on the plateau
        errors.append(rows["q"][-1] / prandtl_reissner(20.0) - 1)
    assert abs(errors[0]) < 0.05 and abs(errors[1]) < 0.7 * abs(errors[0]), errors


def test_elastic_points_keep_their_strain_exactly(rng):
    """Elastic trial states: elastic strain = the input bit for bit, plastic strain unchanged."""
    m = DruckerPrager(E, NU, C, 30.0, 10.0)
    x = 1.5e-3 * rng.normal(size=(40, 3, 3))
    eps = 0.5 * (x + x.transpose(0, 2, 1))
    state = m.initial_state(40)
    r = m.update(eps, state, 3)
    elastic = regions(m, eps, state, r) == 0
    assert 5 <= np.count_nonzero(elastic) < 40
    np.testing.assert_array_equal(r.elastic_strain[elastic], eps[elastic])
    np.testing.assert_array_equal(r.state["plastic_strain"][elastic], 0.0)
    assert np.all(np.abs(r.state["plastic_strain"][~elastic]).max(axis=(1, 2)) > 1e-8)


def test_frictional_footing_in_the_mpm_set_up_with_one_point_per_cell():
    """demos/footing_frictional.py --points-per-cell reduced to h = B/8, the MPM set-up with
    one point per cell (the footing as a penalty on the top row of particles, empty cells
    above, moving points, B-bar): q at 0.016 B within 7.5 % of Prandtl-Reissner's c N_c
    (measured +7.2 %; +1.2 % on h = B/16, docs/results/footing_frictional_ppc.json)."""
    from demos import footing_frictional as demo
    from gimpx.problems import run_penetrating_footing

    problem = demo.ppc_case(4, 1, "ugimp", "group", True)
    _, rows = run_penetrating_footing(problem)
    assert rows["failure"] is None
    error = rows["q"][-1] / demo.prandtl_reissner(demo.PPC_PHI) - 1.0
    assert 0.0 < error < 0.075, error
