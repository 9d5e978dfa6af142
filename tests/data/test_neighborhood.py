import torch

from metatra_pyg.data import radius_edges


def brute_force(pos, radius, batch, loop):
    pairs = set()
    for i in range(pos.size(0)):
        for j in range(pos.size(0)):
            if (i != j or loop) and batch[i] == batch[j] and \
                    float((pos[i] - pos[j]).norm()) <= radius:
                pairs.add((j, i))
    return pairs


def test_matches_brute_force_across_chunks():
    gen = torch.Generator().manual_seed(0)
    pos = torch.rand(57, 2, generator=gen) * 10
    batch = torch.randint(0, 3, (57, ), generator=gen)
    for loop in (False, True):
        edges = radius_edges(pos, 2.0, batch, loop=loop, chunk_size=8)
        got = set(map(tuple, edges.t().tolist()))
        assert len(got) == edges.size(1)
        assert got == brute_force(pos, 2.0, batch, loop)
    # Sorted by target, then source.
    key = edges[1] * 1000 + edges[0]
    assert torch.equal(key, key.sort().values)


def test_empty_and_single():
    assert radius_edges(torch.empty(0, 2), 1.0).shape == (2, 0)
    assert radius_edges(torch.zeros(1, 2), 1.0).shape == (2, 0)


def test_large_scene_is_chunked():
    # 1,000 agents: memory stays O(chunk * N); result equals one big chunk.
    pos = torch.rand(1000, 2, generator=torch.Generator().manual_seed(1))
    pos = pos * 30
    a = radius_edges(pos, 1.5, chunk_size=128)
    b = radius_edges(pos, 1.5, chunk_size=1000)
    assert torch.equal(a, b)
