"""Parameter inversion on data the fit did not make: recovery, model choice, honesty.

Every data set here comes from ``tests/data/make_fit_data.py``: 501 nodes (over 4x the
fit's default) to r_max = 20 sqrt(2 R h00), rtol 1e-9, never the fit's own grid, so a
discretisation bias cannot hide (fitting data made by the same discretisation is an
inverse crime). The tests add seeded Gaussian noise. Each case is fitted noisy (the truth
must lie within 3 standard errors: a 1-in-370 chance to fail by noise per parameter) and
noise-free (the bias must stay below 0.3 of the noisy fit's standard error: what the
numerical check promises, with margin over its 0.2).

The fits use a first grid of 61 nodes (the default is 81) to keep the suite short; the
numerical check then refines what it needs, exactly as the default does.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

import fitting

DATA = Path(__file__).parent / "data" / "fit"
GRID_N = 61
NOISE_NM = 1.0


def _case(name: str, noise_nm: float, seed: int = 0):
    """The case's experiment with ``noise_nm`` of seeded Gaussian noise, and its truth."""
    experiment = fitting.load_experiment(DATA / name / "experiment.toml")
    truth = json.loads((DATA / name / "truth.json").read_text())
    rng = np.random.default_rng(seed)
    runs = tuple(dataclasses.replace(run, h_m=run.h_m + noise_nm * 1e-9
                                     * rng.standard_normal(run.h_m.size))
                 for run in experiment.runs)
    return dataclasses.replace(experiment, runs=runs), truth


_FITS: dict = {}


def _fit(name: str, noise_nm: float, **settings):
    """Fits shared between the tests of one session (each costs seconds).

    A noise-free fit is told the noisy one's noise, so that its error bars, and with
    them its numerical check, are those of the noisy fit whose bias it measures.
    """
    key = (name, noise_nm, tuple(sorted(settings.items())))
    if key not in _FITS:
        experiment, truth = _case(name, noise_nm)
        if noise_nm == 0.0:
            settings = dict(settings, noise_nm=NOISE_NM)
        _FITS[key] = (fitting.fit(experiment, fitting.FitSettings(grid_n=GRID_N, **settings)),
                      truth)
    return _FITS[key]


def _pull(value, truth, stderr):
    return (value - truth) / stderr


def _check_gaps(result, truth):
    for run, h00 in truth["h00_nm"].items():
        assert abs(_pull(result.initial_gap_nm[run], h00, result.initial_gap_stderr_nm[run])) < 3, (
            run, result.initial_gap_nm[run], h00, result.initial_gap_stderr_nm[run])


def _check_honest(result):
    assert result.valid and result.converged and not result.misfit, result.warnings
    assert result.numerical_check_passed, result.numerical_error


# (a) Kelvin-Voigt, three runs, paper-like.
def test_paper_kelvin_voigt_recovered_and_viscosity_supported():
    result, truth = _fit("paper_kv", NOISE_NM)
    _check_honest(result)
    assert result.model == "kelvin-voigt"
    assert result.likelihood_ratio["viscous_supported"], result.likelihood_ratio
    assert abs(_pull(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)) < 3
    assert abs(_pull(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
                     result.solid_viscosity_stderr_Pa_s)) < 3
    _check_gaps(result, truth)
    # The injected noise, estimated without the model (about 900 points: +-10 % at 2 sigma).
    assert 0.85 < result.noise_model_free_nm < 1.15
    # Both models are reported, the elastic one clearly worse.
    assert result.fits["elastic"]["chi2_nm2"] > result.fits["kelvin-voigt"]["chi2_nm2"]


def test_paper_kelvin_voigt_noise_free_bias_below_a_third_of_the_error_bar():
    noisy, truth = _fit("paper_kv", NOISE_NM)
    clean, _ = _fit("paper_kv", 0.0)
    assert clean.converged
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * noisy.young_modulus_stderr_Pa
    assert abs(clean.solid_viscosity_Pa_s - truth["eta_s_Pa_s"]) < (
        0.3 * noisy.solid_viscosity_stderr_Pa_s)
    # The correction matters: without it the bias would be many error bars.
    assert abs(clean.numerical_shift["E_Pa"]) > 3 * noisy.young_modulus_stderr_Pa
    assert clean.grid_n == noisy.grid_n


# (b) tau = 1 ms, far below the 1.6-2.2 s between frames; motor stops; irregular times
# and radii; another apparatus (R = 5 mm, k = 1000 N/m, eta = 1 Pa s). This is the case
# that ran eta_s to 3e-8 Pa s in log space, 16 % off in E.
def test_fast_film_other_apparatus_reaches_the_noise_and_recovers_modulus():
    result, truth = _fit("fast_kv_other_apparatus", NOISE_NM)
    _check_honest(result)
    assert abs(_pull(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)) < 3
    _check_gaps(result, truth)
    # Residuals at the noise level (the model is right, so must the optimiser be).
    assert result.residual_rms_nm < 1.1 * result.noise_model_free_nm
    if result.model == "elastic":
        assert result.solid_viscosity_upper_95_Pa_s >= truth["eta_s_Pa_s"]
    else:
        assert abs(_pull(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
                         result.solid_viscosity_stderr_Pa_s)) < 3


def test_fast_film_noise_free_bias():
    noisy, truth = _fit("fast_kv_other_apparatus", NOISE_NM)
    clean, _ = _fit("fast_kv_other_apparatus", 0.0)
    assert clean.converged
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * noisy.young_modulus_stderr_Pa


# (c) a stiff, purely elastic film (30 MPa) with the default model choice.
def test_stiff_elastic_film_default_model_choice():
    result, truth = _fit("stiff_elastic", NOISE_NM)
    _check_honest(result)
    assert result.model == "elastic", result.likelihood_ratio
    assert abs(_pull(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)) < 3
    assert result.young_modulus_stderr_Pa < 0.2 * truth["E_Pa"]  # it is measurable
    _check_gaps(result, truth)
    clean, _ = _fit("stiff_elastic", 0.0)
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * result.young_modulus_stderr_Pa


# (d) a soft film with no viscosity: tau = 0 is on the bound, and must be reachable.
def test_elastic_film_viscosity_reaches_zero_and_gets_an_upper_bound():
    result, truth = _fit("soft_elastic", NOISE_NM)
    _check_honest(result)
    assert result.model == "elastic"
    assert result.likelihood_ratio["p_value"] > 0.05
    assert abs(_pull(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)) < 3
    bound = result.solid_viscosity_upper_95_Pa_s
    assert 0 < bound < 1e6  # a finite, useful bound (tau < 1 s)
    # The Kelvin-Voigt fit itself ends on or near the bound, not at 3e-8 in log space.
    assert result.fits["kelvin-voigt"]["eta_s_Pa_s"] < bound
    clean, _ = _fit("soft_elastic", 0.0)
    assert clean.model == "elastic"
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * result.young_modulus_stderr_Pa
    # Noise-free and exactly elastic: the viscous fit sits at (or within the model's
    # residual error of) tau = 0, far below the frame interval of 2.5 s.
    assert clean.fits["kelvin-voigt"]["tau_s"] < 1e-2


# (e) starts 10x off in E and 100x off in eta_s.
def test_far_start_values_converge_to_the_truth():
    result, truth = _fit("paper_kv", NOISE_NM, young_modulus_start=10 * 1.08e6,
                         solid_viscosity_start=1.5e5 / 100)
    _check_honest(result)
    assert result.model == "kelvin-voigt"
    assert abs(_pull(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)) < 3
    assert abs(_pull(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
                     result.solid_viscosity_stderr_Pa_s)) < 3
    clean, _ = _fit("paper_kv", 0.0, young_modulus_start=10 * 1.08e6,
                    solid_viscosity_start=1.5e5 / 100)
    assert clean.converged
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * result.young_modulus_stderr_Pa
    assert abs(clean.solid_viscosity_Pa_s - truth["eta_s_Pa_s"]) < (
        0.3 * result.solid_viscosity_stderr_Pa_s)


def test_standard_errors_match_scatter_over_noise_seeds():
    # Coverage: the pulls (fit - truth)/stderr over seeds have unit variance when the
    # error bars are honest. With 5 seeds the mean square of unit normals lies in
    # [0.1, 3.0] with probability > 99 %; error bars wrong by a factor 3 fail.
    pulls = []
    settings = fitting.FitSettings(grid_n=GRID_N, model="elastic")
    for seed in range(5):
        experiment, truth = _case("soft_elastic", NOISE_NM, seed=100 + seed)
        result = fitting.fit(experiment, settings)
        assert result.valid, result.warnings
        pulls.append(_pull(result.young_modulus_Pa, truth["E_Pa"],
                           result.young_modulus_stderr_Pa))
    assert 0.1 < np.mean(np.square(pulls)) < 3.0, pulls


def test_wrong_model_is_reported_as_a_misfit():
    # A film held at twice its modulus: the residuals stay far above the noise estimated
    # without the model, and the fit must say that this is no result.
    experiment, truth = _case("soft_elastic", NOISE_NM)
    result = fitting.fit(experiment, fitting.FitSettings(
        grid_n=GRID_N, model="elastic", fit_young_modulus=False,
        young_modulus_start=2 * truth["E_Pa"], numerical_check=False))
    assert result.misfit and not result.valid
    assert result.warnings[0].startswith("MISFIT")
    assert fitting.summary(result).startswith("NOT A RESULT")
