"""Force curves as fit data: force alone (an AFM colloidal probe), and force beside profiles.

The data come from ``tests/data/make_fit_data.py`` (cases ``afm_force_kv`` and
``soft_elastic_force``): approach-hold-retract schedules solved on 501 and 1001 nodes to
r_max = 40 sqrt(2 R h00) at rtol 1e-9 and extrapolated, never the fit's grid. The tests
add seeded Gaussian noise (50 pN: an AFM lever's thermal noise) and require the truth
within 3 standard errors (a 1-in-370 chance per parameter to fail by noise).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import fitting
from ehdjax.internal import cut_force
from fitting._statistics.noise import data_set
from fitting._residuals.batch import fit_grid, make_batch
from fitting._residuals.model import Model, Tolerance
from fitting._residuals.parameters import Layout

DATA = Path(__file__).parent / "data" / "fit"
GRID_N = 61
FORCE_NOISE_N = 5e-11


def _noisy(name, force_noise, profile_noise_nm=0.0, seed=0):
    experiment = fitting.load_experiment(DATA / name / "experiment.toml")
    truth = json.loads((DATA / name / "truth.json").read_text())
    rng = np.random.default_rng(seed)
    runs = tuple(dataclasses.replace(
        run, force_N=run.force_N + force_noise * rng.standard_normal(run.force_N.size),
        h_m=run.h_m + profile_noise_nm * 1e-9 * rng.standard_normal(run.h_m.size))
        for run in experiment.runs)
    return dataclasses.replace(experiment, runs=runs), truth


def _within(value, truth, stderr, limit=3.0):
    assert stderr > 0 and abs(value - truth) < limit * stderr, (value, truth, stderr)


@pytest.fixture(scope="module")
def afm_fit():
    experiment, truth = _noisy("afm_force_kv", FORCE_NOISE_N)
    return fitting.fit(experiment, fitting.FitSettings(grid_n=GRID_N)), truth


def test_force_only_fit_recovers_e_and_eta_s_with_h00_free(afm_fit):
    result, truth = afm_fit
    assert result.valid and result.numerical_check_passed, result.warnings
    assert result.model == "kelvin-voigt"  # tau = 2 ms against runs of 0.16-0.45 s
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)
    for run, h00 in truth["h00_nm"].items():
        _within(result.initial_gap_nm[run], h00, result.initial_gap_stderr_nm[run])
    # The force's own noise, estimated without the model (local cubics along t), and
    # the residuals both find the 50 pN that was added (to the estimate's ~5 % scatter).
    force = result.data["force"]
    assert set(result.data) == {"force"} and result.noise_nm is None
    assert force["noise_model_free_N"] == pytest.approx(FORCE_NOISE_N, rel=0.15)
    assert force["residual_rms_N"] == pytest.approx(FORCE_NOISE_N, rel=0.1)
    assert force["points"] == sum(run.force_N.size for run in
                                  fitting.load_experiment(DATA / "afm_force_kv" /
                                                          "experiment.toml").runs)


def test_force_only_fit_with_h00_given():
    experiment, truth = _noisy("afm_force_kv", FORCE_NOISE_N, seed=1)
    runs = tuple(dataclasses.replace(run, initial_gap_m=truth["h00_nm"][run.name] * 1e-9,
                                     initial_gap_given=True) for run in experiment.runs)
    result = fitting.fit(dataclasses.replace(experiment, runs=runs),
                         fitting.FitSettings(grid_n=GRID_N, model="kelvin-voigt"))
    assert result.valid, result.warnings
    assert result.parameter_names == ["log_E", "tau_s"]  # no h00 column
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)


def _stderr_of_e_at_truth(experiment, truth, runs):
    """E's Gauss-Newton standard error at the truth (elastic film, h00 free), from one
    Jacobian: what a fit of these data would report, without the iterations."""
    data = data_set(runs, None, None)
    batch = make_batch(runs, data.weights())
    layout = Layout(True, False, "fixed_tau", tuple(range(len(runs))), len(runs))
    model = Model(experiment, layout, batch, (0.0, 0.0), fit_grid(experiment, runs, GRID_N),
                  Tolerance(1e-6))
    offsets = [truth["h00_nm"][run.name] - run.initial_gap_m * 1e9 for run in runs]
    loss, _, jac = model.jacobian(np.r_[np.log(truth["E_Pa"]), offsets])
    keep = batch.point_mask > 0
    sigma2 = loss / (int(np.sum(keep)) - jac.shape[1])
    cov = sigma2 * np.linalg.inv(jac[keep].T @ jac[keep])
    return truth["E_Pa"] * float(np.sqrt(cov[0, 0]))


def test_joint_profiles_and_force_beat_either_alone():
    # The two data types carry independent information about E: weighed each by its own
    # noise, the joint error bar is smaller than either's alone; and the joint fit finds
    # the truth within it.
    experiment, truth = _noisy("soft_elastic_force", 2e-6, profile_noise_nm=1.0)
    empty = np.zeros(0)
    alone = {"profiles": tuple(dataclasses.replace(r, force_t_s=empty, force_N=empty)
                               for r in experiment.runs),
             "force": tuple(dataclasses.replace(r, t_s=empty, r_m=empty, h_m=empty)
                            for r in experiment.runs)}
    se = {name: _stderr_of_e_at_truth(experiment, truth, runs) for name, runs in alone.items()}
    result = fitting.fit(experiment, fitting.FitSettings(grid_n=GRID_N, model="elastic"))
    assert result.valid, result.warnings
    assert set(result.data) == {"profiles", "force"}
    assert result.young_modulus_stderr_Pa < min(se.values()), (result.young_modulus_stderr_Pa,
                                                               se)
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    # each type's residuals at its own noise
    assert result.data["force"]["residual_rms_N"] == pytest.approx(2e-6, rel=0.1)
    assert result.data["profiles"]["residual_rms_nm"] == pytest.approx(1.0, rel=0.1)


def test_force_fitted_until_the_models_gap_leaves_the_contact_out():
    # Case gap_cut_force: an approach into contact, the model's force until 0.22 s and then
    # a contact loading at twice the lever's rate, which no film of the model gives; the
    # run asks for the force until the model's gap reaches 20 nm (at 0.157 s).
    experiment = fitting.load_experiment(DATA / "gap_cut_force" / "experiment.toml")
    truth = json.loads((DATA / "gap_cut_force" / "truth.json").read_text())
    (run,) = experiment.runs
    n_truth = int(np.sum(run.force_all_t_s <= truth["last_sample_above_gap_s"]["run0"]))
    # The reader's first cut: Reynolds' rigid sphere from the estimated h00 reaches 20 nm
    # (the stiff limit, whose gap closes first), within a quarter of the largest force.
    quarter = int(np.flatnonzero(run.force_all_N > 0.25 * np.max(run.force_all_N))[0])
    assert 8 <= run.force_t_s.size <= quarter and run.force_t_s.size < 0.7 * run.force_all_t_s.size
    # The fit starts here from the quarter-force cut (to 0.185 s, past that gap), and
    # must move the cut to where its own fitted model reaches 20 nm.
    rng = np.random.default_rng(3)
    noisy = cut_force(dataclasses.replace(
        run, force_all_N=run.force_all_N + FORCE_NOISE_N * rng.standard_normal(
            run.force_all_N.size)), quarter)
    experiment = dataclasses.replace(experiment, runs=(noisy,))
    result = fitting.fit(experiment, fitting.FitSettings(grid_n=GRID_N, model="elastic"))
    assert result.valid, result.warnings
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.initial_gap_nm["run0"], truth["h00_nm"]["run0"],
            result.initial_gap_stderr_nm["run0"])
    cut = result.force_cuts["run0"]
    assert cut["cuts"] >= 2 and cut["fits"] >= 2 and cut["until_gap_nm"] == 20.0, cut
    # the first fit only placed the next cut; the result's fit was checked
    assert result.numerical_check_passed, result.numerical_error
    assert cut["of"] == run.force_all_t_s.size and cut["samples"] < quarter
    # The cut ends where the truth's gap reaches 20 nm, to the fit's own criterion for
    # the cut to stay (2 samples, or 1 %), plus one sample for where the fitted model's
    # E (within 3 standard errors of the truth) puts that instant.
    assert abs(cut["samples"] - n_truth) <= max(2, 0.01 * n_truth) + 1, (cut, n_truth)
    assert result.data["force"]["points"] == cut["samples"]
