"""The footing punched into a softening clay (demos/footing_band.py), reduced: a coarse grid
and the first output steps, over the peak into the softening."""

import numpy as np

from demos import footing_band as demo
from gimpx.problems import PRANDTL


def test_punch_peaks_then_softens_with_kuhn_tucker_at_every_point():
    """h = B/4 (3 x 3 points per cell, uGIMP, finite strain, moving points, the gradient
    model w = 0.4 B), pushed to 0.06 B in the demo's first 9 output steps, sub-stepped
    adaptively: at every step f <= 0 at the points that did not flow, no kappa decreases and
    f = 0 to round-off where they flowed (the Kuhn-Tucker report); the load rises to a peak
    inside the run and then falls by more than 15 % (measured: 6.21 c_u at 0.015 B, down
    to 5.06 c_u at 0.06 B, 19 %).

    The reference: the peak lies above the limit of a soil at the residual strength,
    0.3 (2 + pi) c_u, and below the load of the same discretisation with a perfectly
    plastic soil at the same penetration (softening can only lower it; measured 6.90 c_u);
    that load exceeds Prandtl's (2 + pi) c_u by the locking of 3 x 3 points per cell
    without B-bar, and still rises at 0.02 B (measured there: 1.38 (2 + pi) c_u)."""
    stages = [s for s in demo.STAGES if s <= 0.06 + 1e-12]
    r = demo.run(4, pictures=(), stages=stages, penetration=max(stages))
    assert r["failure"] is None, r["failure"]
    assert len(r["kuhn_tucker"]) == len(stages)
    for kt in r["kuhn_tucker"]:
        assert kt["max_yield_elastic"] <= 1e-9, kt
        assert kt["min_increment"] >= 0.0, kt
        assert kt["max_consistency"] <= 1e-9, kt
    q = np.array(r["q_over_cu"])
    peak = int(np.argmax(q))
    assert 1 < peak < q.size - 1, q
    assert q[-1] < 0.85 * q[peak], q

    ref = demo.run(4, pictures=(), stages=demo.REFERENCE_STAGES, perfect=True,
                   penetration=max(demo.REFERENCE_STAGES))
    assert ref["failure"] is None, ref["failure"]
    q_pp = np.interp(r["penetration_over_B"][peak], ref["penetration_over_B"],
                     ref["q_over_cu"])
    assert 0.3 * PRANDTL < q[peak] <= q_pp, (q[peak], q_pp)
    locking = ref["q_over_cu"][-1] / PRANDTL
    assert 1.0 < locking < 1.45, locking
    assert np.all(np.diff(ref["q_over_cu"]) > 0), ref["q_over_cu"]
