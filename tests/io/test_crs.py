"""Coordinate systems (jaxcal.io.crs) against references that do not come from pyproj's own
CRS database: Karney's Krueger-series transverse Mercator written out here, the UTM zone
formula, the UTM and PUWG-1992 scale definitions."""

from __future__ import annotations

import numpy as np
import pytest

from jaxcal.io import FormatError
from jaxcal.io.crs import LocalFrame, geoid_undulation_m, parse_crs, scale_factor

GRS80 = (6378137.0, 1 / 298.257222101)
WGS84 = (6378137.0, 1 / 298.257223563)


def tmerc(lat_deg, lon_deg, *, lon0, k0, fe, fn, ellps):
    """Transverse Mercator by Krueger's n-series to 4th order (Karney 2011, J. Geodesy 85:475,
    eqs 7-11, 35): < 0.1 mm within a few degrees of the central meridian."""
    a, f = ellps
    n = f / (2 - f)
    e = np.sqrt(f * (2 - f))
    A = a / (1 + n) * (1 + n**2 / 4 + n**4 / 64)
    alpha = [n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16 + 41 * n**4 / 180,
             13 * n**2 / 48 - 3 * n**3 / 5 + 557 * n**4 / 1440,
             61 * n**3 / 240 - 103 * n**4 / 140,
             49561 * n**4 / 161280]
    phi, lam = np.radians(lat_deg), np.radians(np.asarray(lon_deg) - lon0)
    t = np.sinh(np.arctanh(np.sin(phi)) - e * np.arctanh(e * np.sin(phi)))
    xi1, eta1 = np.arctan2(t, np.cos(lam)), np.arctanh(np.sin(lam) / np.sqrt(1 + t * t))
    xi = xi1 + sum(al * np.sin(2 * j * xi1) * np.cosh(2 * j * eta1) for j, al in enumerate(alpha, 1))
    eta = eta1 + sum(al * np.cos(2 * j * xi1) * np.sinh(2 * j * eta1) for j, al in enumerate(alpha, 1))
    return fe + k0 * A * eta, fn + k0 * A * xi


def puwg92(lat, lon):  # EPSG:2180 "Poland CS92": TM, lon0 19 E, k0 0.9993, GRS80
    return tmerc(lat, lon, lon0=19.0, k0=0.9993, fe=500000.0, fn=-5300000.0, ellps=GRS80)


def test_reference_tmerc_is_sane():
    # on the central meridian at the equator the projection is the false origin
    assert puwg92(0.0, 19.0) == pytest.approx((500000.0, -5300000.0), abs=1e-9)
    # meridian arc to 45 deg on WGS84: 4984944.378 m (standard geodesy tables)
    assert tmerc(45.0, 0.0, lon0=0, k0=1, fe=0, fn=0, ellps=WGS84)[1] == pytest.approx(4984944.378, abs=1e-3)


@pytest.mark.parametrize("text,epsg", [("WGS84 UTM 16N", 32616), ("WGS84 UTM 33S", 32733),
                                       ("wgs84 utm 5n", 32605), ("EPSG:2180", 2180)])
def test_parse_crs_epsg_and_odm_forms(text, epsg):
    assert parse_crs(text).to_epsg() == epsg


def test_parse_crs_proj_string_and_wkt():
    import pyproj

    c = parse_crs("+proj=utm +zone=33 +datum=WGS84 +units=m +no_defs")
    assert c.is_projected
    t = pyproj.Transformer.from_crs("EPSG:4326", c, always_xy=True)
    np.testing.assert_allclose(t.transform(13.4, 52.5), tmerc(52.5, 13.4, lon0=15, k0=0.9996, fe=5e5, fn=0,
                                                              ellps=WGS84), atol=1e-3)
    assert parse_crs(pyproj.CRS.from_epsg(2180).to_wkt()).to_epsg() == 2180


@pytest.mark.parametrize("text", ["EPSG:99999", "foo bar", "WGS84 UTM 61N"])
def test_parse_crs_unknown_names_file_line_and_reason(text):
    with pytest.raises(FormatError, match=r"^gcp.txt:3: unknown coordinate system: .+got ") as e:
        parse_crs(text, "gcp.txt", 3)
    assert e.value.line == 3 and e.value.token == text
    if text == "EPSG:99999":
        assert "crs not found" in str(e.value)  # PROJ's reason


def test_epsg2180_warsaw_matches_the_krueger_series():
    lat, lon = np.array([52.2297, 52.2319, 50.0614]), np.array([21.0122, 21.0067, 19.9366])  # Warsaw, Krakow
    E, N = puwg92(lat, lon)
    assert E[0] == pytest.approx(637000, abs=1000) and N[0] == pytest.approx(486000, abs=1000)
    f = LocalFrame.for_points("EPSG:2180", np.stack([E, N, [100.0] * 3], -1))
    assert f.work_crs.to_epsg() == 2180 and np.all(f.origin == np.round(f.origin))
    loc = f.from_wgs84(lat, lon, [100.0, 110.0, 120.0])
    np.testing.assert_allclose(loc[:, :2] + f.origin[:2], np.stack([E, N], -1), atol=1e-3)
    np.testing.assert_array_equal(loc[:, 2] + f.origin[2], [100, 110, 120])  # heights pass through
    la, lo, h = f.to_wgs84(loc)
    np.testing.assert_allclose(la, lat, atol=1e-9)
    np.testing.assert_allclose(lo, lon, atol=1e-9)
    np.testing.assert_allclose(f.from_local(f.to_local([[E[0], N[0], 5.0]])), [[E[0], N[0], 5.0]], atol=1e-6)


def test_boruszyn_gcp_lies_in_boruszyn():
    # the Boruszyn block's first GCP (EPSG:2180) -> WGS84, checked by projecting forward again
    f = LocalFrame.for_points("EPSG:2180", [[340607.768, 548220.879, 70.8]])
    lat, lon, h = f.to_wgs84(f.to_local([[340607.768, 548220.879, 70.8]]))
    assert 52.7 < lat[0] < 52.85 and 16.55 < lon[0] < 16.75 and h[0] == 70.8  # Boruszyn, 52.78 N 16.64 E
    np.testing.assert_allclose(puwg92(lat, lon), [[340607.768], [548220.879]], atol=1e-3)


@pytest.mark.parametrize("lat,lon", [(52.2, 21.0), (52.5, 13.4), (-33.87, 151.21), (0.5, -179.9),
                                     (10.0, 179.9), (44.7, -85.6), (-5.2, 105.0)])
def test_utm_zone_of_a_geographic_block_is_the_zone_formula(lat, lon):
    zone = int(np.floor((lon + 180) / 6)) + 1
    f = LocalFrame.for_wgs84([lat, lat + 0.001], [lon, lon + 0.001], [0.0, 0.0])
    assert f.work_crs.to_epsg() == (32600 if lat >= 0 else 32700) + zone
    lon0 = -183 + 6 * zone
    fn = 0.0 if lat >= 0 else 1e7
    E, N = tmerc(lat, lon, lon0=lon0, k0=0.9996, fe=5e5, fn=fn, ellps=WGS84)
    np.testing.assert_allclose(f.from_wgs84(lat, lon, 7.0)[0] + f.origin, [E, N, 7.0], atol=1e-3)


def test_geographic_points_get_a_utm_frame_and_round_trip():
    lonlat = np.array([[-85.61322729531112, 44.701151842605441, 150.5],
                       [-85.612848642726888, 44.701023803183617, 151.5]])  # ODM gcp_latlon_valid.txt
    f = LocalFrame.for_points("+proj=longlat +ellps=WGS84 +datum=WGS84 +no_defs", lonlat)
    assert f.work_crs.to_epsg() == 32616
    loc = f.to_local(lonlat)
    assert np.all(np.abs(loc) < 50)  # origin = rounded centroid
    np.testing.assert_allclose(f.from_local(loc), lonlat, atol=1e-10)
    # independent small-distance check: east ~ dlon R_n cos(lat), north ~ dlat R_m; the grid is
    # scaled by k (~0.9996) and rotated by the meridian convergence gamma = atan(tan(dlon) sin(lat))
    # (sphere), 1.4 deg east of zone 16's central meridian 87 W
    k = f.scale_factor(44.701, -85.613)[0]
    d = loc[1] - loc[0]
    east = np.radians(lonlat[1, 0] - lonlat[0, 0]) * 6388838.0 * np.cos(np.radians(44.701))
    north = np.radians(lonlat[1, 1] - lonlat[0, 1]) * 6367449.0
    assert np.hypot(*d[:2]) == pytest.approx(k * np.hypot(east, north), rel=2e-3)
    gamma = np.degrees(np.arctan(np.tan(np.radians(-85.613 + 87)) * np.sin(np.radians(44.701))))
    turn = np.degrees(np.arctan2(d[1], d[0]) - np.arctan2(north, east))
    assert turn == pytest.approx(gamma, abs=0.05)
    assert d[2] == 1.0


def test_frame_rejects_a_non_metric_work_crs():
    with pytest.raises(ValueError, match=r"work_crs=...\) must be a projected CRS in metres"):
        LocalFrame("EPSG:4326", "EPSG:4326", np.zeros(3))


def test_feet_crs_works_in_utm_metres_and_converts_heights():
    # EPSG:2251 NAD83 / Michigan North (ft): a point near 45.5 N 85 W via pyproj, then back
    import pyproj

    x, y = pyproj.Transformer.from_crs("EPSG:4269", "EPSG:2251", always_xy=True).transform(-85.0, 45.5)
    f = LocalFrame.for_points("EPSG:2251", [[x, y, 1000.0]])
    assert f.work_crs.to_epsg() == 32616
    loc = f.to_local([[x, y, 1000.0]])
    assert loc[0, 2] + f.origin[2] == pytest.approx(304.8)  # international feet
    np.testing.assert_allclose(f.from_local(loc), [[x, y, 1000.0]], atol=1e-6)
    assert "x0.3048 m" in f.height_note


def test_scale_factor_of_utm_and_puwg92():
    # the central-meridian scale is the projection's definition: UTM 0.9996, PUWG-1992 0.9993
    assert scale_factor("EPSG:32633", 52.0, 15.0)[0] == pytest.approx(0.9996, abs=1e-9)
    assert scale_factor("EPSG:2180", 52.0, 19.0)[0] == pytest.approx(0.9993, abs=1e-9)
    # off the meridian, k = k0 / sqrt(1 - B^2), B = cos(lat) sin(dlon) (sphere; ellipsoid < 1e-6)
    m, p = scale_factor("EPSG:2180", 52.2297, 21.0122)
    B = np.cos(np.radians(52.2297)) * np.sin(np.radians(21.0122 - 19))
    assert m == pytest.approx(0.9993 / np.sqrt(1 - B * B), abs=2e-6) and m == pytest.approx(p, abs=1e-9)
    with pytest.raises(ValueError, match="not projected"):
        scale_factor("EPSG:4326", 52, 21)


def test_height_note_and_geoid_without_grid():
    f = LocalFrame.for_wgs84([52.52], [13.40], [50.0])
    assert "geoid undulation" in f.height_note and "not applied" in f.height_note
    N = geoid_undulation_m(52.52, 13.40)
    # offline PROJ has no EGM96 grid: None; with the grid, Berlin's undulation is ~ +39 m
    assert N is None or float(N) == pytest.approx(39.0, abs=3.0)
    d = f.describe()
    assert d["work_crs"].startswith("EPSG:32633") and d["origin"] == list(f.origin)
