"""Tests of the experiment reader (TOML + profiles CSV, see docs/data-format.md).

Pure numpy: no jax is imported, so these run in a fraction of a second.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _helpers import APPARATUS_TOML


def _load_module():
    """The reader's public pieces, as one namespace (they live in three modules)."""
    import types

    from ehdjax._experiment import columns, load, model
    from ehdjax._physics import estimates

    return types.SimpleNamespace(
        ExperimentError=model.ExperimentError, load_experiment=load.load_experiment,
        write_profiles_csv=columns.write_profiles_csv,
        estimate_initial_gap=estimates.estimate_initial_gap)


ex = _load_module()
ExperimentError = ex.ExperimentError

# The paper's apparatus and two runs (docs/data-format.md's own example, as written, is
# read by ``test_the_documented_example_loads_as_written``).
EXAMPLE_TOML = "# experiment.toml\n" + APPARATUS_TOML + """\
# thickness_um = 330        # optional: absent means a half-space

[[run]]
velocity_nm_per_s = 69.0
profiles = "v69.csv"        # relative to this file

[[run]]
velocity_nm_per_s = 137.0
profiles = "v137.csv"
"""

RADIUS_M = 0.0175
H00_NM = {"v69": 2600.4, "v137": 2480.25}
R_UM = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0)
TIMES_S = (0.0, 1.5, 3.0)


def synthetic_rows(h00_nm: float) -> list[tuple[float, float, float]]:
    """(t_s, r_um, h_nm): an undeformed paraboloid at t = 0, then a closing gap."""
    rows = []
    for t in TIMES_S:
        for r in R_UM:
            parabola_nm = (r * 1e-6) ** 2 / (2 * RADIUS_M) * 1e9
            rows.append((t, r, h00_nm - 100.0 * t + parabola_nm))
    return rows


def csv_text(rows, header="t_s,r_um,h_nm") -> str:
    return header + "\n" + "".join(",".join(repr(v) for v in row) + "\n" for row in rows)


def edit(text: str, old: str, new: str) -> str:
    """Replace ``old`` (which must be there, so a test cannot silently test nothing)."""
    assert old in text, old
    return text.replace(old, new)


def write_experiment(tmp_path: Path, toml: str = EXAMPLE_TOML, **csvs: str) -> Path:
    """The experiment TOML plus its two CSVs (overridden by ``csvs``, ``None`` omits)."""
    files = {"v69": csv_text(synthetic_rows(H00_NM["v69"])),
             "v137": csv_text(synthetic_rows(H00_NM["v137"]))}
    files.update(csvs)
    for stem, text in files.items():
        if text is not None:
            (tmp_path / f"{stem}.csv").write_text(text, encoding="utf-8")
    path = tmp_path / "experiment.toml"
    path.write_text(toml, encoding="utf-8")
    return path


def load_with_csv(tmp_path: Path, text: str):
    """Load the example with ``v69.csv`` replaced by ``text``."""
    return ex.load_experiment(write_experiment(tmp_path, v69=text))


def warns(*fragments: str):
    """pytest.warns(UserWarning) whose message holds the fragments, in order."""
    return pytest.warns(UserWarning, match=".*".join(re.escape(f) for f in fragments))


def example_with(tmp_path: Path, old: str, new: str) -> Path:
    """The example experiment with one edit of its TOML text."""
    return write_experiment(tmp_path, edit(EXAMPLE_TOML, old, new))


def raises(*fragments: str):
    """pytest.raises(ExperimentError) whose message holds the fragments, in order."""
    return pytest.raises(ExperimentError, match=".*".join(re.escape(f) for f in fragments))


# ----------------------------------------------------------------------- loading good input


def test_example_loads_in_si(tmp_path):
    exp = ex.load_experiment(write_experiment(tmp_path))
    assert exp.path == tmp_path / "experiment.toml"
    assert exp.viscosity_Pa_s == 0.2
    assert exp.radius_m == 0.0175
    assert exp.stiffness_N_per_m == 165.3
    assert exp.poisson_ratio == 0.5
    assert exp.thickness_m is None
    assert [run.name for run in exp.runs] == ["v69", "v137"]
    assert [run.index for run in exp.runs] == [1, 2]
    v69, v137 = exp.runs
    assert v69.velocity_m_per_s == pytest.approx(69e-9, rel=1e-15)
    assert v137.velocity_m_per_s == pytest.approx(137e-9, rel=1e-15)
    assert v69.profiles_path == tmp_path / "v69.csv"
    rows = np.array(synthetic_rows(H00_NM["v69"]))
    for got, column, scale in ((v69.t_s, 0, 1.0), (v69.r_m, 1, 1e-6), (v69.h_m, 2, 1e-9)):
        assert got.dtype == np.float64
        np.testing.assert_allclose(got, rows[:, column] * scale, rtol=1e-15)
    assert v69.t_end_s == 3.0
    assert v69.motor_stop_s is None and v69.duration_s is None


def test_the_documented_example_loads_as_written(tmp_path):
    # docs/data-format.md's first TOML block, with its comments and commented-out keys,
    # is what a user copies: it must load as it stands (its run with profiles beside a
    # CSV, its other run simulated only).
    import re

    docs = Path(__file__).resolve().parents[1] / "docs" / "data-format.md"
    toml = re.findall(r"```toml\n(.*?)```", docs.read_text(), re.S)[0]
    exp = ex.load_experiment(write_experiment(tmp_path, toml, v69=None))
    assert (exp.viscosity_Pa_s, exp.radius_m, exp.stiffness_N_per_m) == (0.2, 0.0175, 165.3)
    assert exp.thickness_m is None
    measured, simulated = exp.runs
    assert measured.name == "v137" and measured.has_profiles
    assert simulated.initial_gap_m == pytest.approx(2500e-9, rel=1e-15)
    assert simulated.duration_s == 40 and not simulated.has_profiles


def test_initial_gap_estimated_from_earliest_profile(tmp_path):
    exp = ex.load_experiment(write_experiment(tmp_path))
    for run in exp.runs:
        assert not run.initial_gap_given
        assert run.initial_gap_m == pytest.approx(H00_NM[run.name] * 1e-9, rel=1e-12)


def test_optional_keys(tmp_path):
    toml = edit(EXAMPLE_TOML, "# thickness_um = 330", "thickness_um = 330")
    toml = edit(toml, 'profiles = "v69.csv"',
                'profiles = "v69.csv"\ninitial_gap_nm = 2500\nmotor_stop_s = 2.0')
    toml += "\n[[run]]\nvelocity_nm_per_s = 50\ninitial_gap_nm = 3000.5\nduration_s = 40\n"
    exp = ex.load_experiment(write_experiment(tmp_path, toml))
    assert exp.thickness_m == pytest.approx(330e-6, rel=1e-15)
    v69, v137, sim = exp.runs
    assert v69.initial_gap_given and v69.initial_gap_m == pytest.approx(2500e-9, rel=1e-15)
    assert v69.motor_stop_s == 2.0 and v69.duration_s is None
    assert not v137.initial_gap_given
    assert sim.name == "run3" and sim.index == 3 and sim.profiles_path is None
    assert sim.duration_s == 40.0 and sim.t_end_s == 40.0
    assert sim.initial_gap_m == pytest.approx(3000.5e-9, rel=1e-15)
    assert sim.velocity_m_per_s == pytest.approx(50e-9, rel=1e-15)
    for arr in (sim.t_s, sim.r_m, sim.h_m):
        assert arr.shape == (0,) and arr.dtype == np.float64


def test_duration_with_profiles_sets_end(tmp_path):
    toml = edit(EXAMPLE_TOML, 'profiles = "v69.csv"', 'profiles = "v69.csv"\nduration_s = 10')
    v69 = ex.load_experiment(write_experiment(tmp_path, toml)).runs[0]
    assert v69.duration_s == 10.0 and v69.t_end_s == 10.0


def test_columns_any_order_blank_lines_and_bom(tmp_path):
    rows = synthetic_rows(H00_NM["v69"])
    text = "\ufeffh_nm,t_s,r_um\r\n\r\n" + "".join(f"{h!r},{t!r},{r!r}\r\n\n" for t, r, h in rows)
    run = load_with_csv(tmp_path, text).runs[0]
    np.testing.assert_allclose(run.t_s, [t for t, _, _ in rows])
    np.testing.assert_allclose(run.h_m, [h * 1e-9 for _, _, h in rows], rtol=1e-15)
    assert run.t_s.size == len(rows)  # every point kept


def test_run_arrays_are_read_only(tmp_path):
    run = ex.load_experiment(write_experiment(tmp_path)).runs[0]
    with pytest.raises(ValueError):
        run.h_m[0] = 1.0


def test_estimate_initial_gap_uses_only_the_earliest_frame():
    r = np.array([0.0, 1e-5, 2e-5, 0.0, 1e-5])
    h = 1e-6 + r**2 / (2 * RADIUS_M)
    t = np.array([0.5, 0.5 + 5e-10, 0.5, 0.6, 0.6])
    h[3:] -= 3e-7  # a later, closer frame must not pull the estimate down
    assert ex.estimate_initial_gap(t, r, h, RADIUS_M) == pytest.approx(1e-6, rel=1e-12)


def test_estimate_initial_gap_rejects_no_points():
    # a ValueError (the physics knows no files); ExperimentError is one too
    with pytest.raises(ValueError, match="no points"):
        ex.estimate_initial_gap([], [], [], RADIUS_M)


# ----------------------------------------------------------------------- bad TOML


def test_missing_toml_file(tmp_path):
    with raises("nothere.toml", "file not found"):
        ex.load_experiment(tmp_path / "nothere.toml")


def test_unreadable_toml_path(tmp_path):
    (tmp_path / "dir.toml").mkdir()
    with raises("dir.toml", "is a directory"):
        ex.load_experiment(tmp_path / "dir.toml")


def test_toml_not_utf8(tmp_path):
    path = tmp_path / "experiment.toml"
    path.write_bytes(EXAMPLE_TOML.encode().replace(b"# experiment.toml", b"# \xe9t\xe9"))
    with raises("experiment.toml: line 1", "not valid UTF-8"):
        ex.load_experiment(path)


def test_toml_syntax_error_keeps_line(tmp_path):
    path = example_with(tmp_path, "viscosity_Pa_s = 0.2", "viscosity_Pa_s = 0.2 Pa")
    with raises("experiment.toml: TOML syntax error", "line 3"):
        ex.load_experiment(path)


@pytest.mark.parametrize(
    "old, table, key",
    [
        ("viscosity_Pa_s = 0.2", "fluid", "viscosity_Pa_s"),
        ("radius_m = 0.0175", "sphere", "radius_m"),
        ("stiffness_N_per_m = 165.3", "spring", "stiffness_N_per_m"),
        ("poisson_ratio = 0.5", "film", "poisson_ratio"),
    ],
)
def test_missing_required_key(tmp_path, old, table, key):
    path = example_with(tmp_path, old, "")
    with raises(f"experiment.toml: [{table}] {key} is missing"):
        ex.load_experiment(path)


@pytest.mark.parametrize("table", ["fluid", "sphere", "spring", "film"])
def test_missing_table(tmp_path, table):
    path = example_with(tmp_path, f"[{table}]", f"[other_{table}]")
    with pytest.warns(UserWarning, match=f"other_{table}"):
        with raises(f"experiment.toml: missing table [{table}]"):
            ex.load_experiment(path)


def test_table_given_as_value(tmp_path):
    toml = edit(EXAMPLE_TOML, "[fluid]\nviscosity_Pa_s = 0.2", "fluid = 0.2")
    with raises("experiment.toml: fluid must be a table written [fluid], got 0.2"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_no_runs(tmp_path):
    toml = EXAMPLE_TOML.split("[[run]]")[0]
    with raises("experiment.toml: no [[run]] table"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_run_written_as_single_table(tmp_path):
    single = '[run]\nvelocity_nm_per_s = 69\nprofiles = "v69.csv"\n'
    toml = EXAMPLE_TOML.split("[[run]]")[0] + single
    with raises("experiment.toml: [run] must be written [[run]]"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_run_missing_velocity(tmp_path):
    path = example_with(tmp_path, "velocity_nm_per_s = 137.0", "")
    with raises("experiment.toml: [[run]] #2: velocity_nm_per_s is missing"):
        ex.load_experiment(path)


@pytest.mark.parametrize(
    "value, shown",
    [
        ('"0.2"', "the string '0.2' (remove the quotes)"),
        ('"thick"', "the string 'thick'"),
        ("true", "true"),
        ("[0.2]", "an array"),
    ],
)
def test_wrong_type(tmp_path, value, shown):
    path = example_with(tmp_path, "viscosity_Pa_s = 0.2", f"viscosity_Pa_s = {value}")
    with raises(f"experiment.toml: [fluid] viscosity_Pa_s must be a positive number, got {shown}"):
        ex.load_experiment(path)


def test_toml_integers_are_numbers(tmp_path):
    toml = edit(EXAMPLE_TOML, "velocity_nm_per_s = 69.0", "velocity_nm_per_s = 69")
    toml = edit(toml, "poisson_ratio = 0.5", "poisson_ratio = 0")
    exp = ex.load_experiment(write_experiment(tmp_path, toml))
    assert exp.runs[0].velocity_m_per_s == pytest.approx(69e-9, rel=1e-15)
    assert exp.poisson_ratio == 0.0


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1" + "0" * 400])
def test_non_finite(tmp_path, value):
    path = example_with(tmp_path, "radius_m = 0.0175", f"radius_m = {value}")
    with raises("experiment.toml: [sphere] radius_m must be finite, got"):
        ex.load_experiment(path)


@pytest.mark.parametrize(
    "old, new, where",
    [
        ("viscosity_Pa_s = 0.2", "viscosity_Pa_s = 0", "[fluid] viscosity_Pa_s"),
        ("radius_m = 0.0175", "radius_m = -0.0175", "[sphere] radius_m"),
        ("stiffness_N_per_m = 165.3", "stiffness_N_per_m = 0.0", "[spring] stiffness_N_per_m"),
        ("velocity_nm_per_s = 137.0", "velocity_nm_per_s = -3", "[[run]] #2: velocity_nm_per_s"),
        ("# thickness_um = 330", "thickness_um = 0", "[film] thickness_um"),
        ('"v69.csv"        #', '"v69.csv"\ninitial_gap_nm = -5 #', "[[run]] #1: initial_gap_nm"),
        ('"v69.csv"        #', '"v69.csv"\nmotor_stop_s = 0 #', "[[run]] #1: motor_stop_s"),
        ('"v69.csv"        #', '"v69.csv"\nduration_s = -1 #', "[[run]] #1: duration_s"),
    ],
)
def test_non_positive(tmp_path, old, new, where):
    value = new.split("=")[1].split("#")[0].strip()
    path = example_with(tmp_path, old, new)
    with raises(f"experiment.toml: {where} must be a positive number, got {value}"):
        ex.load_experiment(path)


@pytest.mark.parametrize("value", ["0.6", "-0.1"])
def test_poisson_ratio_out_of_range(tmp_path, value):
    path = example_with(tmp_path, "poisson_ratio = 0.5", f"poisson_ratio = {value}")
    with raises(f"experiment.toml: [film] poisson_ratio must lie in [0, 0.5], got {value}"):
        ex.load_experiment(path)


def test_run_without_profiles_or_duration(tmp_path):
    toml = EXAMPLE_TOML + "\n[[run]]\nvelocity_nm_per_s = 50\ninitial_gap_nm = 3000\n"
    with raises("experiment.toml: [[run]] #3: has neither data (profiles, force) nor duration_s"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_run_without_profiles_or_initial_gap(tmp_path):
    toml = EXAMPLE_TOML + "\n[[run]]\nvelocity_nm_per_s = 50\nduration_s = 10\n"
    with raises("experiment.toml: [[run]] #3: has no profiles, so it needs initial_gap_nm"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_profiles_not_a_string(tmp_path):
    path = example_with(tmp_path, 'profiles = "v137.csv"', "profiles = 137")
    with raises("experiment.toml: [[run]] #2: profiles must be a file name (a string), got 137"):
        ex.load_experiment(path)


def test_profiles_file_missing(tmp_path):
    path = write_experiment(tmp_path, v137=None)
    with raises("experiment.toml: [[run]] #2: profiles file 'v137.csv' not found",
                str(tmp_path / "v137.csv")):
        ex.load_experiment(path)


def test_profiles_relative_to_toml_folder(tmp_path, monkeypatch):
    path = write_experiment(tmp_path)
    monkeypatch.chdir(tmp_path.parent)  # the working directory must not matter
    assert ex.load_experiment(path).runs[1].name == "v137"


def test_profiles_is_a_directory(tmp_path):
    path = write_experiment(tmp_path, v137=None)
    (tmp_path / "v137.csv").mkdir()
    with raises("experiment.toml: [[run]] #2: profiles 'v137.csv' is not a file"):
        ex.load_experiment(path)


def test_unknown_key_warns_with_suggestion(tmp_path):
    toml = edit(EXAMPLE_TOML, '"v69.csv"        #', '"v69.csv"\nintial_gap_nm = 2500 #')
    with warns("experiment.toml: [[run]] #1: unknown key 'intial_gap_nm' is ignored",
               "did you mean 'initial_gap_nm'?"):
        exp = ex.load_experiment(write_experiment(tmp_path, toml))
    assert not exp.runs[0].initial_gap_given  # ignored, not half-used


def test_unknown_table_warns_with_suggestion(tmp_path):
    toml = EXAMPLE_TOML + "\n[films]\nthickness_um = 330\n"
    with warns("top level: unknown key 'films' is ignored", "did you mean 'film'?"):
        exp = ex.load_experiment(write_experiment(tmp_path, toml))
    assert exp.thickness_m is None


def test_duplicate_run_names_warn(tmp_path):
    toml = EXAMPLE_TOML + '\n[[run]]\nvelocity_nm_per_s = 70\nprofiles = "v69.csv"\n'
    with warns("[[run]] #1 and #3 have the same name 'v69'"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_misplaced_key_warns_with_its_table(tmp_path):
    toml = edit(EXAMPLE_TOML, "radius_m = 0.0175", "radius_m = 0.0175\nthickness_um = 330")
    with warns("[sphere]: unknown key 'thickness_um' is ignored", "it belongs in [film]"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_duration_before_last_measurement(tmp_path):
    toml = edit(EXAMPLE_TOML, 'profiles = "v69.csv"', 'profiles = "v69.csv"\nduration_s = 2')
    with raises("experiment.toml: [[run]] #1: the run ends at 2 s (duration_s or the "
                "schedule), before the last measured time t_s = 3"):
        ex.load_experiment(write_experiment(tmp_path, toml))


def test_motor_stop_after_end_warns(tmp_path):
    toml = edit(EXAMPLE_TOML, 'profiles = "v69.csv"', 'profiles = "v69.csv"\nmotor_stop_s = 5')
    with warns("[[run]] #1: motor_stop_s = 5 is not before the end"):
        ex.load_experiment(write_experiment(tmp_path, toml))


# ----------------------------------------------------------------------- bad CSV


def test_csv_binary(tmp_path):
    with raises("v69.csv: line 2", "binary"):
        ex.load_experiment(write_experiment(tmp_path, v69="t_s,r_um,h_nm\n\x00\x01\x02"))


def test_csv_not_utf8(tmp_path):
    path = write_experiment(tmp_path)
    (tmp_path / "v69.csv").write_bytes(b"t_s,r_um,h_nm\n0,0,2600\n0,1,26\xb500\n")
    with raises("v69.csv: line 3", "not valid UTF-8"):
        ex.load_experiment(path)


@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_csv_empty(tmp_path, text):
    with raises("v69.csv: file is empty"):
        load_with_csv(tmp_path, text)


def test_csv_without_header(tmp_path):
    with raises("v69.csv: line 1: no header"):
        load_with_csv(tmp_path, "0.0,0.0,2600.4\n0.0,2.0,2600.9\n")


def test_csv_header_missing_column(tmp_path):
    with raises("v69.csv: line 1: header is missing column(s) h_nm", "'h_um'"):
        load_with_csv(tmp_path, "t_s,r_um,h_um\n0,0,2.6\n")


def test_csv_header_repeated_column(tmp_path):
    with raises("v69.csv: line 1: header repeats column(s) t_s"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm,t_s\n0,0,2600,0\n")


def test_csv_extra_columns_warn(tmp_path):
    text = csv_text([(t, r, h, 21.5) for t, r, h in synthetic_rows(2600.4)], "t_s,r_um,h_nm,T_C")
    with warns("v69.csv: line 1: ignoring extra column(s) 'T_C'"):
        run = load_with_csv(tmp_path, text).runs[0]
    assert run.t_s.size == len(TIMES_S) * len(R_UM)


def test_csv_wrong_cell_count(tmp_path):
    with raises("v69.csv: line 3: expected 3 cells", "got 4"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n0,0,2600\n0,2,2600,5\n")


def test_csv_empty_cell(tmp_path):
    with raises("v69.csv: line 2: r_um cell is empty"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n0, ,2600\n")


def test_csv_non_numeric(tmp_path):
    with raises("v69.csv: line 4: h_nm is not a number: '2600nm'"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n0,0,2600\n0,1,2600\n0,2,2600nm\n")


@pytest.mark.parametrize("cell", ["nan", "NaN", "inf", "-Infinity"])
def test_csv_non_finite(tmp_path, cell):
    with raises(f"v69.csv: line 3: t_s must be finite, got '{cell}'"):
        load_with_csv(tmp_path, f"t_s,r_um,h_nm\n0,0,2600\n{cell},1,2600\n")


def test_csv_negative_time(tmp_path):
    with raises("v69.csv: line 3: t_s must not be negative", "got -0.5"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n0,0,2600\n-0.5,1,2600\n")


def test_csv_negative_radius(tmp_path):
    with raises("v69.csv: line 2: r_um must not be negative", "got -2"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n0,-2,2600\n")


@pytest.mark.parametrize("cell", ["0", "-12.5"])
def test_csv_non_positive_gap(tmp_path, cell):
    with raises("v69.csv: line 3: h_nm must be positive", f"got {cell}"):
        load_with_csv(tmp_path, f"t_s,r_um,h_nm\n0,0,2600\n1,0,{cell}\n")


def test_csv_no_data_rows(tmp_path):
    with raises("v69.csv: no data rows after the header"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n\n")


def test_csv_duplicated_point_names_both_lines(tmp_path):
    text = "t_s,r_um,h_nm\n0,0,2600\n\n0,2,2601\n1,0,2500\n0.0,2.0,2603\n"
    with raises("v69.csv: line 6 repeats the point t_s = 0, r_um = 2 of line 4"):
        load_with_csv(tmp_path, text)


def test_csv_line_numbers_count_blank_lines(tmp_path):
    with raises("v69.csv: line 5: h_nm is not a number"):
        load_with_csv(tmp_path, "t_s,r_um,h_nm\n\n0,0,2600\n\n0,1,abc\n")


def test_csv_gap_in_metres_warns(tmp_path):
    rows = [(t, r, h * 1e-9) for t, r, h in synthetic_rows(2600.4)]
    toml = edit(EXAMPLE_TOML, '"v69.csv"        #', '"v69.csv"\ninitial_gap_nm = 2600 #')
    with warns("v69.csv: median h_nm is 2.45e-06 nm, below 1 nm"):
        ex.load_experiment(write_experiment(tmp_path, toml, v69=csv_text(rows)))


def test_csv_gap_too_large_warns(tmp_path):
    rows = [(t, r, h * 1e6) for t, r, h in synthetic_rows(2600.4)]
    with warns("v69.csv: median h_nm is 2.45e+09 nm, over 1 mm"):
        load_with_csv(tmp_path, csv_text(rows))


def test_csv_radius_in_nanometres_warns(tmp_path):
    rows = [(t, r * 1e5, h) for t, r, h in synthetic_rows(2600.4)]
    toml = edit(EXAMPLE_TOML, '"v69.csv"        #', '"v69.csv"\ninitial_gap_nm = 2600 #')
    with warns("v69.csv: median r_um is", "nanometres typed as micrometres"):
        ex.load_experiment(write_experiment(tmp_path, toml, v69=csv_text(rows)))


def test_estimated_gap_not_positive(tmp_path):
    # r in the wrong unit makes h - r^2/(2R) negative: refuse rather than simulate nonsense.
    rows = [(t, r * 1e3, h) for t, r, h in synthetic_rows(2600.4)]
    with warns("v69.csv: largest r_um is 40000 um, beyond the sphere radius"):
        with raises("v69.csv: the initial gap estimated from the earliest", "not positive"):
            load_with_csv(tmp_path, csv_text(rows))


# ----------------------------------------------------------------------- writing


def test_write_profiles_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    t = np.repeat([0.0, 0.25, 1.0 / 3.0], 4)
    r = np.tile([0.0, 1.234567e-6, 2.5e-5, 1e-4], 3)
    h = 2.6e-6 + r**2 / (2 * RADIUS_M) - 1e-7 * t + rng.uniform(0, 1e-9, t.size)
    ex.write_profiles_csv(tmp_path / "v69.csv", t, r, h)
    assert (tmp_path / "v69.csv").read_text().splitlines()[0] == "t_s,r_um,h_nm"
    path = tmp_path / "experiment.toml"
    one_run = '[[run]]\nvelocity_nm_per_s = 69\nprofiles = "v69.csv"\n'
    path.write_text(EXAMPLE_TOML.split("[[run]]")[0] + one_run)
    run = ex.load_experiment(path).runs[0]
    np.testing.assert_array_equal(run.t_s, t)
    np.testing.assert_allclose(run.r_m, r, rtol=1e-15)
    np.testing.assert_allclose(run.h_m, h, rtol=1e-15)


def test_write_profiles_refuses_to_overwrite(tmp_path):
    path = tmp_path / "out.csv"
    path.write_text("keep me\n")
    with raises("out.csv: file exists; pass overwrite=True"):
        ex.write_profiles_csv(path, [0.0], [0.0], [1e-6])
    assert path.read_text() == "keep me\n"
    ex.write_profiles_csv(path, [0.0], [0.0], [1e-6], overwrite=True)
    assert path.read_text() == "t_s,r_um,h_nm\n0.0,0.0,1000.0\n"


def test_write_profiles_refuses_unloadable_points(tmp_path):
    with raises("bad.csv: refusing to write non-positive h"):
        ex.write_profiles_csv(tmp_path / "bad.csv", [0.0, 1.0], [0.0, 0.0], [1e-6, 0.0])
    with raises("bad.csv: refusing to write values that are not finite"):
        ex.write_profiles_csv(tmp_path / "bad.csv", [0.0], [np.nan], [1e-6])
    assert not (tmp_path / "bad.csv").exists()


def test_module_does_not_import_jax():
    # Reading a data file must stay cheap: every module of the experiment layer imports
    # without JAX (or equinox), whatever the package's __init__ does.
    code = (
        "import sys, pkgutil, importlib, ehdjax._experiment as e\n"
        "for m in pkgutil.iter_modules(e.__path__):\n"
        "    importlib.import_module('ehdjax._experiment.' + m.name)\n"
        "bad = [n for n in ('jax', 'equinox') if n in sys.modules]\n"
        "assert not bad, f'{bad} imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


# ----------------------------------------------------------------------- unit mistakes


def test_velocity_in_metres_per_second_warns(tmp_path):
    # 137 nm/s written in m/s: the motor moves 4e-7 nm in the 3 s of the run.
    path = example_with(tmp_path, "velocity_nm_per_s = 137.0", "velocity_nm_per_s = 1.37e-7")
    with warns("experiment.toml: [[run]] #2: velocity_nm_per_s = 1.37e-07 moves the "
               "surfaces by only 4.11e-07 nm", "instead of nm/s"):
        ex.load_experiment(path)


def test_velocity_that_moves_a_nanometre_does_not_warn(tmp_path):
    import warnings

    path = example_with(tmp_path, "velocity_nm_per_s = 137.0", "velocity_nm_per_s = 0.5")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 1.5 nm over 3 s: slow, but not a unit mistake
        ex.load_experiment(path)


@pytest.mark.parametrize("value, fragment", [
    ("200.0", "[fluid] viscosity_Pa_s = 200 is implausible"),  # fine: inside the range
    ("2000.0", "[fluid] viscosity_Pa_s = 2000 is implausible"),
    ("5e-05", "[fluid] viscosity_Pa_s = 5e-05 is implausible"),
])
def test_viscosity_many_decades_off_warns(tmp_path, value, fragment):
    import warnings

    path = example_with(tmp_path, "viscosity_Pa_s = 0.2", f"viscosity_Pa_s = {value}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ex.load_experiment(path)
    texts = [str(w.message) for w in caught]
    if value == "200.0":
        assert texts == []
    else:
        assert len(texts) == 1 and fragment in texts[0] and "mPa s" in texts[0], texts


@pytest.mark.parametrize("value, warned", [("1.75e-05", False), ("5e-08", True),
                                           ("17.5", True)])
def test_radius_many_decades_off_warns(tmp_path, value, warned):
    import warnings

    path = example_with(tmp_path, "radius_m = 0.0175", f"radius_m = {value}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            ex.load_experiment(path)
        except ExperimentError:
            pass  # a 17.5 m sphere also makes the profiles' gap estimate fail
    hits = [str(w.message) for w in caught if "[sphere] radius_m" in str(w.message)]
    assert bool(hits) == warned, [str(w.message) for w in caught]
    if warned:
        assert f"radius_m = {float(value):g} is implausible" in hits[0]
