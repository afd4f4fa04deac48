"""Fitting E and eta_s to a measured dynamic response G*(f, D) (dynamic SFA, FM-AFM).

The data come from ``tests/data/make_fit_data.py`` (case ``response_kv``): G* of a 2 MPa
Kelvin-Voigt film (tau = 1 ms) at 10, 40 and 160 Hz over 0.3-30 um, solved on response
grids of 801 and 1601 nodes and extrapolated, never the fit's 401-node grid. The test
adds seeded Gaussian noise and requires the truth within 3 standard errors.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import fitting

CASE = Path(__file__).parent / "data" / "fit" / "response_kv"


def _noisy(sigma_relative, seed=0):
    experiment = fitting.load_experiment(CASE / "experiment.toml")
    truth = json.loads((CASE / "truth.json").read_text())
    (run,) = experiment.runs
    sigma = sigma_relative * float(np.median(np.abs(run.response_G)))
    rng = np.random.default_rng(seed)
    noise = sigma * (rng.standard_normal(run.response_G.size)
                     + 1j * rng.standard_normal(run.response_G.size))
    run = dataclasses.replace(run, response_G=run.response_G + noise)
    return dataclasses.replace(experiment, runs=(run,)), truth, sigma


@pytest.fixture(scope="module")
def response_fit():
    experiment, truth, sigma = _noisy(2e-3)
    # a first grid of 41 nodes (response grid 201), to keep the test short: the numerical
    # check refines both as it needs, exactly as the default does
    return fitting.fit(experiment, fitting.FitSettings(grid_n=41)), truth, sigma


def test_response_fit_recovers_e_and_eta_s(response_fit):
    result, truth, sigma = response_fit
    assert result.valid, result.warnings
    assert result.model == "kelvin-voigt"  # omega tau = 0.06..1 across the frequencies
    for value, se, true in ((result.young_modulus_Pa, result.young_modulus_stderr_Pa,
                             truth["E_Pa"]),
                            (result.solid_viscosity_Pa_s, result.solid_viscosity_stderr_Pa_s,
                             truth["eta_s_Pa_s"])):
        assert se > 0 and abs(value - true) < 3 * se, (value, true, se)


def test_response_fit_reports_its_data_type_and_noise(response_fit):
    # G' and G'' both carry the added noise: the model-free estimate (local cubics along
    # log D, 96 gaps per frequency) and the residuals find it to within their scatter
    result, _, sigma = response_fit
    entry = result.data["response"]
    assert set(result.data) == {"response"} and entry["points"] == 2 * 288
    assert entry["residual_rms_N_per_m"] == pytest.approx(sigma, rel=0.2)
    assert entry["noise_model_free_N_per_m"] == pytest.approx(sigma, rel=0.3)
    # D was recorded from the hydrodynamic origin: the origin, fitted by default, finds 0
    assert result.initial_gap_nm == {} and result.parameter_names == [
        "log_E", "tau_s", "distance_offset_nm[g]"]
    offset, se = result.distance_offset_nm["g"], result.distance_offset_stderr_nm["g"]
    assert se > 0 and abs(offset) < 3 * se, (offset, se)


def test_joint_residuals_are_the_time_domain_then_the_response_ones():
    # A response run beside a time-domain run: the joint program's residuals and
    # Jacobian are exactly the two separate programs' stacked (h00 columns zero for G*),
    # so the joint fit weighs the same functions it would fit alone.
    from fitting._statistics.noise import data_set
    from fitting._residuals.batch import ResponseSpec, fit_grid, make_batch, response_data
    from fitting._residuals.model import Model, Tolerance
    from fitting._residuals.parameters import Layout

    experiment = fitting.load_experiment(CASE.parent / "soft_elastic_force" / "experiment.toml")
    (time_run,) = experiment.runs
    (g_run,) = fitting.load_experiment(CASE / "experiment.toml").runs
    data = data_set([time_run], None, None, [g_run], None)
    batch = make_batch([time_run], data.weights())
    response = (ResponseSpec.of(experiment, [g_run]).for_grid(21),
                response_data([g_run], data.response_weight()))
    layout = Layout(True, True, "free", (0,), 1)
    grid = fit_grid(experiment, [time_run], 21)
    theta = np.array([np.log(1e6), 1e-3, 0.0])
    build = dict(experiment=experiment, layout=layout, fixed=(0.0, 0.0), grid=grid,
                 options=Tolerance(1e-6))
    _, r_joint, j_joint = Model(batch=batch, response=response, **build).jacobian(theta)
    _, r_time, j_time = Model(batch=batch, **build).jacobian(theta)
    _, r_g, j_g = Model(batch=None, response=response, **build).jacobian(theta)
    # Three separately compiled programs may order sums differently: round-off is ~1e-13
    # of the gap; a misplaced or misweighted block is O(1).
    r_cat, j_cat = np.concatenate([r_time, r_g]), np.concatenate([j_time, j_g])
    np.testing.assert_allclose(r_joint, r_cat, rtol=1e-9, atol=1e-9 * np.max(np.abs(r_joint)))
    np.testing.assert_allclose(j_joint, j_cat, rtol=1e-9, atol=1e-9 * np.max(np.abs(j_joint)))
    assert np.all(j_g[:, 2] == 0.0) and np.any(j_g[:, :2] != 0.0)


@pytest.mark.parametrize("run_table, csv, message", [
    ('response = "g.csv"\nvelocity_nm_per_s = 5\n', "f_Hz,D_nm,G_real_N_per_m,G_imag_N_per_m\n"
     "40,300,1,2\n", "a response run holds only response"),
    ('response = "g.csv"\n', "f_Hz,D_nm,G_real\n40,300,1\n",
     "g.csv: line 1: header is missing column(s) G_real_N_per_m, G_imag_N_per_m"),
    ('response = "g.csv"\n', "f_Hz,D_nm,G_real_N_per_m,G_imag_N_per_m\n40,-3,1,2\n",
     "g.csv: line 2: D_nm must be positive"),
])
def test_bad_response_runs_name_file_and_key(tmp_path, run_table, csv, message):
    head = (CASE / "experiment.toml").read_text().split("[[run]]")[0]
    (tmp_path / "g.csv").write_text(csv)
    (tmp_path / "exp.toml").write_text(head + "[[run]]\n" + run_table)
    with pytest.raises(fitting.ExperimentError, match=message.replace("(", r"\(")
                       .replace(")", r"\)")):
        fitting.load_experiment(tmp_path / "exp.toml")
