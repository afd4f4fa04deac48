"""The AFM force-curve reader (ehdjax._experiment.afm) on real instrument files and on bad input.

The example files in tests/data/afm/ come from afmformats' own test data (see the README
there); the .tab and .h5 files are written here by afmformats itself from the JPK file.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ehdjax._experiment.afm import AfmCurve, AfmError, read_afm_curve

DATA = Path(__file__).parent / "data" / "afm"
JPK = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
IBW = DATA / "fmt-igor-fd_SiN_FD_plot.ibw"
CREEP = DATA / "fmt-jpk-cc_pr14-polymergel-2021.06.30.jpk-force"
NO_SPRING = DATA / "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force"

# Facts of the JPK file, from its header (not from afmformats' arrays).
JPK_SPRING_N_PER_M = 0.043493666407368466
JPK_SETPOINT_N = 4e-9
JPK_RATE_HZ = 2000.0
JPK_SPEED_M_PER_S = 5e-6  # both segments last 1 s: 5 um of travel each
JPK_POINTS = 2000  # per segment


@pytest.fixture(scope="module")
def afmformats():
    return pytest.importorskip("afmformats")


@pytest.fixture(scope="module")
def jpk_data(afmformats):
    (curve,) = afmformats.load_data(JPK)
    return curve


@pytest.fixture(scope="module")
def tab_lines(jpk_data, tmp_path_factory):
    """The JPK curve exported by afmformats as .tab: (header columns, data rows)."""
    path = tmp_path_factory.mktemp("tab") / "spot3.tab"
    jpk_data.export_data(path, fmt="tab")
    lines = path.read_text().splitlines()
    return lines


def _write_tab(tmp_path, lines, edit=None, name="edited.tab"):
    """Write `lines` (an afmformats .tab file) after `edit(columns, rows)` changed them."""
    head = [line for line in lines if line.startswith("#")]
    rows = [line.split("\t") for line in lines if line and not line.startswith("#")]
    columns = head[-1].lstrip("# ").split("\t")
    if edit is not None:
        columns, rows = edit(columns, rows)
    text = head[:-1] + ["# " + "\t".join(columns)] + ["\t".join(r) for r in rows]
    path = tmp_path / name
    path.write_text("\r\n".join(text) + "\r\n")
    return path


# --- what is read, in which units and signs ---------------------------------------------


def test_jpk_approach_units_and_signs(afmformats):
    c = read_afm_curve(JPK)
    assert isinstance(c, AfmCurve)
    assert c.segment == "approach" and c.source == JPK and c.index == 0
    assert len(c) == JPK_POINTS
    for a in (c.t_s, c.travel_m, c.force_N, c.travel_measured_m):
        assert a.dtype == np.float64 and a.shape == (JPK_POINTS,)
        assert not a.flags.writeable
    # time: the file's own axis, from 0 s, at the recorded sampling rate
    assert c.t_s[0] == 0.0
    np.testing.assert_allclose(np.diff(c.t_s), 1 / JPK_RATE_HZ, rtol=1e-9)
    # travel toward the surface: zero first, never decreasing, ending at the turning point
    assert c.travel_m[0] == 0.0 and c.travel_measured_m[0] == 0.0
    assert np.all(np.diff(c.travel_m) >= 0)
    assert 2.5e-6 < c.travel_m[-1] < 3e-6  # the calibrated piezo height: 2.69 um
    # the z sensor's travel matches the commanded speed x duration
    np.testing.assert_allclose(c.travel_measured_m[-1], JPK_SPEED_M_PER_S * 1.0, rtol=2e-3)
    # force: flat baseline far away, repulsive (positive) rise at contact up to the setpoint
    baseline = c.force_N[:500].mean()
    assert abs(baseline) < 1e-9
    assert c.force_N[:500].std() < 5e-11
    assert np.argmax(c.force_N) >= JPK_POINTS - 5
    np.testing.assert_allclose(c.force_N[-1] - baseline, JPK_SETPOINT_N, rtol=0.02)
    # metadata: afmformats' keys, SI units
    assert c.spring_constant_N_per_m == pytest.approx(JPK_SPRING_N_PER_M, rel=1e-12)
    assert c.metadata["imaging mode"] == "force-distance"
    assert c.metadata["sensitivity"] == pytest.approx(7.000143623002982e-08)
    assert c.metadata["height (piezo) at first sample"] == pytest.approx(2.87832234e-05)


def test_jpk_retract_and_both(afmformats):
    a = read_afm_curve(JPK, "approach")
    r = read_afm_curve(JPK, "retract")
    b = read_afm_curve(JPK, segment="both")
    assert (len(r), len(b)) == (JPK_POINTS, 2 * JPK_POINTS)
    # the retract keeps the file's time (it starts 1 s in) and moves away: travel < 0
    assert r.t_s[0] == pytest.approx(1.0) and r.t_s[-1] == pytest.approx(1.9995)
    assert r.travel_m[0] == 0.0 and np.all(np.diff(r.travel_m) <= 1e-9)
    assert r.travel_m[-1] < -4e-6
    assert r.force_N[0] > 3e-9 and r.force_N[-1] < 0
    # both: the approach, then the retract, on one strictly increasing time axis
    assert np.all(np.diff(b.t_s) > 0)
    np.testing.assert_array_equal(b.t_s, np.concatenate([a.t_s, r.t_s]))
    np.testing.assert_array_equal(b.force_N, np.concatenate([a.force_N, r.force_N]))
    np.testing.assert_allclose(b.travel_m[:JPK_POINTS], a.travel_m, rtol=0, atol=1e-18)
    shift = r.metadata["height (piezo) at first sample"] - a.metadata[
        "height (piezo) at first sample"]  # both's zero is the approach's first sample
    np.testing.assert_allclose(b.travel_m[JPK_POINTS:], r.travel_m - shift, rtol=0, atol=1e-15)
    assert np.argmax(b.travel_m) in (JPK_POINTS - 1, JPK_POINTS)  # turning point


def test_afmformats_own_exports_read_the_same(afmformats, jpk_data, tab_lines, tmp_path):
    ref = read_afm_curve(JPK, "both")
    tab = read_afm_curve(_write_tab(tmp_path, tab_lines), "both")
    h5 = tmp_path / "spot3.h5"
    jpk_data.export_data(h5, fmt="hdf5")
    hdf = read_afm_curve(h5, "both")
    for other, rtol in ((tab, 1e-7), (hdf, 0)):  # .tab keeps 8 significant digits
        np.testing.assert_allclose(other.t_s, ref.t_s, rtol=rtol, atol=1e-12)
        np.testing.assert_allclose(other.force_N, ref.force_N, rtol=rtol, atol=1e-18)
        np.testing.assert_allclose(other.travel_m, ref.travel_m, rtol=0, atol=1e-11)
        assert other.spring_constant_N_per_m == pytest.approx(JPK_SPRING_N_PER_M)


def test_several_curves_need_an_index(afmformats, jpk_data, tmp_path):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "two.h5"
    with h5py.File(path, "w") as h5:
        jpk_data.export_data(h5, fmt="hdf5")
        jpk_data.export_data(h5, fmt="hdf5")  # afmformats numbers it curve 1
    with pytest.raises(AfmError, match=r"two\.h5: holds 2 curves; choose one with index=0\.\.1"):
        read_afm_curve(path)
    assert read_afm_curve(path, index=1).index == 1
    with pytest.raises(AfmError, match=r"index=2 is out of range"):
        read_afm_curve(path, index=2)
    with pytest.raises(AfmError, match=r"index must be a whole number"):
        read_afm_curve(path, index=True)


def test_asylum_file_signs_and_refusal(afmformats):
    # The convention the reader relies on holds for Asylum files too (afmformats negates
    # their height): the height falls to the turning point, where the force peaks.
    (raw,) = afmformats.load_data(IBW)
    h, f = np.asarray(raw["height (piezo)"]), np.asarray(raw["force"])
    turn = int(np.argmin(h))
    assert 0.4 * h.size < turn < 0.6 * h.size
    assert h[0] - h[turn] > 1e-7 and abs(int(np.argmax(f)) - turn) < 5
    assert f[turn] - f[:100].mean() > 5e-9
    # ... but afmformats gives such files no time axis: refused, and said why
    with pytest.raises(AfmError, match=r"SiN_FD_plot\.ibw: afmformats gives no 'time' column.*"
                                       r"Asylum \.ibw"):
        read_afm_curve(IBW)


# --- bad input: one AfmError line naming the file -----------------------------------------


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("missing.jpk-force", None, "no such file"),
        ("curve.json", b"{}", r"unsupported file type '\.json'; afmformats reads .*\.jpk-force"),
        ("curve", b"x", "unsupported file without an extension"),
        ("curve.JPK-FORCE", b"x", r"case-sensitively: rename it to curve\.jpk-force"),
        ("garbage.jpk-force", b"not a zip file", "does not recognise its content"),
        ("empty.jpk-force", b"", "does not recognise its content"),
        # (afmformats < 0.18.7 lets h5py's OSError through its format detection)
        ("garbage.h5", b"not hdf5", r"does not recognise its content|cannot read it \(OSError"),
        ("garbage.tab", b"hello\n1\t2\n", "does not recognise its content"),
        ("garbage.ibw", b"\x00\x01 not igor", r"afmformats cannot read it \(\w+Error: "),
    ],
)
def test_bad_files(afmformats, tmp_path, caplog, name, content, message):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(AfmError, match=message) as info:
        read_afm_curve(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ") and "\n" not in text
    # afmformats logs each loader failure with its traceback: dropped, the AfmError says it
    assert not [r for r in caplog.records if r.exc_info]


def test_no_traceback_on_stderr(afmformats, tmp_path):
    # Without logging configured, Python prints afmformats' logged traceback to stderr.
    path = tmp_path / "garbage.ibw"
    path.write_bytes(b"\x00\x01 not igor")
    code = ("import sys; from ehdjax._experiment.afm import AfmError, read_afm_curve\n"
            "try:\n    read_afm_curve(sys.argv[1])\n"
            "except AfmError as exc:\n    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True,
                         text=True, check=True, cwd=Path(__file__).parent.parent)
    assert out.stdout.startswith(f"{path}: afmformats cannot read it")
    assert out.stderr == ""


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(AfmError, match=r": not a file$"):
        read_afm_curve(tmp_path)


@pytest.mark.parametrize("segment", ["extend", "Approach", "", None, 0, ("approach",)])
def test_bad_segment(segment):
    with pytest.raises(AfmError, match=r"fd_spot3-0192\.jpk-force: segment must be one of "
                                       r"'approach', 'retract', 'both', got "):
        read_afm_curve(JPK, segment)


def test_where_prefixes_the_message(tmp_path):
    where = "exp.toml: [[run]] #1: afm"
    with pytest.raises(AfmError) as info:
        read_afm_curve(tmp_path / "curve.jpk-force", where=where)
    assert str(info.value) == f"{where}: {tmp_path / 'curve.jpk-force'}: no such file"


def test_not_force_distance_or_no_spring_constant(afmformats):
    with pytest.raises(AfmError, match=r"polymergel.*: curve 0 is a creep-compliance "
                                       r"measurement; only force-distance"):
        read_afm_curve(CREEP)
    with pytest.raises(AfmError, match=r"calibration.*: afmformats cannot convert it to SI "
                                       r"units: the file lacks the metadata .*spring constant"):
        read_afm_curve(NO_SPRING)


def _set(column, row, value):
    def edit(columns, rows):
        rows = [list(r) for r in rows]
        rows[row][columns.index(column)] = value
        return columns, rows
    return edit


def _drop(column):
    def edit(columns, rows):
        k = columns.index(column)
        return ([c for i, c in enumerate(columns) if i != k],
                [[v for i, v in enumerate(r) if i != k] for r in rows])
    return edit


@pytest.mark.parametrize(
    ("edit", "segment", "message"),
    [
        (_set("force", 10, "nan"), "approach",
         r"column 'force' has 1 non-finite value\(s\) in the approach \(first at sample 10\)"),
        (_set("height (piezo)", 2500, "inf"), "retract",
         r"column 'height \(piezo\)' has 1 non-finite .* \(first at sample 2500\)"),
        (_set("force", 2500, "nan"), "both", r"non-finite value\(s\) in the both"),
        (_set("time", 7, "0.003"), "approach",
         r"time is not strictly increasing in the approach: sample 7 at 0\.003 s follows "
         r"sample 6 at 0\.003 s"),
        (_drop("time"), "approach", r"afmformats gives no 'time' column \(it has 'force'"),
        (_drop("height (piezo)"), "approach", r"gives no 'height \(piezo\)' column"),
        (_set("segment", 3, "2"), "approach", r"unexpected segment labels \[2\]"),
    ],
)
def test_bad_columns(afmformats, tab_lines, tmp_path, edit, segment, message):
    path = _write_tab(tmp_path, tab_lines, edit)
    with pytest.raises(AfmError, match=message) as info:
        read_afm_curve(path, segment)
    assert str(info.value).startswith(f"{path}: ")


def test_nan_outside_the_segment_is_not_read(afmformats, tab_lines, tmp_path):
    path = _write_tab(tmp_path, tab_lines, _set("force", 2500, "nan"))
    assert np.isfinite(read_afm_curve(path, "approach").force_N).all()


def test_a_segment_without_samples(afmformats, tab_lines, tmp_path):
    only_approach = lambda columns, rows: (columns, rows[:JPK_POINTS])  # noqa: E731
    path = _write_tab(tmp_path, tab_lines, only_approach)
    assert len(read_afm_curve(path, "both")) == JPK_POINTS
    with pytest.raises(AfmError, match=r"has 0 retract samples; a curve needs at least 2"):
        read_afm_curve(path, "retract")


# --- the optional dependency --------------------------------------------------------------


def test_without_afmformats(monkeypatch):
    monkeypatch.setitem(sys.modules, "afmformats", None)  # makes `import afmformats` fail
    with pytest.raises(AfmError) as info:
        read_afm_curve(JPK, where="exp.toml: [[run]] #1: afm")
    text = str(info.value)
    assert text.startswith(f"exp.toml: [[run]] #1: afm: {JPK}: ")
    assert "needs the optional package afmformats, which is not installed" in text
    assert text.endswith("pip install -e '.[afm]'") and "\n" not in text


def test_import_does_not_import_afmformats():
    code = "import sys, ehdjax._experiment.afm; print('afmformats' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).parent.parent)
    assert out.stdout.strip() == "False"
