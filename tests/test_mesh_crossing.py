"""crossing.py: the rays' test of fillings, and the thread it may run on."""

import numpy as np
import pytest

from flexdrake.environment import crossing


def test_aside_gives_the_value_and_the_error():
    assert crossing.aside(lambda a, b: a * b, 6, 7).result() == 42

    def fails():
        raise ValueError("no")

    with pytest.raises(ValueError, match="no"):
        crossing.aside(fails).result()


def test_crossed_counts_rays_through_a_face_before_their_last_margin():
    # The unit square in z = 0 (two faces), rays straight down at x = 0.25 (face 0 side)
    # and x = 0.75 (face 1 side); margin 2 cm.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    o = np.array([[0.75, 0.25, 1.0], [0.25, 0.75, 1.0]])
    through = crossing.crossed(v, f, o, o - [0, 0, 2.0], 0.02)
    assert through.tolist() == [True, True]
    # Ending 1 cm below the square: within the margin, no crossing.
    short = crossing.crossed(v, f, o, o - [0, 0, 1.01], 0.02)
    assert short.tolist() == [False, False]
    # Only the first ray, through face 0.
    one = crossing.crossed(v, f, o[:1], o[:1] - [0, 0, 2.0], 0.02)
    assert one.tolist() == [True, False]
