"""Drucker-Prager with the plastic dilatancy averaged over B-bar's patches (dilatant locking):
the return against the local one and closed-form properties, its tangent against central
differences, the assembled stiffness against central differences of the internal force."""

import numpy as np
import pytest

from gimpx.materials import DruckerPrager, MohrCoulomb
from gimpx.materials.patch_dilatancy import patch_return_of

LAWS = {"dp": DruckerPrager, "mc": MohrCoulomb}


def _material(law, psi=None, **kind):
    return LAWS[law](1e4, 0.3, 1.0, 20.0, dilation_angle=psi, **kind)


def _local(material, eps, state):
    """The local return (the numpy reference for Drucker-Prager)."""
    if isinstance(material, DruckerPrager):
        return material.update_elastic_numpy(eps, state, 3)
    return material.update_elastic(eps, state, 3)


def patch_return(material, *args):
    return patch_return_of(material)(material, *args)


def _strains(rng, n, amplitude=3e-4, compression=1e-4):
    eps = rng.normal(size=(n, 3, 3)) * amplitude
    eps = 0.5 * (eps + eps.transpose(0, 2, 1))
    eps[:, [0, 1, 2], [0, 1, 2]] -= compression
    return eps


MATERIALS = {
    "perfect": dict(),
    "softening": dict(hardening=-200.0, residual_cohesion=0.5),
    "hardening": dict(hardening=300.0),
}


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("kind", sorted(MATERIALS))
def test_patch_return_keeps_kuhn_tucker_and_averages_the_dilatancy(rng, kind, law):
    """At every point f <= 0, and f = 0 where it flowed; every point of a patch (apex
    points aside: returned locally, as their a = 0 shows) has the same plastic volume change
    eta_bar D_g, D_g the volume mean of the multipliers Dg_j = (a_j - a_n,j) / xi over
    them."""
    material = DruckerPrager(1e4, 0.3, 1.0, 20.0, **MATERIALS[kind])
    n = 12
    eps = _strains(rng, n)
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 2e-3, n)
    patch = np.repeat([3, 7, 5], 4)
    volume = rng.uniform(0.5, 1.5, n)
    response, a, _ = patch_return(material, eps, state, patch, volume)
    cohesion = material.cohesion_of(response.state["eq_plastic_strain"], state["cohesion0"])
    f = material._yield_of(response.stress, cohesion)
    flowed = response.state["eq_plastic_strain"] > state["eq_plastic_strain"]
    assert 3 <= flowed.sum() < n
    assert f.max() < 1e-12 and np.abs(f[flowed]).max() < 1e-12
    da = response.state["eq_plastic_strain"] - state["eq_plastic_strain"]
    if law == "dp":
        _, xi, eta_bar = material.constants
        own = eta_bar * da / xi
    else:
        own = np.tan(np.radians(20.0)) * da  # 2 sin(psi) Dg, a = a_n + 2 cos(phi) Dg
    volumetric = np.trace(response.state["plastic_strain"], axis1=1, axis2=2)
    apex = ~np.any(a.reshape(n, -1), axis=1)  # returned locally: no patch coupling
    assert apex.sum() < n // 2
    for g in np.unique(patch):
        on = (patch == g) & ~apex
        mean = np.sum(volume[on] * own[on]) / volume[on].sum()
        assert np.abs(volumetric[on] - mean).max() < 1e-15


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("kind", sorted(MATERIALS))
def test_patch_return_is_the_local_one_without_dilation_or_with_one_point(rng, kind, law):
    """psi = 0 or patches of one point: the material's local return (round-off), its
    tangent A + a (x) c (with psi = 0, a (x) c vanishes)."""
    n = 12
    eps = _strains(rng, n)
    for psi, patch in ((0.0, np.zeros(n, int)), (None, np.arange(n))):
        material = _material(law, psi, **MATERIALS[kind])
        state = material.initial_state(n)
        response, a, c = patch_return(material, eps, state, patch, np.ones(n))
        reference = _local(material, eps, state)
        assert np.abs(response.stress - reference.stress).max() < 1e-14
        assert np.abs(response.state["plastic_strain"]
                      - reference.state["plastic_strain"]).max() < 1e-18
        tangent = response.tangent + np.einsum("pij,pkl->pijkl", a, c)
        assert np.abs(tangent - reference.tangent).max() < 1e-11 * 1e4
        if psi == 0.0:
            assert not np.any(np.einsum("pij,pkl->pijkl", a, c))


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("kind", sorted(MATERIALS))
def test_patch_tangent_against_central_differences(rng, kind, law):
    """d sigma_i = A_i d eps_i + a_i sum_j c_j : d eps_j against central differences of the
    return (h = 1e-9), each strain component of each point: relative error below 1e-8."""
    material = _material(law, **MATERIALS[kind])
    n = 8
    eps = _strains(rng, n)
    state = material.initial_state(n)
    state["eq_plastic_strain"][:] = rng.uniform(0.0, 2e-3, n)
    patch = np.repeat([0, 1], 4)
    volume = rng.uniform(0.5, 1.5, n)
    response, a, c = patch_return(material, eps, state, patch, volume)
    scale = np.abs(response.tangent).max()
    h = 1e-9
    for j in range(n):
        for k, m in ((0, 0), (0, 1), (1, 1), (2, 2), (1, 2)):
            unit = np.zeros((3, 3))
            unit[k, m] += 0.5
            unit[m, k] += 0.5
            d = np.zeros((n, 3, 3))
            d[j] = h * unit
            plus = patch_return(material, eps + d, state, patch, volume)[0].stress
            minus = patch_return(material, eps - d, state, patch, volume)[0].stress
            fd = (plus - minus) / (2 * h)
            analytic = np.zeros((n, 3, 3))
            analytic[j] = np.einsum("ijkl,kl->ij", response.tangent[j], unit)
            same = patch == patch[j]
            analytic[same] += a[same] * np.einsum("kl,kl", c[j], unit)
            assert np.abs(fd - analytic).max() < 1e-8 * scale


@pytest.mark.parametrize("law, scheme, patch", [
    ("dp", "ugimp", "group"), ("dp", "ugimp", "centre"), ("dp", "cpgimp", "centre"),
    ("dp", "mpm", "centre"), ("mc", "ugimp", "group"), ("mc", "cpgimp", "centre")])
def test_patch_dilatancy_stiffness_against_central_differences(rng, law, scheme, patch):
    """K v against central differences of the internal force (h = 1e-7), 2 x 2 points per
    cell, after a committed step whose points moved, with most points flowing: relative
    error below 1e-6; without the patch coupling the error is of order 1e-2 or more."""
    from test_fbar import fbar_system

    from gimpx.terms import Tangent

    material = LAWS[law](1e3, 0.3, 0.5, 20.0)
    data, term, force = fbar_system(material, 2, scheme,
                                    {"patch": patch, "dilatancy": "patch"}, amplitude=0.05,
                                    finite=False)
    asm = data.assembler
    du = rng.uniform(-0.003, 0.003, (asm.n_nodes, 2))
    _, it = force(du)
    flowed = it.trial.state["eq_plastic_strain"] > data.points.state["eq_plastic_strain"]
    assert flowed.mean() > 0.5
    k = Tangent()
    term.tangent(data, it, k)
    K = asm.assemble_matrix(k.displacement, np.zeros(asm.n_owned_nodes * 2), wide=k.wide)
    K = asm.local_dense(K)
    v = rng.uniform(-1.0, 1.0, (asm.n_nodes, 2))
    h = 1e-7
    fd = ((force(du + h * v)[0] - force(du - h * v)[0]) / (2 * h)).ravel()
    error = np.abs(K @ v.ravel() - fd).max() / np.abs(fd).max()
    assert error < 1e-6, error
    for key in ("dilatancy_a", "dilatancy_c"):
        it.trial.extras.pop(key)
    k0 = Tangent()
    term.tangent(data, it, k0)
    K0 = asm.assemble_matrix(k0.displacement, np.zeros(asm.n_owned_nodes * 2), wide=k0.wide)
    K0 = asm.local_dense(K0)
    assert np.abs(K0 @ v.ravel() - fd).max() / np.abs(fd).max() > 1e-2
    asm.destroy()


def _block(material, *effects):
    import gimpx

    grid = gimpx.BackgroundGrid.box([0.0, 0.0], [1.0, 1.0], [2, 2])
    points = gimpx.MaterialPoints.seed(grid, 2, 0.0)
    return gimpx.Scene(grid=grid, points=points, material=material,
                       effects=[gimpx.Dirichlet(1, 0.0, "fixed"), *effects])


def test_patch_dilatancy_checks_its_context():
    """Each unsupported combination is refused with one message naming the fix."""
    import gimpx

    dp = DruckerPrager(1e4, 0.3, 1.0, 20.0)
    with pytest.raises(gimpx.GimpxError, match="unknown bbar dilatancy 'mean'"):
        gimpx.BBar(dilatancy="mean")
    with pytest.raises(gimpx.GimpxError, match="averages over disjoint patches"):
        gimpx.BBar(patch="cell", dilatancy="patch")
    cases = [
        (dp, [gimpx.BBar(patch="centre", dilatancy="patch"), gimpx.FiniteStrain()],
         "patch = 'centre' is built for B-bar at small strain"),
        (dp, [gimpx.BBar(dilatancy="patch"), gimpx.FiniteStrain()],
         "dilatancy = 'patch' is built at small strain"),
        (dp, [gimpx.BBar(dilatancy="patch"), gimpx.GradientPlasticity(0.05, 100.0)],
         "not combined with a term that owns the point update"),
        (gimpx.VonMises(1e4, 0.3, 1.0), [gimpx.BBar(dilatancy="patch")],
         "the scene has none"),
    ]
    for material, effects, message in cases:
        with pytest.raises(gimpx.GimpxError, match=message):
            _block(material, *effects).validate()
    _block(dp, gimpx.BBar(patch="centre", dilatancy="patch")).validate()  # accepted


def test_averaged_dilatancy_unlocks_the_frictional_footing_with_2x2_points():
    """demos/footing_frictional.py --patch-dilatancy reduced to h = B/8: Drucker-Prager
    phi = psi = 20, 2 x 2 points per cell, fixed points, B-bar over the stencil groups. With
    the dilatancy averaged q at 0.016 B is within 2.6 % of Prandtl-Reissner's c N_c
    (measured +2.4 %, as one point per cell's +2.2 %), with each point's own dilatancy it
    locks (measured +14.1 %)."""
    from demos import footing_frictional as demo
    from gimpx.problems import run_footing

    errors = {}
    for dilatancy in ("patch", "local"):
        problem = demo.ppc_case(4, 2, "ugimp", "group", False, dilatancy)
        _, rows = run_footing(problem)
        assert rows["failure"] is None
        errors[dilatancy] = rows["q"][-1] / demo.prandtl_reissner(demo.PPC_PHI) - 1.0
    assert 0.0 < errors["patch"] < 0.026, errors
    assert errors["local"] > 0.12, errors


def test_averaged_dilatancy_in_the_mpm_set_up():
    """The MPM set-up of the same study on h = B/8: the footing a penalty on the top faces of
    the top row of particles, empty cells above, moving points (cpGIMP), 2 x 2 points, B-bar
    and the dilatancy over the cells of the centres: q at 0.016 B within 6.7 % of c N_c
    (measured +6.5 %; docs/results/footing_frictional_patch.json for the finer grids)."""
    from demos import footing_frictional as demo
    from gimpx.problems import run_penetrating_footing

    problem = demo.ppc_case(4, 2, "cpgimp", "centre", True, "patch", True, "+y")
    _, rows = run_penetrating_footing(problem)
    assert rows["failure"] is None
    error = rows["q"][-1] / demo.prandtl_reissner(demo.PPC_PHI) - 1.0
    assert 0.0 < error < 0.067, error


def test_averaged_dilatancy_gives_the_slopes_factor_of_safety_with_2x2_points():
    """demos/slope_safety.py --material dp --points-per-cell 2 --bbar centre --dilatancy patch
    on its coarsest grid (H / h = 10): F within 3.2 % of Bishop's 1.384 (measured +3.0 %; with
    B-bar alone and Mohr-Coulomb +7.6 %, docs/materials.md)."""
    import gimpx
    from gimpx.problems import homogeneous_slope
    from gimpx.safety import factor_of_safety

    problem = homogeneous_slope(10, 2, material="dp")
    problem.scene.effects.append(gimpx.BBar(patch="centre", dilatancy="patch"))
    result = factor_of_safety(problem.scene, lower=1.0, tolerance=0.005)
    assert 0.0 < result.factor / 1.384 - 1.0 < 0.032, result.factor


def test_a_smooth_footing_of_particles_widens_as_they_slide_out(tmp_path):
    """demos/footing_frictional.py --footing-slide reduced to h = B/8 and 0.064 B: under the
    smooth footing the outermost footing particle's centre passes x = B/2 (at 0.036 B, q
    +8.2 %) and the load then rises far above the plateau (+31.4 % at the end: asserted 20
    points above); the rough footing's particles stay inside and its load rises by 2.6 points
    from 0.032 B to the end (asserted below 3). On h = B/16, to 0.032 B: smooth +18.8 %, rough
    +6.9 % (docs/results/footing_frictional_slide.json)."""
    from demos import footing_frictional as demo

    runs = demo.footing_slide_study(tmp_path / "slide", n=4, penetration=0.064)["runs"]
    smooth, rough = runs["smooth"], runs["rough"]
    assert smooth["failure"] is None and rough["failure"] is None
    passed = [x > 1.0 for x in smooth["edge_centre_x_over_half_width"]]
    assert any(passed) and max(rough["edge_centre_x_over_half_width"]) < 1.0
    k = passed.index(True)
    before = smooth["error"][k]
    assert smooth["error"][-1] > before + 0.2, smooth["error"]
    assert abs(rough["error"][-1] - rough["error"][7]) < 0.03, rough["error"]
