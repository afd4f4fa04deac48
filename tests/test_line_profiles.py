"""Profiles in an instrument's frame: a line through the apex (``t_s,x_um,h_nm``, an SFA's
spectrometer slit) and an image (``t_s,x_um,y_um,h_nm``), the apex fitted per run, or per
frame (``apex = "per_frame"``: ``line_drift``, the apex drifting 0.8 um per frame).

The data come from ``tests/data/make_instrument_data.py`` (cases ``line_scan``: two runs,
apex at 11.4 and -23.7 um; ``image``: apex (52.3, -17.8) um), solved on 501 and 1001
nodes to r_max = 40 sqrt(2 R h00) at rtol 1e-9 and extrapolated, never the fit's grid,
and sampled at irregular camera positions on both sides of the apex. The CSVs are
noise-free; the tests add the truth's recommended noise (1 nm, seeded) to a copy in
tmp_path and require the truth within 3 standard errors (a 1-in-370 chance per
parameter to fail by noise). One fit per case, shared by its tests; the first grid has
61 nodes (the default is 81), as in tests/test_fit.py: the numerical check refines what
it needs.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import fitting
from fitting._statistics.noise import data_set
from fitting._residuals.batch import fit_grid, make_batch
from fitting._residuals.model import Model, Tolerance
from fitting._residuals.parameters import Layout

DATA = Path(__file__).parent / "data" / "instrument"
GRID_N = 61


def _noisy_copy(case: str, folder: Path, seed: int = 0, run_lines=()) -> tuple[Path, dict]:
    """The case's files copied into ``folder`` with the truth's noise added to h_nm;
    ``run_lines`` appended to the experiment file (its last [[run]] table)."""
    truth = json.loads((DATA / case / "truth.json").read_text())
    rng = np.random.default_rng(seed)
    for path in (DATA / case).iterdir():
        if path.suffix == ".csv":
            lines = path.read_text().splitlines()
            out = [lines[0]]
            for line in lines[1:]:
                *head, h = line.split(",")
                noisy = float(h) + truth["noise_nm"] * rng.standard_normal()
                out.append(",".join(head + [f"{noisy:.6f}"]))
            (folder / path.name).write_text("\n".join(out) + "\n")
        elif path.name == "experiment.toml":
            shutil.copy(path, folder / path.name)
            with open(folder / path.name, "a") as fh:
                fh.write("".join(line + "\n" for line in run_lines))
    return folder / "experiment.toml", truth


def _fit(case: str, folder: Path, run_lines=(), **settings):
    path, truth = _noisy_copy(case, folder, run_lines=run_lines)
    experiment = fitting.load_experiment(path)
    result = fitting.fit(experiment, fitting.FitSettings(**{"grid_n": GRID_N, **settings}),
                         keep_prediction=True)
    return experiment, result, truth


def _within(value, truth, stderr, limit=3.0):
    print(f"fitted {value:.6g} +- {stderr:.2g}, truth {truth:.6g}: "
          f"{(value - truth) / stderr:+.2f} standard errors")
    assert stderr > 0 and abs(value - truth) < limit * stderr, (value, truth, stderr)


@pytest.fixture(scope="module")
def line_fit(tmp_path_factory):
    return _fit("line_scan", tmp_path_factory.mktemp("line_scan"))


@pytest.fixture(scope="module")
def image_fit(tmp_path_factory):
    return _fit("image", tmp_path_factory.mktemp("image"), model="elastic")


@pytest.fixture(scope="module")
def drift_fit(tmp_path_factory):
    # 81 nodes (the default), not 61: E's standard error here is 0.09 %, and from 61 the
    # numerical check goes on to 241 nodes (checked on 481 and 961: twice the time);
    # 81 passes its own check on 161 and 321.
    return _fit("line_drift", tmp_path_factory.mktemp("line_drift"),
                run_lines=['apex = "per_frame"'], grid_n=81)


def test_line_scan_recovers_the_film_h00_and_each_apex(line_fit):
    experiment, result, truth = line_fit
    assert result.valid and result.numerical_check_passed, result.warnings
    assert result.model == "kelvin-voigt"
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)
    for run, h00 in truth["h00_nm"].items():
        _within(result.initial_gap_nm[run], h00, result.initial_gap_stderr_nm[run])
    for run, x_c in truth["apex_x_um"].items():
        (x,), (se,) = result.apex_um[run], result.apex_stderr_um[run]
        _within(x, x_c, se)
    # every nuisance parameter is reported, and its numerical shift
    assert [n for n in result.parameter_names if n.startswith("apex")] == [
        "apex_x_um[run0]", "apex_x_um[run1]"]
    assert "apex_x_um[run0]" in result.numerical_shift
    assert result.residual_rms_nm == pytest.approx(truth["noise_nm"], rel=0.1)
    # the noise estimated without the model, along x (both sides), finds the 1 nm added
    assert result.noise_model_free_nm == pytest.approx(truth["noise_nm"], rel=0.15)


def test_line_scan_error_bars_are_what_the_data_allow(line_fit):
    # The Fisher information at the truth (the fit's final grid, the true 1 nm noise):
    # E's and eta_s's reported errors within 1.5x of it, apexes and h00s free beside them.
    import math

    experiment, result, truth = line_fit
    runs = list(experiment.runs)
    layout = Layout(True, True, "free", (0, 1), 2, (), 0, ((0, 0, 0), (1, 0, 0)))
    batch = make_batch(runs, data_set(runs, None, None).weights())
    model = Model(experiment, layout, batch, (0.0, 0.0), fit_grid(experiment, runs,
                                                                  result.grid_n),
                  Tolerance(1e-6))
    e, eta = truth["E_Pa"], truth["eta_s_Pa_s"]
    theta = np.array([math.log(e), eta / e]
                     + [truth["h00_nm"][r.name] - r.initial_gap_m * 1e9 for r in runs]
                     + [truth["apex_x_um"][r.name] - r.apex_x_m * 1e6 for r in runs])
    _, _, jac = model.jacobian(theta)
    cov = truth["noise_nm"] ** 2 * np.linalg.inv(jac.T @ jac)  # residual units: nm
    e_fisher = e * math.sqrt(cov[0, 0])
    eta_fisher = math.sqrt(e**2 * cov[1, 1] + eta**2 * cov[0, 0] + 2 * e * eta * cov[0, 1])
    assert 1 / 1.5 < result.young_modulus_stderr_Pa / e_fisher < 1.5
    assert 1 / 1.5 < result.solid_viscosity_stderr_Pa_s / eta_fisher < 1.5
    for k, run in enumerate(runs):
        apex_fisher = math.sqrt(cov[4 + k, 4 + k])
        assert 1 / 1.5 < result.apex_stderr_um[run.name][0] / apex_fisher < 1.5


def test_line_scan_report_and_plots(line_fit, tmp_path):
    experiment, result, truth = line_fit
    from fitting._output.plots import write_plots
    from fitting._output.report import summary, write_report
    from fitting._output.record import fit_record

    record = fit_record(result, experiment.path)
    assert set(record["apex_um"]) == {"run0", "run1"}
    assert len(record["apex_um"]["run0"]) == len(record["apex_um_stderr"]["run0"]) == 1
    text = summary(result)
    assert "apex[run0] = x " in text and "apex[run1] = x " in text
    assert "| run0 |" in write_report(result, record)
    write_plots(tmp_path, experiment, result, result.prediction)
    assert (tmp_path / "profiles.png").stat().st_size > 0


def test_image_recovers_the_film_h00_and_the_apex(image_fit):
    experiment, result, truth = image_fit
    assert result.valid and result.numerical_check_passed, result.warnings
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.initial_gap_nm["run0"], truth["h00_nm"]["run0"],
            result.initial_gap_stderr_nm["run0"])
    (x, y), (sx, sy) = result.apex_um["run0"], result.apex_stderr_um["run0"]
    _within(x, truth["apex_x_um"]["run0"], sx)
    _within(y, truth["apex_y_um"]["run0"], sy)


def test_a_drifting_apex_fitted_per_frame_recovers_the_film_h00_and_every_frame(drift_fit,
                                                                                  tmp_path):
    experiment, result, truth = drift_fit
    assert result.valid and not result.misfit and result.numerical_check_passed, \
        result.warnings
    assert result.model == "kelvin-voigt"
    _within(result.young_modulus_Pa, truth["E_Pa"], result.young_modulus_stderr_Pa)
    _within(result.solid_viscosity_Pa_s, truth["eta_s_Pa_s"],
            result.solid_viscosity_stderr_Pa_s)
    _within(result.initial_gap_nm["run0"], truth["h00_nm"]["run0"],
            result.initial_gap_stderr_nm["run0"])
    # fit.json's shape: per frame [t_s, x] (and the errors alike), in time order
    frames = result.apex_um["run0"]
    errors = result.apex_stderr_um["run0"]
    times = truth["frame_times_s"]["run0"]
    assert [row[0] for row in frames] == [row[0] for row in errors] == times
    assert all(len(row) == 2 for row in frames + errors)
    # Every frame within 3 standard errors of its truth. Each frame's apex is its own
    # parameter, pinned by its own 51 points (correlations between frames below 0.01), so
    # the 21 deviations are nearly independent: for an arbitrary seed all 21 pass with
    # probability 0.9973^21 = 0.945 (at seed 0 the largest is 2.5; "95 % within 2" would
    # fail one seed in four: with 21 frames it allows a single frame beyond 2, and two
    # or more happen with probability 0.25).
    for (t, x), (_, se), x_true in zip(frames, errors, truth["apex_x_um"]["run0"]):
        _within(x, x_true, se)
    # and the drift, the least-squares slope of the frames' apexes, with its error
    (rate, rate_se), = result.apex_drift_um_per_s["run0"].values()
    _within(rate, truth["apex_drift_um_per_s"], rate_se)
    names = [n for n in result.parameter_names if n.startswith("apex")]
    assert names == [f"apex_x_um[run0, frame {k}]" for k in range(len(times))]
    assert result.residual_rms_nm == pytest.approx(truth["noise_nm"], rel=0.1)


def test_a_drifting_apex_report_and_plots(drift_fit, tmp_path):
    experiment, result, truth = drift_fit
    from fitting._output.plots import write_plots
    from fitting._output.report import summary, write_report
    from fitting._output.record import fit_record

    record = fit_record(result, experiment.path)
    assert len(record["apex_um"]["run0"]) == len(truth["frame_times_s"]["run0"])
    assert set(record["apex_drift_um_per_s"]["run0"]) == {"x"}
    lines = [line for line in summary(result).splitlines() if line.startswith("apex[run0]")]
    assert len(lines) == 1 and "21 frames" in lines[0] and "t 0 s" in lines[0]
    assert "t 50 s" in lines[0] and "drift x +0.3" in lines[0] and "um/s" in lines[0]
    report = write_report(result, record)
    assert "Apex of run0 per frame" in report and "| 47.5 | " in report
    write_plots(tmp_path, experiment, result, result.prediction)
    assert (tmp_path / "profiles.png").stat().st_size > 0


def test_a_drifting_apex_fitted_once_per_run_is_a_misfit(tmp_path):
    # The same data with one apex for the whole run: the one apex it finds (17 um, the
    # frames' running from 11.4 to 27.4 um) is 6 to 10 um off at the ends, which the
    # profiles' slope (r/R: 0.005 at 90 um) turns into tens of nm of smooth, odd
    # residual structure in x about the apex.
    # The numerical check is off: it only corrects the discretisation by fractions of a
    # standard error, and the residuals are twenty times the noise before and after it.
    _, result, truth = _fit("line_drift", tmp_path, numerical_check=False)
    assert not result.valid and result.misfit, result.warnings
    profiles = result.data["profiles"]
    # Without the check the structure test is reported, not decisive (the grid's own
    # error is smooth too), and here it is overwhelming.
    assert profiles["misfit_above_noise"] and profiles["lack_of_fit"]["p_value"] < 1e-100
    assert result.residual_rms_nm > 5 * truth["noise_nm"]
    assert len(result.apex_um["run0"]) == 1 and not result.apex_drift_um_per_s


def test_apex_columns_of_the_jacobian_match_finite_differences(image_fit):
    # The apex moves only the sampling: its columns are the derivative of the sampling at
    # the solution (no tangent through the solve). Checked against central differences,
    # with the apex placed exactly on a measured point (r = 0 there: sqrt is never
    # differentiated at 0, the derivative is finite and the symmetric one, 0, as a
    # central difference gives). The image fit's elastic program is reused (the same
    # layout, grid and shapes).
    experiment = fitting.load_experiment(DATA / "image" / "experiment.toml")
    runs = list(experiment.runs)
    batch = make_batch(runs, data_set(runs, None, None).weights())
    layout = Layout(True, False, "fixed_tau", (0,), 1, (), 0, ((0, 0, 0), (0, 1, 0)))
    model = Model(experiment, layout, batch, (0.0, 0.0), fit_grid(experiment, runs, GRID_N),
                  Tolerance(1e-6))
    run = runs[0]
    on_point = (_exactly(run.x_m[5] - run.apex_x_m), _exactly(run.y_m[5] - run.apex_y_m))
    for apex in ((0.3, -0.2), on_point):
        theta = np.array([np.log(1e6), 0.0, *apex])
        _, res, jac = model.jacobian(theta)
        assert np.all(np.isfinite(jac))
        for k in (2, 3):
            step = np.zeros_like(theta)
            step[k] = 1e-4
            fd = (model.jacobian(theta + step)[1] - model.jacobian(theta - step)[1]) / 2e-4
            scale = np.max(np.abs(jac[:, k]))
            assert scale > 1.0  # nm per um: the apex matters
            np.testing.assert_allclose(jac[:, k], fd, atol=1e-5 * scale)


def test_per_frame_apex_columns_touch_only_their_frame(drift_fit):
    # Each frame's apex column is the derivative of its own frame's sampling alone: zero
    # on every other frame's points, and equal to central differences on its own. The
    # drift fit's elastic program on 81 nodes is reused (the same layout and shapes).
    experiment = drift_fit[0]
    runs = list(experiment.runs)
    run = runs[0]
    n_frames = len(run.apex_starts_m)
    batch = make_batch(runs, data_set(runs, None, None).weights())
    layout = Layout(True, False, "fixed_tau", (0,), 1, (), 0,
                    tuple((0, 0, f) for f in range(n_frames)))
    model = Model(experiment, layout, batch, (0.0, 0.0), fit_grid(experiment, runs, 81),
                  Tolerance(1e-6))
    theta = np.concatenate([[np.log(1.2e6), 0.0], np.linspace(-0.3, 0.3, n_frames)])
    _, _, jac = model.jacobian(theta)
    frame = np.asarray(batch.frame)[0][np.asarray(batch.mask)[0] > 0]
    for f in (0, n_frames // 2, n_frames - 1):
        k = 2 + f
        column = jac[:frame.size, k]
        assert np.all(column[frame != f] == 0.0) and np.max(np.abs(column)) > 1.0
        step = np.zeros_like(theta)
        step[k] = 1e-4
        fd = (model.jacobian(theta + step)[1] - model.jacobian(theta - step)[1]) / 2e-4
        np.testing.assert_allclose(jac[:, k], fd, atol=1e-5 * np.max(np.abs(column)))


def _exactly(offset_m: float) -> float:
    """An apex offset (um) that the program's ``1e-6 * apex`` turns into ``offset_m``
    exactly, so that the point's distance from the apex is exactly 0."""
    um = offset_m * 1e6
    for _ in range(64):
        if 1e-6 * um == offset_m:
            return um
        um = np.nextafter(um, np.inf if 1e-6 * um < offset_m else -np.inf)
    raise AssertionError(offset_m)


def _experiment_file(folder: Path, run_lines: list[str], csv_text: str) -> Path:
    (folder / "p.csv").write_text(csv_text)
    toml = ["[fluid]", "viscosity_Pa_s = 0.2", "[sphere]", "radius_m = 0.0175", "[spring]",
            "stiffness_N_per_m = 165.3", "[film]", "poisson_ratio = 0.5", "[[run]]",
            "velocity_nm_per_s = 137.0", 'profiles = "p.csv"'] + run_lines
    path = folder / "experiment.toml"
    path.write_text("\n".join(toml) + "\n")
    return path


def _line_csv(x_c=11.4, header="t_s,x_um,h_nm") -> str:
    x = np.arange(-100.0, 101.0, 10.0) + x_c + 0.5
    rows = [f"{t:g},{xx:.3f},{2500 + (xx - x_c) ** 2 / 0.035 * 1e-3:.4f}"
            for t in (0.0, 2.0) for xx in x]
    return header + "\n" + "\n".join(rows) + "\n"


def test_line_apex_estimated_or_held_by_the_key(tmp_path):
    run = fitting.load_experiment(_experiment_file(tmp_path, [], _line_csv())).runs[0]
    assert run.profile_kind == "line" and run.free_apex_axes == (0,)
    assert run.apex_x_m * 1e6 == pytest.approx(11.4, abs=1e-6)
    assert run.initial_gap_m * 1e9 == pytest.approx(2500.0, abs=1e-3)
    np.testing.assert_allclose(run.r_m, np.abs(run.x_m - run.apex_x_m))
    held = fitting.load_experiment(_experiment_file(tmp_path, ["apex_x_um = 11.0"],
                                                    _line_csv())).runs[0]
    assert held.free_apex_axes == () and held.apex_x_m == pytest.approx(11e-6)


@pytest.mark.parametrize("lines, csv, words", [
    (['apex_x_um = "a"'], _line_csv(), ["experiment.toml", "apex_x_um", "'a'"]),
    (["apex_y_um = 3.0"], _line_csv(), ["experiment.toml", "apex_y_um", "line"]),
    (["apex_x_um = 3.0"], "t_s,r_um,h_nm\n0,0,2500\n0,10,2503\n1,0,2490\n",
     ["experiment.toml", "apex_x_um", "r_um"]),
    ([], _line_csv(header="t_s,x_um,y_nm"), ["p.csv", "h_nm", "y_nm"]),
    (['apex = "per_second"'], _line_csv(), ["experiment.toml", "apex", "'per_second'"]),
    (["apex = 1"], _line_csv(), ["experiment.toml", "apex", "1"]),
    (['apex = "per_frame"'], "t_s,r_um,h_nm\n0,0,2500\n0,10,2503\n1,0,2490\n",
     ["experiment.toml", "apex", "per_frame", "r_um"]),
    (['apex = "per_frame"', "apex_x_um = 11.0"], _line_csv(),
     ["experiment.toml", "apex_x_um", "per_frame"]),
])
def test_bad_line_inputs_are_refused_naming_file_key_and_value(tmp_path, lines, csv, words):
    path = _experiment_file(tmp_path, lines, csv)
    with pytest.raises(fitting.ExperimentError) as err:
        fitting.load_experiment(path)
    message = str(err.value)
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


def test_per_frame_apex_estimated_from_each_frame(tmp_path):
    # The apex moves 3 um between the frames: each frame's own parabola finds its own.
    x = np.arange(-100.0, 101.0, 10.0) + 0.5
    rows = [f"{t:g},{xx + 3.0 * t:.3f},{2500 + (xx - 11.4) ** 2 / 0.035 * 1e-3:.4f}"
            for t in (0.0, 1.0, 2.0) for xx in x]
    csv = "t_s,x_um,h_nm\n" + "\n".join(rows) + "\n"
    run = fitting.load_experiment(_experiment_file(tmp_path, ['apex = "per_frame"'],
                                                   csv)).runs[0]
    assert run.apex_per_frame and run.free_apex_axes == (0,)
    np.testing.assert_allclose(run.apex_frame_t_s, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(run.apex_starts_m[:, 0] * 1e6, [11.4, 14.4, 17.4], atol=1e-6)
    assert run.apex_x_m == run.apex_starts_m[0, 0]
    np.testing.assert_allclose(run.r_m, np.abs(run.x_m - run.apex_starts_m[run.apex_frame_index, 0]))
    per_run = fitting.load_experiment(_experiment_file(tmp_path, ['apex = "per_run"'],
                                                       csv)).runs[0]
    assert not per_run.apex_per_frame and per_run.apex_starts_m.shape == (1, 2)


def test_a_frame_without_a_minimum_is_refused(tmp_path):
    rows = [f"0,{x:g},{3000 - 0.01 * x * x:.4f}" for x in range(-50, 51, 10)]
    path = _experiment_file(tmp_path, [], "t_s,x_um,h_nm\n" + "\n".join(rows) + "\n1,0,2900\n")
    with pytest.raises(fitting.ExperimentError, match=r"p\.csv.*does not bracket a minimum"):
        fitting.load_experiment(path)
