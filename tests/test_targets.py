"""Target motions and CSV targets."""

import numpy as np
import pytest

from rhnc.errors import InputError
from rhnc.online.targets import MOTIONS, generate_motion, load_target_csv, resample


@pytest.mark.parametrize("kind", MOTIONS)
def test_motions_are_seeded_and_stay_near_their_ball(kind):
    c, R, speed, dt = np.array([0.12, 0.1]), 0.09, 0.15, 0.02
    a = generate_motion(kind, 5.0, dt, 3, c, R, speed)
    b = generate_motion(kind, 5.0, dt, 3, c, R, speed)
    assert a.shape == (251, 2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, generate_motion(kind, 5.0, dt, 4, c, R, speed))
    assert np.max(np.linalg.norm(a - c, axis=1)) <= R + speed * dt + 1e-12
    steps = np.linalg.norm(np.diff(a, axis=0), axis=1) / dt
    if kind in ("random_accel", "turns", "lissajous"):
        assert steps.max() <= speed + 1e-9
    if kind == "jumps":
        assert np.sum(steps > 0) >= 2  # it jumps, and otherwise stands still
        assert np.sum(steps > 0) <= 5


def test_csv_is_interpolated_at_the_control_period(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t,x,y\n0,0.1,0.0\n0.5,0.2,0.1\n2.0,0.2,0.25\n")
    t, p = load_target_csv(f, 2)
    r = resample(t, p, 0.1)
    assert r.shape == (21, 2)
    np.testing.assert_allclose(r[2], [0.14, 0.04])  # t = 0.2, linear between the first two samples
    np.testing.assert_allclose(r[-1], [0.2, 0.25])


@pytest.mark.parametrize(
    "text, message",
    [
        ("x,y\n1,2\n", "header must be 't,x,y'"),
        ("t,x,y\n", "no samples"),
        ("t,x,y\n0,1\n", "expected 3 values"),
        ("t,x,y\n0,a,1\n", "not a number"),
        ("t,x,y\n0,nan,1\n", "non-finite"),
        ("t,x,y\n0,1,1\n0,1,1\n", "times must increase"),
    ],
)
def test_bad_csv_is_refused(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=message):
        load_target_csv(f, 2)


def test_csv_errors_name_the_file_line_and_a_bom_is_accepted(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("\ufefft,x,y\n\n0,0.1,0.1\n\n1,0.2,x\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"t\.csv:5: not a number"):
        load_target_csv(f, 2)
    f.write_text("\ufefft,x,y\n0,0.1,0.1\n1,0.2,0.2\n", encoding="utf-8")
    assert load_target_csv(f, 2)[1].shape == (2, 2)


def test_absurd_durations_are_refused():
    with pytest.raises(InputError, match="more than 10,000,000 steps"):
        generate_motion("static", 1e300, 0.02, 0, np.zeros(2), 0.1, 0.1)
    with pytest.raises(InputError, match="more than"):
        resample(np.array([0.0, 1e300]), np.zeros((2, 2)), 0.02)
