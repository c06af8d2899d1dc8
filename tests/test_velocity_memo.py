"""The memo of ``control.adaptive.reference_velocities`` (issue 20 item 6): a hit only for the
same built-in curve, run length and sample count, and every hit equal to a fresh sampling."""

from __future__ import annotations

import pytest

from formation_lib import FormationReference, circle, lemniscate, line
from formation_lib.control import adaptive

N = 11  # samples: the memo's key, not the sampling, is under test


def test_same_inputs_hit_the_memo_with_the_sampled_result():
    first = adaptive.reference_velocities(circle(radius=2.5, speed=0.7), 30.0, N)
    again = adaptive.reference_velocities(circle(radius=2.5, speed=0.7), 30.0, N)
    assert again is first  # a new but equal curve: the key is its content, not its identity
    assert first == adaptive._sample(circle(radius=2.5, speed=0.7), 30.0, N)


@pytest.mark.parametrize("changed", [
    lambda: (circle(radius=2.6, speed=0.7), 30.0, N),
    lambda: (circle(radius=2.5, speed=0.8), 30.0, N),
    lambda: (circle(radius=2.5, speed=0.7, centre=(1.0, 0.0)), 30.0, N),
    lambda: (circle(radius=2.5, speed=0.7, names=["other"]), 30.0, N),
    lambda: (circle(radius=2.5, speed=0.7), 31.0, N),
    lambda: (circle(radius=2.5, speed=0.7), 30.0, N + 2),
    lambda: (lemniscate(size=2.5), 30.0, N),
    lambda: (line(), 30.0, N),
])
def test_a_changed_parameter_misses_the_memo(changed):
    base = adaptive.reference_velocities(circle(radius=2.5, speed=0.7), 30.0, N)
    args = changed()
    got = adaptive.reference_velocities(*args)
    assert got is not base
    assert got == adaptive._sample(*args)


def test_formations_and_other_curves_are_not_memoised():
    # a formation's follower headings are integrated lazily (history-dependent round-off)
    assert adaptive._memo_key(FormationReference(circle()), 30.0, N) is None
    lead = circle()
    other = type("Sub", (type(lead),), {})(lead._path, closed_form=lead.closed_form)
    assert adaptive._memo_key(other, 30.0, N) is None  # a subclass may read more than the rows


def test_the_memo_is_bounded():
    for i in range(adaptive._MEMO_SIZE + 5):
        adaptive.reference_velocities(circle(radius=1.0 + i), 10.0, N)
    assert len(adaptive._MEMO) == adaptive._MEMO_SIZE
