"""Measured drives: a recorded trajectory (CSV, or an AFM file's height) as a schedule."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ehdjax import SolverOptions
from ehdjax._experiment.load import MODEL_GAP_FLOOR_M, ExperimentError, load_experiment
from ehdjax._experiment.trajectory import record_noise, simplify

AFM_FILE = Path(__file__).parent / "data" / "afm" / "fmt-jpk-fd_spot3-0192.jpk-force"
HEAD = """[fluid]
viscosity_Pa_s = 0.001
[sphere]
radius_m = 5e-6
[spring]
stiffness_N_per_m = 0.05
[film]
poisson_ratio = 0.5
"""


def _ramps(noise_m, seed=0):
    """An approach (5 um/s, 0.2 s), a hold (0.05 s), a retract (-5 um/s, 0.1 s) sampled
    at 2 kHz, with white noise."""
    t = np.arange(0.0, 0.35 + 1e-12, 5e-4)
    x = 5e-6 * np.minimum(t, 0.2) - 5e-6 * np.clip(t - 0.25, 0.0, None)
    return t, x + noise_m * np.random.default_rng(seed).standard_normal(t.size)


def test_simplify_finds_the_ramps_of_a_noisy_record():
    # 0.3 nm of noise on 1 um ramps: three segments, velocities to 0.1 %, every sample
    # within the tolerance (3x the noise, which the second differences estimate).
    t, x = _ramps(3e-10)
    assert record_noise(x) == pytest.approx(3e-10, rel=0.15)
    pairs, deviation = simplify(t, x)
    assert len(pairs) == 3, pairs
    for (d, v), (d0, v0) in zip(pairs, [(0.2, 5e-6), (0.05, 0.0), (0.1, -5e-6)]):
        assert d == pytest.approx(d0, abs=1e-3)
        assert v == pytest.approx(v0, abs=1e-3 * 5e-6)
    assert deviation <= 6 * record_noise(x - x[0])


def test_a_record_starting_late_holds_before_its_first_sample():
    pairs, _ = simplify(np.array([0.5, 1.0, 1.5]), np.array([0.0, 1e-7, 2e-7]), 1e-10)
    assert pairs[0] == (0.5, 0.0) and pairs[1] == pytest.approx((1.0, 2e-7))


def test_drive_csv_runs_as_its_schedule(tmp_path):
    # A noise-free record of the ramps gives exactly those three segments (to round-off):
    # the run's drive is that schedule.
    t, x = _ramps(0.0)
    lines = ["t_s,travel_nm"] + [f"{float(a)!r},{float(b) * 1e9!r}" for a, b in zip(t, x)]
    (tmp_path / "drive.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "exp.toml").write_text(HEAD + '[[run]]\ndrive = "drive.csv"\n'
                                       "initial_gap_nm = 3000\n")
    run = load_experiment(tmp_path / "exp.toml").runs[0]
    assert len(run.schedule) == 3 and run.drive_deviation_m < 1e-12
    assert run.t_end_s == pytest.approx(0.35)
    durations, velocities = run.segments
    assert velocities == pytest.approx([5e-6, 0.0, -5e-6], abs=1e-12)


@pytest.mark.parametrize("extra, message", [
    ('velocity_nm_per_s = 5\n', "measured motor trajectory. replaces schedule"),
    ('schedule = [[1.0, 5.0]]\n', "measured motor trajectory. replaces schedule"),
])
def test_drive_with_other_motor_keys_is_refused(tmp_path, extra, message):
    (tmp_path / "drive.csv").write_text("t_s,travel_nm\n0,0\n1,5\n")
    (tmp_path / "exp.toml").write_text(HEAD + '[[run]]\ndrive = "drive.csv"\n'
                                       "initial_gap_nm = 3000\n" + extra)
    with pytest.raises(ExperimentError, match=message):
        load_experiment(tmp_path / "exp.toml")


def test_drive_csv_with_wrong_columns_names_the_file(tmp_path):
    (tmp_path / "drive.csv").write_text("t_s,travel_um\n0,0\n1,5\n")
    (tmp_path / "exp.toml").write_text(HEAD + '[[run]]\ndrive = "drive.csv"\n'
                                       "initial_gap_nm = 3000\n")
    with pytest.raises(ExperimentError, match="drive.csv: line 1: header is missing column"):
        load_experiment(tmp_path / "exp.toml")


def test_the_readers_default_cut_is_the_solvers_floor():
    # An AFM curve's default cut is where the model's runs stop: the reader keeps its own
    # copy of the solver's default floor (to import no solver), which must not drift.
    assert MODEL_GAP_FLOOR_M == SolverOptions().min_gap_m


def _afm_experiment(tmp_path, extra=""):
    pytest.importorskip("afmformats")  # the optional extra: pip install -e '.[afm]'
    target = tmp_path / "curve.jpk-force"
    target.write_bytes(AFM_FILE.read_bytes())
    (tmp_path / "exp.toml").write_text(HEAD + '[[run]]\nafm = "curve.jpk-force"\n' + extra)
    return tmp_path / "exp.toml"


def test_afm_file_gives_force_data_and_a_measured_drive(tmp_path):
    # The JPK curve approaches at 5 um/s for 1 s (afmformats' test file; tests/data/afm).
    run = load_experiment(_afm_experiment(tmp_path, "initial_gap_nm = 3000\n")).runs[0]
    assert run.name == "curve" and run.has_force and not run.has_profiles
    durations, velocities = run.segments
    # the recorded approach: net travel over the kept part at about 5 um/s
    assert np.sum(durations * velocities) / np.sum(durations) == pytest.approx(5e-6, rel=0.05)
    # Without a force limit, fitted until the model's gap floor (1 nm): every sample is a
    # candidate, and the fit starts from those the rigid sphere and the baseline explain
    # (``gap_from_approach``), before Reynolds' rigid sphere from h00 = 3000 nm reaches
    # 1 nm.
    assert run.force_until_gap_m == 1e-9 and run.force_all_t_s[0] == 0.0
    assert run.force_all_N.size == run.force_all_t_s.size > run.force_N.size > 100
    from ehdjax._experiment.baseline import baseline_columns
    from ehdjax._physics.estimates import gap_from_approach
    from ehdjax._physics.reynolds import rigid_gap
    t = run.force_all_t_s
    estimate = gap_from_approach(t, run.force_all_N, run.segments,
                                 baseline_columns(("offset", "slope"), t, run.segments),
                                 1e-3, 5e-6, 0.05)
    assert run.force_N.size == estimate.explained
    x0 = rigid_gap(1e-3, 5e-6, 0.05, run.segments, 3e-6, run.force_all_t_s)
    assert np.all(x0[:run.force_N.size] > 1e-9)
    np.testing.assert_array_equal(run.force_N, run.force_all_N[:run.force_N.size])
    # the schedule covers every candidate sample
    assert np.sum(durations) == pytest.approx(run.force_all_t_s[-1], rel=1e-9)
    limited = load_experiment(_afm_experiment(
        tmp_path, "initial_gap_nm = 3000\nafm_max_force_N = 1e-10\n")).runs[0]
    assert limited.force_N.size < run.force_all_N.size and np.max(limited.force_N) <= 1e-10
    assert limited.force_until_gap_m is None  # a force limit alone is a fixed cut
    gap = load_experiment(_afm_experiment(
        tmp_path, "initial_gap_nm = 3000\nfit_until_gap_nm = 25\n")).runs[0]
    # the rigid sphere reaches 25 nm before 1 nm: a first cut no later, and above 25 nm
    assert gap.force_until_gap_m == 25e-9 and 8 <= gap.force_N.size <= run.force_N.size
    assert np.all(x0[:gap.force_N.size] > 25e-9)


@pytest.mark.parametrize("extra, message", [
    ('force = "f.csv"\n', "afm gives the force and the drive; remove force"),
    ('velocity_nm_per_s = 5\n', "remove velocity_nm_per_s"),
    ('afm_segment = "sideways"\n', "segment must be one of"),
    # With no baseline fitted, the fixed offset alone puts every sample above the limit.
    ('afm_max_force_N = 1e-10\nafm_force_offset_N = -1e-9\nafm_baseline = "none"\n',
     "leaves 0 samples before contact"),
    ('afm_baseline = "tilt"\n', "afm_baseline must be one of 'offset\\+slope\\+drag', "
                              "'offset\\+slope', 'offset', 'none', got the string 'tilt'"),
    ('afm_drag_N_s_per_m = "1e-4"\n', "afm_drag_N_s_per_m must be a number, got the string '1e-4' "
                                     "\\(remove the quotes\\)"),
    ('afm_baseline_slope_N_per_m = inf\n', "afm_baseline_slope_N_per_m must be finite"),
    ('fit_until_gap_nm = 0.5\n', r"fit_until_gap_nm = 0.5 is below the model's "
                                  r"minimum-gap floor of 1 nm"),
])
def test_bad_afm_runs_are_refused_with_the_key(tmp_path, extra, message):
    with pytest.raises(ExperimentError, match=message):
        load_experiment(_afm_experiment(tmp_path, extra))
