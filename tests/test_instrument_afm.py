"""AFM curves as instruments record them: a baseline offset, a virtual deflection with
travel, drag on the cantilever body that flips sign with the drive, a nominal piezo height
off the measured one, near and far starts, a trigger turnaround, contact at the end.

The curves come from ``tests/data/make_instrument_data.py`` (``afm_*`` cases): solved on
501 and 1001 nodes to r_max = 40 sqrt(2 R h00) at rtol 1e-9 and extrapolated (never the
fit's grid), written as afmformats .tab files. The tests add seeded Gaussian noise of the
truth's recommended size (50 pN) and require the truth within 3 standard errors (a
1-in-370 chance per parameter to fail by noise), the noise-free fit within 0.3 of one
(its bias), and error bars within 1.5x of the Fisher information at the truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

import fitting

pytest.importorskip("afmformats")

DATA = Path(__file__).parent / "data" / "instrument"
TERMS = {"offset": "force_offset_N", "slope": "virtual_deflection_N_per_m",
         "drag": "drag_N_s_per_m"}


def _copy(case: str, folder: Path, noise_n: float, seed: int = 0, extra: str = "") -> Path:
    """The case's experiment in ``folder``, its force column with Gaussian noise added
    (the .tab file's other columns as recorded), ``extra`` appended to its run table."""
    rng = np.random.default_rng(seed)
    lines = (DATA / case / "curve.tab").read_text().splitlines()
    out = []
    for line in lines:
        if line.startswith("#") or not line.strip():
            out.append(line)
            continue
        cells = line.split("\t")
        cells[0] = f"{float(cells[0]) + noise_n * rng.standard_normal():.9e}"
        out.append("\t".join(cells))
    (folder / "curve.tab").write_text("\r\n".join(out) + "\r\n")
    toml = (DATA / case / "experiment.toml").read_text().rstrip("\n") + "\n" + extra
    (folder / "experiment.toml").write_text(toml)
    return folder / "experiment.toml"


def _truth(case: str) -> dict:
    return json.loads((DATA / case / "truth.json").read_text())


def _within(value, truth, stderr, limit=3.0):
    assert stderr > 0 and abs(value - truth) < limit * stderr, (value, truth, stderr)


def _fit(tmp_path_factory, case, noise=None, seed=0, extra="",
         settings=fitting.FitSettings()):
    truth = _truth(case)
    folder = tmp_path_factory.mktemp(case)
    path = _copy(case, folder, truth["noise_N"] if noise is None else noise, seed, extra)
    experiment = fitting.load_experiment(path)
    return experiment, fitting.fit(experiment, settings), truth


# The trigger curve comes within 13 nm of the film: its fit ends on 121 nodes or more
# (from 41 or 81 the numerical check sends it on to 161), so it starts there.
TRIGGER = fitting.FitSettings(grid_n=121)


@pytest.fixture(scope="module")
def trigger(tmp_path_factory):
    return _fit(tmp_path_factory, "afm_trigger", settings=TRIGGER)


@pytest.fixture(scope="module")
def trigger_noise_free(tmp_path_factory):
    # Told the noisy curve's noise, the fit weighs and checks as it does the noisy one's
    # (estimated from noise-free data, the noise is the model's resolution, and the
    # numerical check would refine the grid for errors far below the noisy error bars
    # the bias is measured against).
    return _fit(tmp_path_factory, "afm_trigger", noise=0.0, settings=dataclasses.replace(
        TRIGGER, force_noise_N=_truth("afm_trigger")["noise_N"]))


def test_approach_gives_h00_without_a_far_field(tmp_path):
    # Reynolds' rigid sphere with the baseline projected out explains the approach from
    # the right h00 only; 1 um (drag several times the probe's force at the start, no
    # flat stretch), 3 um and 10 um starts alike. The estimate only starts the fit: 5 %.
    for case in ("afm_near", "afm_trigger", "afm_far"):
        folder = tmp_path / case
        folder.mkdir()
        run = fitting.load_experiment(_copy(case, folder, _truth(case)["noise_N"])).runs[0]
        h00 = _truth(case)["h00_nm"]["curve"]
        assert run.initial_gap_m * 1e9 == pytest.approx(h00, rel=0.05), case
        assert not run.initial_gap_given and run.baseline_terms == ("offset", "slope", "drag")


def test_trigger_curve_fitted_with_its_baseline(trigger):
    # Approach to a setpoint and retract, Kelvin-Voigt film (tau = 2 ms), offset, slope
    # and drag all unknown: everything within 3 standard errors, a result (exit 0).
    experiment, result, truth = trigger
    assert result.valid, result.warnings
    assert result.model == "kelvin-voigt"
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)
    _within(result.initial_gap_nm["curve"], truth["h00_nm"]["curve"],
            result.initial_gap_stderr_nm["curve"])
    baseline = result.baseline["curve"]
    for term, key in TERMS.items():
        item = baseline[term]
        assert item["status"] == "fitted"
        _within(item["value"], truth[key], item["stderr"])
        assert -1.0 <= item["correlation_with_E"] <= 1.0
    # The drag flips with the drive: the whole curve, retract included, was fitted.
    cut = result.force_cuts["curve"]
    assert cut["samples"] == cut["of"] == truth["samples"]


def _fisher(experiment, result, truth) -> dict:
    """Standard errors from the Fisher information at the truth, on the fit's final grid
    and cut, with the true noise: {"E": Pa, "eta_s": Pa s (viscous truth only)}."""
    from fitting._statistics.noise import data_set
    from fitting._residuals.batch import fit_grid, make_batch
    from fitting._residuals.model import Model, Tolerance
    from fitting._residuals.parameters import Layout

    final = fitting.fitted_experiment(experiment, result)
    runs = list(final.runs)
    data = data_set(runs, None, truth["noise_N"])
    viscous = truth["eta_s_Pa_s"] > 0
    layout = (Layout(True, True, "free", (0,), 1) if viscous
              else Layout(True, False, "fixed_tau", (0,), 1))
    model = Model(final, layout, make_batch(runs, data.weights()), (0.0, 0.0),
                  fit_grid(final, runs, result.grid_n), Tolerance(1e-6))
    e, eta = truth["E_Pa"], truth["eta_s_Pa_s"]
    theta = np.array([math.log(e)] + ([eta / e] if viscous else [])
                     + [truth["h00_nm"]["curve"] - runs[0].initial_gap_m * 1e9])
    _, _, jac = model.jacobian(theta)
    sigma = truth["noise_N"] * data.weights()[1]  # residual units
    cov = sigma**2 * np.linalg.inv(jac.T @ jac)
    out = {"E": e * math.sqrt(cov[0, 0])}
    if viscous:
        out["eta_s"] = math.sqrt(e**2 * cov[1, 1] + eta**2 * cov[0, 0] + 2 * e * eta * cov[0, 1])
    return out


def test_trigger_error_bars_are_what_the_data_allow(trigger):
    # The reported standard errors of E and eta_s within 1.5x of the Fisher information
    # at the truth (the baseline eliminated, h00 free).
    experiment, result, truth = trigger
    fisher = _fisher(experiment, result, truth)
    assert 1 / 1.5 < result.young_modulus_stderr_Pa / fisher["E"] < 1.5
    assert 1 / 1.5 < result.solid_viscosity_stderr_Pa_s / fisher["eta_s"] < 1.5


def test_trigger_noise_free_bias_is_a_fraction_of_an_error_bar(trigger, trigger_noise_free):
    # The same curve without noise: what is left is the method's bias (grid, cut,
    # baseline), to be well inside the noisy fit's error bars.
    _, noisy, truth = trigger
    _, clean, _ = trigger_noise_free
    assert clean.converged
    assert abs(clean.young_modulus_Pa - truth["E_Pa"]) < 0.3 * noisy.young_modulus_stderr_Pa
    assert abs(clean.solid_viscosity_Pa_s - truth["eta_s_Pa_s"]) < (
        0.3 * noisy.solid_viscosity_stderr_Pa_s)
    for term, key in TERMS.items():
        assert abs(clean.baseline["curve"][term]["value"] - truth[key]) < (
            0.3 * noisy.baseline["curve"][term]["stderr"]), term


def test_a_curve_that_starts_close_is_fitted(tmp_path_factory):
    # 1 um away, the drag already several times the probe's force at the first samples:
    # no refusal, no initial_gap_nm needed.
    experiment, result, truth = _fit(tmp_path_factory, "afm_near")
    assert result.valid, result.warnings
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    assert 1 / 1.5 < result.young_modulus_stderr_Pa / _fisher(experiment, result,
                                                              truth)["E"] < 1.5
    _within(result.initial_gap_nm["curve"], truth["h00_nm"]["curve"],
            result.initial_gap_stderr_nm["curve"])
    for term, key in TERMS.items():
        _within(result.baseline["curve"][term]["value"], truth[key],
                result.baseline["curve"][term]["stderr"])


def test_contact_at_the_end_is_cut_off_and_drag_on_one_velocity_is_the_offset(
        tmp_path_factory):
    # An approach into a stiff contact from 157 ms: fitted until the model's gap
    # reaches 20 nm, the cut lands before the contact, with the baseline unknown. On one
    # velocity the drag is a constant force: not told apart from the offset, and said so.
    _, result, truth = _fit(tmp_path_factory, "afm_contact", extra="fit_until_gap_nm = 20\n")
    assert result.valid, result.warnings
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    cut = result.force_cuts["curve"]
    assert cut["t_last_s"] <= truth["last_sample_before_contact_s"] + 1e-9
    # within a few samples of it (2 kHz-5 kHz sampling: 1 ms)
    assert cut["t_last_s"] > truth["last_sample_before_contact_s"] - 1e-3
    baseline = result.baseline["curve"]
    assert baseline["drag"]["status"] == "not identifiable"
    assert any("drag of the baseline cannot be told apart" in w for w in result.warnings)
    # what the offset carries is the offset and the drag's constant force
    v = truth["velocity_nm_per_s"] * 1e-9
    _within(baseline["offset"]["value"], truth["force_offset_N"] + truth["drag_N_s_per_m"] * v,
            baseline["offset"]["stderr"])
    _within(baseline["slope"]["value"], truth["virtual_deflection_N_per_m"],
            baseline["slope"]["stderr"])


def test_fixed_and_simpler_baselines(tmp_path):
    # A term fixed by its key is taken off the force and reported as fixed; the simpler
    # baselines fit fewer terms. Reader only (no fit).
    truth = _truth("afm_trigger")
    path = _copy("afm_trigger", tmp_path, truth["noise_N"],
                 extra=f"afm_drag_N_s_per_m = {truth['drag_N_s_per_m']}\n"
                       'afm_baseline = "offset+slope"\n')
    run = fitting.load_experiment(path).runs[0]
    assert run.baseline_terms == ("offset", "slope")
    assert run.baseline_fixed == (("drag", truth["drag_N_s_per_m"]),)
    raw = fitting.load_experiment(_copy("afm_trigger", tmp_path, truth["noise_N"])).runs[0]
    # the drag's force at the first (approach) sample is off the force
    v = truth["velocity_nm_per_s"] * 1e-9
    assert raw.force_N[0] - run.force_N[0] == pytest.approx(truth["drag_N_s_per_m"] * v,
                                                            rel=1e-6)
    none = fitting.load_experiment(_copy("afm_trigger", tmp_path, truth["noise_N"],
                                         extra='afm_baseline = "none"\n')).runs[0]
    assert none.baseline_terms == () and none.baseline_fixed == ()


def test_drag_that_changes_with_distance_is_said(tmp_path_factory):
    # The cantilever body's drag grows as it comes down (6.0e-5 to 5.0e-5 N s/m over the
    # curve, ``afm_distance_drag``): a constant drag cannot describe it, and the fit says
    # so (the residuals against a drag proportional to travel: delta chi^2 > 28). The
    # film is elastic and the test is of the baseline at the optimum: the elastic fit on
    # 81 nodes without the numerical check, whose grid error moves the statistic by 4 %
    # (measured: 993 unchecked, 1037 checked on 161 nodes, where the check sends it; the
    # model choice and the check are the other curves' to test).
    _, result, truth = _fit(tmp_path_factory, "afm_distance_drag", settings=fitting.FitSettings(
        model="elastic", numerical_check=False))
    trend = result.baseline["curve"]["distance_trend_chi2"]
    assert trend > 28, trend
    assert any("follow the travel" in w for w in result.warnings), result.warnings


def test_a_known_baseline_gives_h00_too(tmp_path):
    # Every term fixed at its truth: nothing is projected out of the scan, which then
    # compares the rigid sphere with the force itself.
    truth = _truth("afm_trigger")
    extra = "".join(f"{key} = {truth[name]!r}\n" for key, name in (
        ("afm_force_offset_N", "force_offset_N"),
        ("afm_baseline_slope_N_per_m", "virtual_deflection_N_per_m"),
        ("afm_drag_N_s_per_m", "drag_N_s_per_m")))
    run = fitting.load_experiment(_copy("afm_trigger", tmp_path, truth["noise_N"],
                                        extra=extra)).runs[0]
    assert run.baseline_terms == () and len(run.baseline_fixed) == 3
    assert run.initial_gap_m * 1e9 == pytest.approx(truth["h00_nm"]["curve"], rel=0.05)
