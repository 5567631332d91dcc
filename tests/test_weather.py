import gzip
import shutil

import numpy as np
import pytest

from sb3_cdcem.envs.building.weather import (
    interpolate_hourly,
    read_epw,
    resolve_weather,
    solar_position,
    wet_bulb,
)


@pytest.fixture(scope="module")
def dulles():
    return read_epw(resolve_weather("dulles"))


def test_reads_8760_rows_with_fields(dulles):
    w = dulles
    assert w.n_hours == 8760
    assert w.latitude == pytest.approx(38.98) and w.longitude == pytest.approx(-77.47) and w.time_zone == -5.0
    assert w.start_weekday == 6  # DATA PERIODS: Sunday
    # First data row of the Dulles file: 1997,1,1,1,0,...,0.0,-5.0,66,101700,...
    assert (w.month[0], w.day[0], w.hour[0]) == (1, 1, 1)
    assert w.dry_bulb[0] == 0.0 and w.dew_point[0] == -5.0 and w.rel_humidity[0] == 66 and w.pressure[0] == 101700
    assert (w.month[-1], w.day[-1], w.hour[-1]) == (12, 31, 24)
    assert np.all(w.dew_point <= w.dry_bulb + 1e-9)
    assert 0 <= w.ghi.min() and w.ghi.max() < 1200 and w.dni.max() < 1100
    assert np.all((w.wind_dir >= 0) & (w.wind_dir <= 360)) and w.wind_speed.max() < 40
    june = w.month == 6
    assert 18 < w.dry_bulb[june].mean() < 26  # Washington D.C. in June


def test_chicago_and_plain_file(tmp_path):
    w = read_epw(resolve_weather("chicago"))
    assert w.n_hours == 8760 and w.latitude == pytest.approx(41.98)
    plain = tmp_path / "c.epw"
    with gzip.open(resolve_weather("chicago"), "rb") as src, open(plain, "wb") as dst:
        shutil.copyfileobj(src, dst)
    w2 = read_epw(plain)
    np.testing.assert_array_equal(w.dry_bulb, w2.dry_bulb)
    assert resolve_weather(str(plain)) == str(plain)


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="Unknown weather"):
        resolve_weather("atlantis")
    bad = tmp_path / "bad.epw"
    bad.write_text("not an epw\n")
    with pytest.raises(ValueError, match="not an EPW file"):
        read_epw(bad)
    with pytest.raises(ValueError, match="does not exist"):
        read_epw(tmp_path / "missing.epw")


def test_interpolation_hits_hourly_values():
    v = np.arange(24.0)
    out = interpolate_hourly(v, 6, 0.0)
    assert out.shape == (144,)
    # value of row k belongs to k + 1 hours; mid-point of step 5 (0.9167 h) is between rows -1 and 0
    t = (np.arange(144) + 0.5) / 6
    inside = (t >= 1) & (t <= 24)
    np.testing.assert_allclose(out[inside], t[inside] - 1.0)


def test_solar_position_noon_and_night():
    # Solar noon at the June solstice: zenith = latitude - declination (23.44 deg).
    lat, lon, tz = 38.98, -77.47, -5.0
    hours = np.linspace(11.0, 14.0, 181)
    zen, az = solar_position(np.full_like(hours, 172.0), hours, lat, lon, tz)
    i = np.argmin(zen)
    assert np.rad2deg(zen[i]) == pytest.approx(lat - 23.44, abs=0.5)
    assert np.rad2deg(az[i]) == pytest.approx(180.0, abs=5.0)
    zen_night, _ = solar_position(np.array([172.0]), np.array([1.0]), lat, lon, tz)
    assert zen_night[0] > np.pi / 2
    zen_am, az_am = solar_position(np.array([172.0]), np.array([8.0]), lat, lon, tz)
    assert 0 < np.rad2deg(az_am[0]) < 180  # morning sun in the east


def test_wet_bulb_bounds():
    t = np.array([20.0, 30.0, 35.0])
    assert np.allclose(wet_bulb(t, np.array([99.0] * 3)), t, atol=0.3)
    assert np.all(wet_bulb(t, np.array([30.0] * 3)) < t - 4)
