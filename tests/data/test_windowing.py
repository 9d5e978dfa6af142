import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from metatra_pyg.data import Tracks, sliding_windows
from metatra_pyg.data.windowing import evenly_spaced_starts


def social_gan_reference(tracks, seq_len, min_agents):
    # Direct transcription of Social-GAN's loop (skip=1): windows of
    # consecutive distinct frames; an agent counts when present in all.
    frames = sorted(set(tracks.frame.tolist()))
    out = []
    for s in range(len(frames) - seq_len + 1):
        fs = frames[s:s + seq_len]
        agents = []
        for a in sorted(set(tracks.agent[np.isin(tracks.frame, fs)].tolist())):
            rows = [np.flatnonzero((tracks.frame == f) & (tracks.agent == a))
                    for f in fs]
            if all(len(r) == 1 for r in rows):
                agents.append((a, tracks.xy[np.concatenate(rows)]))
        if len(agents) >= min_agents:
            out.append((s, agents))
    return out


presence = st.lists(st.lists(st.booleans(), min_size=12, max_size=12),
                    min_size=1, max_size=5)


@settings(max_examples=40, deadline=None)
@given(presence=presence, seq_len=st.integers(2, 6),
       min_agents=st.integers(1, 3))
def test_matches_social_gan_loop(presence, seq_len, min_agents):
    rows = [(f * 10.0, a, a + f * 0.1, -f * 0.2)
            for a, present in enumerate(presence)
            for f, p in enumerate(present) if p]
    if not rows:
        return
    r = np.array(rows)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'h.txt')
    got = sliding_windows(tracks, seq_len, min_agents)
    ref = social_gan_reference(tracks, seq_len, min_agents)
    assert [w.start for w in got] == [s for s, _ in ref]
    for w, (_, agents) in zip(got, ref):
        assert w.agent.tolist() == [a for a, _ in agents]
        np.testing.assert_array_equal(w.pos, np.stack([p for _, p in agents]))
        assert w.pos.shape == (len(agents), seq_len, 2)


def test_stride_and_errors():
    r = np.array([(f, a, 0.0, 0.0) for a in range(2) for f in range(10)])
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'x')
    assert [w.start for w in sliding_windows(tracks, 4, stride=3)] == [0, 3, 6]
    with pytest.raises(ValueError):
        sliding_windows(tracks, 1)


def test_even_spacing_drops_windows_across_a_gap():
    # Frames 0..4 and 10..14 (nobody present in between), two agents.
    frames = [0, 1, 2, 3, 4, 10, 11, 12, 13, 14]
    r = np.array([(f, a, f, a) for f in frames for a in range(2)], float)
    tracks = Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'gap.txt')
    social_gan = sliding_windows(tracks, 4)
    assert [w.start for w in social_gan] == list(range(7))
    even = sliding_windows(tracks, 4, even_spacing=True)
    assert [w.frames.tolist() for w in even] == [[0, 1, 2, 3], [1, 2, 3, 4],
                                                 [10, 11, 12, 13],
                                                 [11, 12, 13, 14]]


def test_evenly_spaced_starts():
    frames = np.array([0., 10, 20, 30, 50, 60, 70])
    assert evenly_spaced_starts(frames, 3).tolist() == [True, True, False,
                                                        False, True]
    assert evenly_spaced_starts(frames, 2).all()
    assert evenly_spaced_starts(frames, 8).size == 0
