"""The distance offset read off the rigid far field of G'' (ehdjax._physics.origin).

G* comes from ``ehdjax.response`` at the true gaps; the recorded distance is the true gap
plus a known offset of 30 nm. Scene: eta = 0.05 Pa s, R = 3 mm, 10 and 40 Hz, 16 gaps
0.3-10 um, an elastic half-space of E = 20 MPa (D_c = 0.58 and 1.45 um: the far field
|G'|/G'' < 0.1 holds 18 of the 32 points) and a rigid wall; the response grid of 401
nodes, by direct solves (the spectral route carries ~1e-5 relative round-off at this
size, the direct one none that matters here).
"""

from __future__ import annotations

import numpy as np
import pytest

import ehdjax as ej
from ehdjax._physics.origin import estimate_distance_offset

ETA, RADIUS = 0.05, 3e-3
FREQS = np.array([10.0, 40.0])
GAPS = np.geomspace(0.3e-6, 10e-6, 16)  # true mean gaps, m
OFFSET = 30e-9  # recorded = true + OFFSET
NOISE = 0.01  # relative, on G' and G'' each
SEEDS = 400


@pytest.fixture(scope="module", params=["elastic", "rigid"])
def case(request):
    solid = ej.HalfSpace(2e7, 0.5) if request.param == "elastic" else ej.Rigid()
    grid = ej.make_grid(401, r_max=200.0, core_fraction=0.5)  # default_response_grid(401)
    res = ej.response(ej.Contact(ej.Fluid(ETA), ej.Sphere(RADIUS), solid), FREQS, GAPS,
                      grid, method="solve")
    ff, dd = np.meshgrid(FREQS, GAPS, indexing="ij")
    f, d, g = ff.ravel(), dd.ravel(), np.asarray(res.G).ravel()
    # What the rigid law gets wrong at each far-field point: its gap c / G'' against the
    # true one (the film's compliance, and the grid's error, -1.7e-4 relative at 401).
    y = 6 * np.pi * ETA * RADIUS**2 * 2 * np.pi * f / g.imag
    far = np.abs(g.real) / g.imag < 0.1
    bias = d[far] - y[far]  # each far-field point's error as an estimate of the offset
    return request.param, f, d, g, bias, y[far]


def test_noise_free_offset_within_the_rigid_laws_error(case):
    # The estimate is a weighted mean of per-point estimates OFFSET + bias_k, so its error
    # lies within the range of the biases of the far-field points: for the half-space
    # 1.14 (G'/G'')^2 D of each point (1.1 to 18 nm here, the largest where
    # G'/G'' nears 0.1), for the rigid wall only the grid's 1.7e-4 D (<= 1.7 nm).
    name, f, d, g, bias, _ = case
    assert bias.size == (18 if name == "elastic" else 32)
    err = estimate_distance_offset(f, d + OFFSET, g, ETA, RADIUS) - OFFSET
    assert bias.min() - 1e-12 <= err <= bias.max() + 1e-12, (err, bias)
    assert np.max(np.abs(bias)) < (0.7 if name == "elastic" else 0.06) * OFFSET
    # the far field keeps no systematic bias beyond the rigid law's own
    assert abs(err) < (0.2 if name == "elastic" else 0.01) * OFFSET


def test_noisy_offset_within_a_few_standard_errors(case):
    # 1 % noise on G' and G'' makes each far-field point's estimate scatter by 1 % of its
    # gap; the 1/y^2 weights (inverse variance for such noise) give a standard error
    # NOISE / sqrt(sum 1/y^2): 5.5 nm (elastic), 1.3 nm (rigid). The spread over 400
    # seeds must match it (to 20 %: the sd of a 400-sample sd is 3.5 %, the trimming and
    # the bias's share of the scores move it little), the mean over seeds must sit on the
    # noise-free estimate (noise adds only ~NOISE^2 D <= 1 nm through 1/G''), and the
    # first seed within 3 standard errors of it.
    name, f, d, g, _, y = case
    clean = estimate_distance_offset(f, d + OFFSET, g, ETA, RADIUS)
    predicted_se = NOISE / np.sqrt(np.sum(1.0 / y**2))
    estimates = []
    for seed in range(SEEDS):
        rng = np.random.default_rng(seed)
        noisy = g + NOISE * np.abs(g) * (rng.standard_normal(g.size)
                                         + 1j * rng.standard_normal(g.size))
        estimates.append(estimate_distance_offset(f, d + OFFSET, noisy, ETA, RADIUS))
    estimates = np.array(estimates)
    spread = np.std(estimates, ddof=1)
    assert spread == pytest.approx(predicted_se, rel=0.2), (spread, predicted_se)
    assert abs(np.mean(estimates) - clean) < (4 * spread / np.sqrt(SEEDS)
                                              + NOISE**2 * GAPS.max())
    assert abs(estimates[0] - clean) < 3 * spread
    assert abs(estimates[0] - OFFSET) < 3 * spread + abs(clean - OFFSET)


def test_too_few_far_field_points_is_an_error(case):
    name, f, d, g, _, _ = case
    if name == "rigid":
        pytest.skip("a rigid wall is far field at every gap")
    near = (f == 40.0) & (d < 2e-6)  # 40 Hz, D < 1.4 D_c: |G'|/G'' > 0.1 throughout
    with pytest.raises(ValueError, match=r"too few far-field points .*: 0 with"):
        estimate_distance_offset(f[near], d[near], g[near], ETA, RADIUS)
    with pytest.raises(ValueError, match="G must be complex"):
        estimate_distance_offset(f, d, g.imag, ETA, RADIUS)
    with pytest.raises(ValueError, match="same length"):
        estimate_distance_offset(f[:-1], d, g, ETA, RADIUS)


def test_an_outlier_is_dropped(case):
    # One far-field point with G'' 30 % low (a glitch) would move a plain weighted mean by
    # ~0.3 y w / sum w; the trimmed mean ignores it.
    name, f, d, g, _, _ = case
    clean = estimate_distance_offset(f, d + OFFSET, g, ETA, RADIUS)
    bad = g.copy()
    k = np.flatnonzero(np.abs(g.real) / g.imag < 0.1)[2]
    bad[k] = bad[k].real + 0.7j * bad[k].imag
    assert estimate_distance_offset(f, d + OFFSET, bad, ETA, RADIUS) == pytest.approx(
        clean, abs=2e-9)
