"""The tracker's per-track record: every field filtered, appended and moved together."""

import numpy as np
import pytest

from episervo.tracking import Tracks
from episervo.tracking.tracks import MATCHED_QUALITY


def _tracks(n: int) -> Tracks:
    ids = np.arange(n, dtype=np.int64) * 10
    px = np.column_stack([np.arange(n), -np.arange(n)]).astype(float)
    return Tracks(ids, px, np.linspace(0.5, 1.0, n), np.arange(n) % 2 == 0)


def test_select_append_and_moved_keep_the_fields_in_step():
    t = _tracks(6)
    keep = np.array([True, False, True, True, False, True])
    s = t.select(keep)
    assert len(s) == 4 and s.ids.tolist() == [0, 20, 30, 50]
    assert s.px[:, 0].tolist() == [0, 2, 3, 5] and s.added.tolist() == [True, True, False, False]
    assert np.array_equal(s.quality, t.quality[keep])
    m = s.append(Tracks.matched(np.array([7, 8]), np.array([[1.0, 2.0], [3.0, 4.0]])))
    assert m.ids.tolist() == [0, 20, 30, 50, 7, 8] and m.ids.dtype == np.int64
    assert m.added[-2:].all() and (m.quality[-2:] == MATCHED_QUALITY).all()
    nf = m.next_frame()
    assert (nf.quality == 1.0).all() and not nf.added.any() and nf.px is m.px
    mv = nf.moved(nf.px + 1.0, np.full(len(nf), 0.25))
    assert np.array_equal(mv.px, m.px + 1.0) and np.array_equal(mv.ids, m.ids)
    c = mv.copy()
    c.px[0] = -5.0
    assert mv.px[0, 0] != -5.0 and np.array_equal(c.ids, mv.ids)


def test_an_empty_record_and_unequal_fields():
    e = Tracks.empty()
    assert len(e) == 0 and e.px.shape == (0, 2) and e.ids.dtype == np.int64
    assert len(e.append(_tracks(3))) == 3
    with pytest.raises(ValueError, match="unequal length"):
        Tracks(np.arange(3), np.zeros((2, 2)), np.ones(3), np.zeros(3, bool))
