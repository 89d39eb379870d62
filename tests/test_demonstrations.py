"""Demonstration files, resampling, and the synthetic demonstration sets."""

from pathlib import Path

import numpy as np
import pytest

from ramo_drake.config.errors import RamoInputError
from ramo_drake.learning.demonstrations import (Demonstration, as_demonstration,
                                                load_demonstration, load_demonstrations,
                                                resample, save_demonstration)
from ramo_drake.learning.synthetic_demos import (DemoGeometry, synthetic_demos,
                                                 write_synthetic_demo_set)

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "models" / "demos"


def _demo(with_quat: bool = False) -> Demonstration:
    t = np.linspace(0.0, 1.0, 7) ** 1.3
    p = np.column_stack([np.sin(t), np.cos(t) / 3.0, t**2 + 1e-17])
    quat = None
    if with_quat:
        angle = 0.3 * t
        quat = np.column_stack([np.cos(angle), np.zeros_like(t), np.zeros_like(t), np.sin(angle)])
    return Demonstration(t=t, p_WT=p, quat_WT=quat, source="test")


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
@pytest.mark.parametrize("with_quat", [False, True])
def test_save_load_round_trips_exactly(tmp_path, suffix, with_quat):
    demo = _demo(with_quat)
    path = save_demonstration(demo, tmp_path / f"d{suffix}")
    back = load_demonstration(path)
    assert np.array_equal(back.t, demo.t) and np.array_equal(back.p_WT, demo.p_WT)
    if with_quat:
        assert np.array_equal(back.quat_WT, demo.quat_WT)
    else:
        assert back.quat_WT is None
    assert back.source == str(path)
    assert [p.name for p in tmp_path.iterdir()] == [f"d{suffix}"]  # no temp files left


def test_save_refuses_to_clobber_unless_overwrite(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("keep me")
    with pytest.raises(RamoInputError, match=r"d\.csv: exists already"):
        save_demonstration(_demo(), path)
    assert path.read_text() == "keep me"
    save_demonstration(_demo(), path, overwrite=True)
    assert np.array_equal(load_demonstration(path).p_WT, _demo().p_WT)


GOOD_ROWS = "0,0,0,0\n0.1,1,2,3\n0.2,2,3,4\n"
CSV_FAULTS = {
    "empty": ("", r"file is empty"),
    "blank": ("\n  \n", r"file is empty"),
    "missing_column": ("t,x,y\n0,1,2\n1,2,3\n", r"missing column\(s\) z"),
    "extra_column": ("t,x,y,z,w\n0,1,2,3,4\n1,2,3,4,5\n", r"unexpected column\(s\) w"),
    "partial_quaternion": ("t,x,y,z,qw,qx\n", r"missing column\(s\) qy,qz"),
    "misspelled": ("time,x,y,z\n", r"missing column\(s\) t; unexpected column\(s\) time"),
    "out_of_order": ("t,y,x,z\n", r"out of order"),
    "short_row": ("t,x,y,z\n0,1,2,3\n1,2,3\n", r"line 3 has 3 values, the header has 4"),
    "non_numeric": ("t,x,y,z\n0,1,2,3\n1,2,abc,4\n", r"line 3, column y: 'abc' is not a number"),
    "nan": ("t,x,y,z\n0,1,2,3\n1,2,3,4\n2,nan,3,4\n", r"line 4 has a NaN or infinite value"),
    "inf": ("t,x,y,z\n0,1,2,3\n1,2,inf,4\n", r"line 3 has a NaN or infinite value"),
    "time_repeats": ("t,x,y,z\n0,1,2,3\n1,2,3,4\n\n1,2,3,4\n", r"not strictly increasing at line 5"),
    "time_backwards": ("t,x,y,z\n0,1,2,3\n-1,2,3,4\n", r"not strictly increasing at line 3"),
    "one_sample": ("t,x,y,z\n0,1,2,3\n", r"has 1 sample\(s\); a trajectory needs at least 2"),
    "header_only": ("t,x,y,z\n", r"has 0 sample\(s\)"),
    "bad_quaternion": ("t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n1,0,0,0,2,0,0,0\n", r"quaternion at line 3 is not unit"),
}


@pytest.mark.parametrize("name", sorted(CSV_FAULTS))
def test_malformed_csv_is_refused_naming_file_and_fault(tmp_path, name):
    text, message = CSV_FAULTS[name]
    path = tmp_path / f"{name}.csv"
    path.write_text(text)
    with pytest.raises(RamoInputError, match=rf"{name}\.csv: .*{message}"):
        load_demonstration(path)


def test_good_csv_with_blank_trailing_lines_loads(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text("t, x, y, z\n" + GOOD_ROWS + "\n\n")
    demo = load_demonstration(path)
    assert demo.p_WT.shape == (3, 3) and demo.p_WT[2, 2] == 4.0


@pytest.mark.parametrize(
    "name, setup, message",
    [
        ("missing.csv", None, r"missing\.csv: file not found"),
        ("demo.txt", GOOD_ROWS, r"demo\.txt: unknown demonstration file type '\.txt'"),
        ("garbage.npz", "not a zip", r"garbage\.npz: not a readable NPZ file"),
        ("binary.csv", b"\xff\xfe\x00", r"binary\.csv: not a text"),
    ],
)
def test_unreadable_files_are_refused(tmp_path, name, setup, message):
    path = tmp_path / name
    if isinstance(setup, bytes):
        path.write_bytes(setup)
    elif setup is not None:
        path.write_text(setup)
    with pytest.raises(RamoInputError, match=message):
        load_demonstration(path)


def test_npz_missing_or_bad_arrays_are_refused(tmp_path):
    np.savez(tmp_path / "no_p.npz", t=np.arange(3.0))
    with pytest.raises(RamoInputError, match=r"no_p\.npz: NPZ is missing array\(s\) p_WT"):
        load_demonstration(tmp_path / "no_p.npz")
    np.savez(tmp_path / "shape.npz", t=np.arange(3.0), p_WT=np.zeros((3, 2)))
    with pytest.raises(RamoInputError, match=r"shape\.npz: p_WT must have shape \(3, 3\)"):
        load_demonstration(tmp_path / "shape.npz")


def test_demonstration_validates_in_memory_arrays():
    with pytest.raises(RamoInputError, match="mine: time is not strictly increasing at sample 2"):
        Demonstration(t=[0.0, 1.0, 1.0], p_WT=np.zeros((3, 3)), source="mine")
    with pytest.raises(RamoInputError, match="mine: sample 1 has a NaN"):
        Demonstration(t=[0.0, 1.0], p_WT=[[0, 0, 0], [0, np.nan, 0]], source="mine")
    with pytest.raises(RamoInputError, match=r"array: expected a Demonstration or an array of shape \(T, 4\)"):
        as_demonstration(np.zeros((5, 3)))
    demo = _demo()
    with pytest.raises(ValueError):
        demo.p_WT[0, 0] = 1.0  # frozen really means frozen


def test_resample_by_time_and_by_arc_length():
    # Straight line traversed with speed growing linearly: x = t^2 on t in [0, 1].
    t = np.linspace(0.0, 1.0, 2001)
    demo = Demonstration(t=t, p_WT=np.column_stack([t**2, 0 * t, 0 * t]))
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(resample(demo, 11, by="time")[:, 0], s**2, atol=1e-6)
    np.testing.assert_allclose(resample(demo, 11, by="arc_length")[:, 0], s, atol=1e-12)
    with pytest.raises(RamoInputError, match="n_samples"):
        resample(demo, 1)
    with pytest.raises(RamoInputError, match="by: must be"):
        resample(demo, by="speed")
    still = Demonstration(t=[0.0, 1.0], p_WT=np.zeros((2, 3)), source="still")
    with pytest.raises(RamoInputError, match="still: has zero path length"):
        resample(still, by="arc_length")


def test_corner_targets_are_inset_inside_the_bin():
    g = DemoGeometry()
    corners = g.corner_targets()
    assert corners.shape == (8, 3)
    np.testing.assert_allclose(np.abs(corners[:, 0]), 0.14)
    np.testing.assert_allclose(sorted(set(corners[:, 1].round(6))), [-0.61, -0.43])
    np.testing.assert_allclose(corners[:4, 2], 0.08)
    np.testing.assert_allclose(corners[4:, 2], 0.16)
    with pytest.raises(RamoInputError, match="wall_inset"):
        DemoGeometry(wall_inset=0.2)


def _inside_bin_margin(p: np.ndarray, g: DemoGeometry) -> np.ndarray:
    """Horizontal clearance of each point to the nearest bin wall."""
    half = 0.5 * np.asarray(g.bin_interior_size[:2])
    return np.min(half - np.abs(p[:, :2] - g.bin_floor_center[:2]), axis=1)


def test_synthetic_approaches_descend_vertically_into_the_bin():
    g = DemoGeometry()
    demos = synthetic_demos("approach")
    assert len(demos) == 16
    corners = g.corner_targets()
    for n, demo in enumerate(demos):
        p = demo.p_WT
        assert f"corner={n // 2}" in demo.source
        assert 3.0 <= demo.duration <= 5.0 and np.allclose(np.diff(demo.t), 0.01)
        assert np.linalg.norm(p[0] - g.approach_start) < 0.01
        assert np.linalg.norm(p[-1] - corners[n // 2]) < 0.035  # ~1 cm scatter, clipped at 2
        below_rim = p[:, 2] < g.bin_rim_z + 0.05
        assert _inside_bin_margin(p[below_rim], g).min() > 0.03
        assert np.abs(p[below_rim, :2] - p[-1, :2]).max() < 1e-3  # vertical descent
        assert np.linalg.norm(p[0] - p[1]) < 1e-3 and np.linalg.norm(p[-1] - p[-2]) < 1e-3  # at rest


def test_synthetic_departs_leave_the_wall_then_arc_in_front_of_the_robot():
    g = DemoGeometry()
    demos = synthetic_demos("depart")
    assert len(demos) == 16
    centre = np.asarray(g.bin_floor_center[:2])
    for n, demo in enumerate(demos):
        p = demo.p_WT
        assert f"corner={n // 2}" in demo.source
        assert np.linalg.norm(p[0] - g.corner_targets()[n // 2]) < 0.035
        # Dropped above the box, spread over it as a person fills a box.
        assert np.all(np.abs(p[-1, :2] - g.drop_point[:2]) <= g.drop_spread + 1e-5)
        assert p[-1, 2] == pytest.approx(g.drop_point[2], abs=1e-5)
        # Away from the walls towards the centre before clearing the rim ...
        in_bin = np.flatnonzero(p[:, 2] < g.bin_rim_z + 0.05)
        to_centre = np.linalg.norm(p[in_bin, :2] - centre, axis=1)
        assert to_centre[-1] < 0.5 * to_centre[0]
        assert _inside_bin_margin(p[p[:, 2] < g.bin_rim_z + 0.05], g).min() > 0.03
        # ... then in front of the robot (+x), never over its base at the origin.
        assert p[:, 0].max() > 0.3
        assert np.linalg.norm(p[:, :2], axis=1).min() > 0.25
    drops = np.array([demo.p_WT[-1] for demo in demos])
    assert np.all(np.ptp(drops[:, :2], axis=0) > g.drop_spread)  # over the whole spread


def test_synthetic_sets_are_seeded_and_written_without_clobbering(tmp_path):
    a, b, c = (synthetic_demos("approach", seed=s, per_corner=1) for s in (3, 3, 4))
    assert all(np.array_equal(x.p_WT, y.p_WT) for x, y in zip(a, b))
    assert not np.allclose(a[0].p_WT[:100], c[0].p_WT[:100])
    paths = write_synthetic_demo_set(tmp_path, "depart", seed=2, per_corner=1)
    assert [p.name for p in paths] == [f"depart_c{c}_0.csv" for c in range(8)]
    with pytest.raises(RamoInputError, match="depart_c0_0.csv: exists already"):
        write_synthetic_demo_set(tmp_path, "depart", seed=2, per_corner=1)
    with pytest.raises(RamoInputError, match="kind: must be"):
        write_synthetic_demo_set(tmp_path, "wiggle", seed=2)


@pytest.mark.parametrize("kind", ["approach", "depart"])
def test_shipped_demo_sets_are_the_seeded_synthetic_sets(kind):
    paths = sorted((SHIPPED / kind).glob("*.csv"))
    assert len(paths) == 16
    shipped = {p.name: d for p, d in zip(paths, load_demonstrations(paths))}
    for n, demo in enumerate(synthetic_demos(kind)):
        loaded = shipped[f"{kind}_c{n // 2}_{n % 2}.csv"]
        assert np.array_equal(loaded.t, demo.t) and np.array_equal(loaded.p_WT, demo.p_WT)
