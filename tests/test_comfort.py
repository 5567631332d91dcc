import numpy as np
import pytest
from pythermalcomfort.models import pmv_ppd_iso

from sb3_cdcem.envs.comfort import pmv, ppd


def test_pmv_matches_pythermalcomfort_on_a_grid():
    ta, tr, rh, vr, clo = np.meshgrid(np.linspace(16, 34, 7), np.linspace(15, 38, 6), [20.0, 50.0, 80.0],
                                      [0.05, 0.1, 0.4], [0.5, 1.0], indexing="ij")
    met = np.where(clo > 0.7, 1.0, 1.2)
    ours = pmv(ta, tr, vr, rh, met, clo)
    ref = pmv_ppd_iso(tdb=ta.ravel(), tr=tr.ravel(), vr=vr.ravel(), rh=rh.ravel(), met=met.ravel(),
                      clo=clo.ravel(), model="7730-2005", limit_inputs=False, round_output=False).pmv
    assert ours.shape == ta.shape
    assert np.max(np.abs(ours.ravel() - np.asarray(ref))) < 0.01


def test_comfort_band_of_the_task():
    # REFERENCE: air = radiant, RH 50 %, 0.1 m/s, met 1.2, clo 0.5 -> comfortable about 23.0-26.4 C.
    t = np.array([22.8, 23.2, 24.0, 26.2, 26.6])
    p = pmv(t, t, 0.1, 50.0, 1.2, 0.5)
    assert list(np.abs(p) <= 0.5) == [False, True, True, True, False]
    assert np.all(np.diff(p) > 0)
    assert ppd(np.array(0.0)) == pytest.approx(5.0)


def test_scalar_input():
    assert pmv(25.0, 25.0, 0.1, 50.0, 1.2, 0.5).shape == ()
