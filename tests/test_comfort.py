import numpy as np
import pytest
import torch as th
from pythermalcomfort.models import pmv_ppd_iso

from sb3_cdcem.envs.building.comfort import dynamic_clothing, pmv, pmv_torch, ppd


def test_pmv_matches_pythermalcomfort_on_a_grid():
    ta, tr, rh, vr, clo = np.meshgrid(np.linspace(16, 34, 7), np.linspace(15, 38, 6), [20.0, 50.0, 80.0],
                                      [0.05, 0.1, 0.4], [0.5, 1.0], indexing="ij")
    met = np.where(clo > 0.7, 1.0, 1.2)
    ours = pmv(ta, tr, vr, rh, met, clo)
    ref = pmv_ppd_iso(tdb=ta.ravel(), tr=tr.ravel(), vr=vr.ravel(), rh=rh.ravel(), met=met.ravel(),
                      clo=clo.ravel(), model="7730-2005", limit_inputs=False, round_output=False).pmv
    assert ours.shape == ta.shape
    assert np.max(np.abs(ours.ravel() - np.asarray(ref))) < 0.01
    # The tensor version, with its fixed number of Newton steps, against the same independent reference.
    theirs = pmv_torch(*(th.tensor(v) for v in (ta, tr, vr, rh, met, clo)))
    assert np.max(np.abs(theirs.numpy().ravel() - np.asarray(ref))) < 0.01


def test_comfort_band_of_the_task():
    # REFERENCE: air = radiant, RH 50 %, 0.1 m/s, met 1.2, clo 0.5 -> comfortable about 23.0-26.4 C.
    t = np.array([22.8, 23.2, 24.0, 26.2, 26.6])
    p = pmv(t, t, 0.1, 50.0, 1.2, 0.5)
    assert list(np.abs(p) <= 0.5) == [False, True, True, True, False]
    assert np.all(np.diff(p) > 0)
    assert ppd(np.array(0.0)) == pytest.approx(5.0)


def test_scalar_input():
    assert pmv(25.0, 25.0, 0.1, 50.0, 1.2, 0.5).shape == ()


def test_dynamic_clothing_matches_pythermalcomfort():
    from pythermalcomfort.models import clo_tout

    t = np.linspace(-15.0, 35.0, 101)
    ref = np.asarray(clo_tout(tout=t, units="SI").clo_tout)
    assert np.max(np.abs(dynamic_clothing(t) - ref)) < 0.006  # pythermalcomfort rounds to 0.01
    # Continuous at the joints, and warmer mornings mean lighter clothing.
    assert np.all(np.diff(dynamic_clothing(t)) <= 1e-12)
    for joint in (-5.0, 5.0, 26.0):
        assert abs(dynamic_clothing(joint - 1e-9) - dynamic_clothing(joint)) < 3e-3  # rounded coefficients
    assert dynamic_clothing(30.0) == pytest.approx(0.46)


def test_pmv_torch_matches_the_converged_numpy_pmv():
    rng = np.random.default_rng(0)
    n = 20_000
    ta, tr = rng.uniform(10, 40, n), rng.uniform(10, 40, n)
    rh, clo, met = rng.uniform(10, 95, n), rng.uniform(0.3, 1.5, n), rng.uniform(1.0, 2.0, n)
    ref = pmv(ta, tr, 0.1, rh, met, clo, tol=1e-13, max_iter=5000)
    ours = pmv_torch(th.tensor(ta), th.tensor(tr), 0.1, th.tensor(rh), th.tensor(met), th.tensor(clo))
    assert ours.dtype == th.float64 and ours.shape == (n,)
    assert np.max(np.abs(ours.numpy() - ref)) < 1e-8
    # Fewer Newton steps are measurably worse: the count is what makes it converge.
    rough = pmv_torch(th.tensor(ta), th.tensor(tr), 0.1, th.tensor(rh), th.tensor(met), th.tensor(clo), n_iter=2)
    assert np.max(np.abs(rough.numpy() - ref)) > 1e-3
    # float32 and broadcasting of per-row clothing over zones (B x Z against B x 1).
    t32 = th.tensor(ta[:600].reshape(120, 5), dtype=th.float32)
    c32 = th.tensor(clo[:120, None], dtype=th.float32)
    out = pmv_torch(t32, t32, 0.1, th.full_like(t32, 50.0), 1.2, c32)
    expected = pmv(ta[:600].reshape(120, 5), ta[:600].reshape(120, 5), 0.1, 50.0, 1.2, clo[:120, None])
    assert out.dtype == th.float32 and np.max(np.abs(out.numpy() - expected)) < 1e-3
