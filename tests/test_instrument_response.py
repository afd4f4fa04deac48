"""G*(f, D) as a dynamic SFA records it: D from the instrument's zero, not from the
hydrodynamic origin.

The data come from ``tests/data/make_instrument_data.py`` (``response_offset``): a
Kelvin-Voigt half-space (E = 2 MPa, tau = 1 ms) on response grids of 801 and 1601 nodes
extrapolated (the fit's is 401), recorded D = true D + 15 nm. The tests add seeded noise
of the truth's size (1 % of the median |G*|) and require the truth within 3 standard
errors, the noise-free fit within 0.3 of one, and error bars within 1.5x of the Fisher
information at the truth.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import fitting

DATA = Path(__file__).parent / "data" / "instrument" / "response_offset"


def _copy(folder: Path, noise: float, seed: int = 0, extra: str = "", every: int = 1) -> Path:
    """The case in ``folder`` with Gaussian noise on G' and G''; ``every``: keep every
    so-many distances only (fewer points, a cheaper numerical check)."""
    rows = (DATA / "g.csv").read_text().splitlines()
    rng = np.random.default_rng(seed)
    kept = set(sorted({float(row.split(",")[1]) for row in rows[1:]})[::every])
    out = [rows[0]]
    for row in rows[1:]:
        f, d, g_re, g_im = row.split(",")
        if float(d) not in kept:
            continue
        out.append(f"{f},{d},{float(g_re) + noise * rng.standard_normal():.9e},"
                   f"{float(g_im) + noise * rng.standard_normal():.9e}")
    (folder / "g.csv").write_text("\n".join(out) + "\n")
    toml = (DATA / "experiment.toml").read_text().rstrip("\n") + "\n" + extra
    (folder / "experiment.toml").write_text(toml)
    return folder / "experiment.toml"


TRUTH = json.loads((DATA / "truth.json").read_text())


def _within(value, truth, stderr, limit=3.0):
    assert stderr > 0 and abs(value - truth) < limit * stderr, (value, truth, stderr)


# The fit's grid: 41 time-domain nodes, so its response grid has 201 and the numerical
# check's 401 and 801 (the default 81 checks on 801 and 1601, where the response takes
# one complex LU per point: minutes a fit on 2 cores). The data come from 801 and 1601
# nodes extrapolated, so the check still has the whole discretisation error to correct.
SETTINGS = fitting.FitSettings(grid_n=41)


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    out = {}
    for name, noise in (("noisy", TRUTH["noise_N_per_m"]), ("clean", 0.0)):
        folder = tmp_path_factory.mktemp(name)
        experiment = fitting.load_experiment(_copy(folder, noise))
        out[name] = (experiment, fitting.fit(experiment, SETTINGS))
    return out


def test_the_distance_origin_is_fitted(fits):
    experiment, result = fits["noisy"]
    assert result.valid, result.warnings
    assert result.model == "kelvin-voigt"
    _within(result.young_modulus_Pa, TRUTH["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, TRUTH["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)
    _within(result.distance_offset_nm["g"], TRUTH["distance_offset_nm"],
            result.distance_offset_stderr_nm["g"])
    assert "distance_offset_nm[g]" in result.parameter_names


def test_noise_free_bias_is_a_fraction_of_an_error_bar(fits):
    _, noisy = fits["noisy"]
    _, clean = fits["clean"]
    assert clean.converged
    assert abs(clean.young_modulus_Pa - TRUTH["E_Pa"]) < 0.3 * noisy.young_modulus_stderr_Pa
    assert abs(clean.solid_viscosity_Pa_s - TRUTH["eta_s_Pa_s"]) < (
        0.3 * noisy.solid_viscosity_stderr_Pa_s)
    assert abs(clean.distance_offset_nm["g"] - TRUTH["distance_offset_nm"]) < (
        0.3 * noisy.distance_offset_stderr_nm["g"])


def test_error_bars_are_what_the_data_allow(fits):
    # The Fisher information at the truth (the fit's response grid, the true noise):
    # the reported errors of E, eta_s and the offset within 1.5x of it.
    from fitting._procedure.context import _Context
    from fitting._residuals.parameters import Layout

    experiment, result = fits["noisy"]
    run = experiment.runs[0]
    ctx = _Context(experiment, [], [run], SETTINGS, lambda text: None, None)
    layout = Layout(True, True, "free", (), 0, (0,), 1)
    model = ctx.model(layout, (0.0, 0.0), result.grid_n)
    e, eta = TRUTH["E_Pa"], TRUTH["eta_s_Pa_s"]
    theta = np.array([math.log(e), eta / e,
                      TRUTH["distance_offset_nm"] - run.distance_offset_m * 1e9])
    _, _, jac = model.jacobian(theta)
    sigma = TRUTH["noise_N_per_m"] * ctx.data.response_weight()
    cov = sigma**2 * np.linalg.inv(jac.T @ jac)
    fisher = {"E": e * math.sqrt(cov[0, 0]),
              "eta": math.sqrt(e**2 * cov[1, 1] + eta**2 * cov[0, 0] + 2 * e * eta * cov[0, 1]),
              "offset": math.sqrt(cov[2, 2])}
    reported = {"E": result.young_modulus_stderr_Pa, "eta": result.solid_viscosity_stderr_Pa_s,
                "offset": result.distance_offset_stderr_nm["g"]}
    for key in fisher:
        assert 1 / 1.5 < reported[key] / fisher[key] < 1.5, (key, reported, fisher)


def test_a_given_origin_is_held(tmp_path):
    path = _copy(tmp_path, TRUTH["noise_N_per_m"], extra="distance_offset_nm = 15.0\n")
    run = fitting.load_experiment(path).runs[0]
    assert run.distance_offset_given and run.distance_offset_m == pytest.approx(15e-9)


@pytest.mark.parametrize("extra, message", [
    ('distance_offset_nm = "15"\n', "distance_offset_nm must be a number"),
    ("distance_offset_nm = 1e6\n", "distance_offset_nm = 1e\\+06 is not below the smallest "
                                   "D_nm"),
    ("velocity_nm_per_s = 1.0\n", "remove velocity_nm_per_s"),
])
def test_bad_origin_keys_are_refused(tmp_path, extra, message):
    with pytest.raises(fitting.ExperimentError, match=message):
        fitting.load_experiment(_copy(tmp_path, 0.0, extra=extra))


def test_an_unmodelled_origin_is_a_misfit(tmp_path):
    # The origin held at the instrument's zero, 15 nm off, at 0.1 % noise: the residuals
    # keep the offset's smooth structure along each frequency's log D (p ~ 1e-49 measured)
    # as well as an rms 1.9x the noise: NOT A RESULT, never a wide error bar. Every other
    # distance is enough for that (half the points).
    path = _copy(tmp_path, 0.1 * TRUTH["noise_N_per_m"], extra="distance_offset_nm = 0.0\n",
                 every=2)
    result = fitting.fit(fitting.load_experiment(path), SETTINGS)
    entry = result.data["response"]
    assert not result.valid and result.misfit
    assert entry["misfit_structure"] and entry["lack_of_fit"]["p_value"] < 1e-6
    assert result.warnings[0].startswith("MISFIT")


def test_repeated_points_give_the_noise_by_themselves(tmp_path):
    # Every (f, D) recorded three times (``response_repeats``): the misfit test's noise is
    # the pure error among repeats (no model, no smoothness assumed), the origin fitted.
    # Every other distance of the file's 40 (20 per frequency, 60 points a series, 40
    # pure-error degrees of freedom).
    source = DATA.parent / "response_repeats"
    truth = json.loads((source / "truth.json").read_text())
    rng = np.random.default_rng(2)
    rows = (source / "g.csv").read_text().splitlines()
    distances = sorted({float(row.split(",")[1]) for row in rows[1:]})
    kept = set(distances[::2])
    out = [rows[0]]
    for row in rows[1:]:
        f, d, g_re, g_im = row.split(",")
        if float(d) not in kept:
            continue
        noise = truth["noise_N_per_m"]
        out.append(f"{f},{d},{float(g_re) + noise * rng.standard_normal():.9e},"
                   f"{float(g_im) + noise * rng.standard_normal():.9e}")
    (tmp_path / "g.csv").write_text("\n".join(out) + "\n")
    (tmp_path / "experiment.toml").write_text((source / "experiment.toml").read_text())
    result = fitting.fit(fitting.load_experiment(tmp_path / "experiment.toml"), SETTINGS)
    test = result.data["response"]["lack_of_fit"]
    assert result.valid, result.warnings
    assert test["pure_error"] and test["p_value"] > 1e-3
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.distance_offset_nm["g"], truth["distance_offset_nm"],
            result.distance_offset_stderr_nm["g"])
