r"""The compact form of the scenes of a dataset cache (cache format 3).

A cache holds the scenes of a split collated into one tree of tensors (the
:meth:`~torch_geometric.data.HeteroData.to_dict` of
:meth:`~torch_geometric.data.InMemoryDataset.collate`) and its slices. Most
of it is redundant: consecutive windows share all but one frame of their
agents' positions, displacements are differences of positions, most
relations are the same at every observed frame, and a scene's last-frame
edges are among its per-frame edges. :func:`encode_scenes` stores instead:

* **positions**: the rows of the tracks tables the windows were cut from
  (those some window uses; float64, sorted by source, agent and frame) and,
  per agent of a scene, the row of its first frame. :obj:`x` and :obj:`y`
  are :obj:`(rows - origin).float()` and the displacements of
  :func:`~metatra_pyg.data.step_features`, the very operations of
  :class:`~metatra_pyg.data.SceneBuilder`;
* **edges**: a relation that is the same at every observed frame as its
  last-frame edges; any other one per frame, its last-frame edges taken
  from them; edges sorted by frame, target and source (as the distance
  rules give them) as a zlib-compressed bit mask of the
  :obj:`[T, N_dst, N_src]` agent pairs of each scene;
* **slices**: a key's slices that equal an earlier key's of the same store
  as that key's name.

Each part is used only when :func:`decode_scenes` gives back the very
tensors (:func:`torch.equal`, dtypes included), which :func:`encode_scenes`
checks; otherwise the tensors are stored as they are (e.g. after a
:obj:`pre_transform` that moves agents). The encoded form holds tensors and
plain data only, for :obj:`torch.load(weights_only=True)`.
"""
import zlib
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from torch import Tensor

from metatra_pyg.data import Tracks, step_features

Tree = Dict[Any, Any]
#: The key of the graph-level attributes in a collated tree.
GLOBAL = '_global_store'
#: A relation is stored as a bit mask only when the mask has at most this
#: many bits per edge (before compression), so that the sparse relations of
#: scenes of thousands of agents stay lists.
MAX_MASK_BITS_PER_EDGE = 64
#: zlib's largest expansion: a mask that claims more is malformed.
_ZLIB_MAX_RATIO = 1032


def _same(a: Any, b: Any) -> bool:
    return isinstance(a, Tensor) and isinstance(b, Tensor) and \
        a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)


def _counts(slices: Tensor) -> Tensor:
    return slices[1:] - slices[:-1]


def _slices(counts: Tensor) -> Tensor:
    return torch.cat([counts.new_zeros(1), counts.cumsum(0)])


def _scene_of(slices: Tensor) -> Tensor:
    # The scene of every element of a key, from its slices [B + 1].
    counts = _counts(slices)
    return torch.repeat_interleave(torch.arange(len(counts)), counts)


# -- positions -------------------------------------------------------------
def _positions(points: Tensor, first: Tensor, origin: Tensor, scene: Tensor,
               obs_len: int, pred_len: int) -> Tuple[Tensor, Tensor]:
    # x and y of the agents whose rows start at first, as SceneBuilder
    # makes them.
    rows = points[first.view(-1, 1) + torch.arange(obs_len + pred_len)]
    rel = (rows - origin[scene].unsqueeze(1)).float()
    return step_features(rel[:, :obs_len]), rel[:, obs_len:].contiguous()


def _first_rows(tracks: Sequence[Tracks], source: List[Any],
                agent: Tensor, frame: Tensor
                ) -> Tuple[Optional[np.ndarray], np.ndarray]:
    # The rows of the tables, sorted by source, agent and frame, and the
    # index among them of each (source, agent, frame) (None if one is not
    # found).
    codes = {s: i for i, s in enumerate(dict.fromkeys(
        [t.source for t in tracks] + source))}
    table = np.concatenate([
        np.stack([np.full(len(t.agent), codes[t.source]), t.agent], 1)
        for t in tracks])
    query = np.stack([np.array([codes[s] for s in source], dtype=np.int64),
                      agent.numpy()], 1)
    table_frame = np.concatenate([t.frame for t in tracks])
    _, pair = np.unique(np.concatenate([table, query]), axis=0,
                        return_inverse=True)
    frames, rank = np.unique(np.concatenate([table_frame, frame.numpy()]),
                             return_inverse=True)
    key = pair.reshape(-1) * len(frames) + rank
    table_key, query_key = key[:len(table)], key[len(table):]
    order = np.argsort(table_key, kind='stable')
    points = np.concatenate([t.xy for t in tracks])[order]
    at = np.searchsorted(table_key[order], query_key)
    found = at < len(order)
    found[found] &= table_key[order][at[found]] == query_key[found]
    return (at if found.all() else None), points


def _encode_positions(tree: Tree, slices: Tree,
                      tracks: Sequence[Tracks]) -> Optional[Dict[str, Any]]:
    # The positions record, the x and y of its node types set to None.
    scenes = tree.get(GLOBAL, {})
    origin, start = scenes.get('origin'), scenes.get('start_frame')
    source = scenes.get('source')
    if not tracks or not isinstance(source, list) or not (
            isinstance(origin, Tensor) and isinstance(start, Tensor) and
            origin.shape == (len(source), 2) and
            start.shape == (len(source), )):
        return None
    types = [nt for nt, store in tree.items() if isinstance(store, dict) and
             all(isinstance(store.get(k), Tensor) and store[k].dim() == dim
                 for k, dim in (('x', 3), ('y', 3), ('agent_id', 1)))]
    if not types:
        return None
    obs_len, pred_len = (tree[types[0]][k].size(1) for k in ('x', 'y'))
    scene = {nt: _scene_of(slices[nt]['x']) for nt in types}
    at, points = _first_rows(
        tracks, [source[i] for nt in types for i in scene[nt].tolist()],
        torch.cat([tree[nt]['agent_id'] for nt in types]),
        torch.cat([start[scene[nt]] for nt in types]).double())
    if at is None:
        return None
    points = torch.from_numpy(points)
    first, lo = {}, 0
    for nt in types:
        store, n = tree[nt], len(scene[nt])
        rows = torch.from_numpy(at[lo:lo + n])
        lo += n
        if n and int(rows.max()) + obs_len + pred_len > len(points):
            continue
        x, y = _positions(points, rows, origin, scene[nt], obs_len, pred_len)
        if _same(x, store['x']) and _same(y, store['y']):
            first[nt] = rows
    if not first:
        return None
    # Only the rows some agent uses, renumbered.
    used = torch.zeros(len(points), dtype=torch.bool)
    for rows in first.values():
        used[(rows.view(-1, 1) + torch.arange(obs_len + pred_len))
             .flatten()] = True
    points = points[used]
    stored = sum(tree[nt][k].numel() * tree[nt][k].element_size()
                 for nt in first for k in ('x', 'y'))
    if points.numel() * points.element_size() + 4 * sum(
            len(rows) for rows in first.values()) >= stored:
        return None  # windows that share no rows (e.g. TrajNet's)
    renumber = used.cumsum(0) - 1
    for nt in first:
        tree[nt]['x'] = tree[nt]['y'] = None
    return {'obs_len': obs_len, 'pred_len': pred_len, 'points': points,
            'first': {nt: renumber[rows] for nt, rows in first.items()}}


def _decode_positions(tree: Tree, slices: Tree,
                      record: Dict[str, Any]) -> None:
    origin = tree[GLOBAL]['origin']
    for nt, first in record['first'].items():
        tree[nt]['x'], tree[nt]['y'] = _positions(
            record['points'], first, origin, _scene_of(slices[nt]['x']),
            record['obs_len'], record['pred_len'])


# -- edges -----------------------------------------------------------------
def _static_frames(index: Tensor, slices: Tensor, num_frames: int
                   ) -> Tuple[Tensor, Tensor, Tensor]:
    # Each scene's edges repeated for frames 0 .. num_frames - 1: the
    # frame_edge_index, frame_edge_time and their slices.
    counts = _counts(slices)
    out = _slices(counts * num_frames)
    scene = _scene_of(out)
    local = torch.arange(int(out[-1])) - out[scene]
    per_scene = counts[scene]
    return (index[:, slices[:-1][scene] + local % per_scene],
            local // per_scene, out)


def _frame_edges(index: Tensor, time: Tensor, slices: Tensor,
                 frame: int) -> Tuple[Tensor, Tensor]:
    # The edges of one frame, and their slices.
    keep = time == frame
    counts = torch.bincount(_scene_of(slices)[keep],
                            minlength=len(slices) - 1)
    return index[:, keep], _slices(counts)


def _mask_bits(index: Tensor, time: Tensor, slices: Tensor,
               sizes: Tensor) -> Optional[Tensor]:
    # The zlib-compressed bit mask of the edges in the [frames, N_dst,
    # N_src] block of each scene (sizes: [B, 3]), or None when the edges
    # are not sorted by frame, target and source or the mask is too large.
    scene = _scene_of(slices)
    frames, n_dst, n_src = sizes[scene].unbind(1)
    src, dst = index
    if not bool(((src >= 0) & (src < n_src) & (dst >= 0) & (dst < n_dst) &
                 (time >= 0) & (time < frames)).all()):
        return None
    offset = _slices(sizes.prod(1))
    total = int(offset[-1])
    if total > MAX_MASK_BITS_PER_EDGE * max(index.size(1), 1):
        return None
    bit = offset[:-1][scene] + (time * n_dst + dst) * n_src + src
    if not bool((bit[1:] > bit[:-1]).all()):
        return None
    mask = np.zeros(total, dtype=bool)
    mask[bit.numpy()] = True
    packed = zlib.compress(np.packbits(mask).tobytes(), 9)
    return torch.frombuffer(bytearray(packed), dtype=torch.uint8)


def _mask_edges(mask: Tensor, sizes: Tensor
                ) -> Tuple[Tensor, Tensor, Tensor]:
    # The edges, frames and slices of a mask of _mask_bits.
    offset = _slices(sizes.prod(1))
    total = int(offset[-1])
    size = (total + 7) // 8
    if size > _ZLIB_MAX_RATIO * mask.numel() + 64:
        raise ValueError(f'a mask of {mask.numel()} bytes cannot hold '
                         f'{total} bits')
    # At most size bytes (a max_length of 0 would be no limit).
    raw = zlib.decompressobj().decompress(mask.numpy().tobytes(),
                                          size) if size else b''
    if len(raw) != size:
        raise ValueError(f'a mask of {len(raw)} bytes, expected {size}')
    bit = torch.from_numpy(np.flatnonzero(np.unpackbits(
        np.frombuffer(raw, dtype=np.uint8), count=total))).long()
    scene = torch.searchsorted(offset, bit, right=True) - 1
    local = bit - offset[scene]
    _, n_dst, n_src = sizes[scene].unbind(1)
    src, rest = local % n_src, local // n_src
    counts = torch.bincount(scene, minlength=len(sizes))
    return torch.stack([src, rest % n_dst]), rest // n_dst, _slices(counts)


def _sizes(pairs: Tensor, frames: int) -> Tensor:
    # The [B, 3] mask blocks (frames, N_dst, N_src) of the scenes.
    return torch.cat([torch.full_like(pairs[:, :1], frames), pairs], 1)


def _decode_edges(store: Tree, slices: Tree, record: Dict[str, Any],
                  pairs: Tensor, obs_len: int) -> None:
    # Fills in the derived edges of one edge type from its record (pairs:
    # [B, 2], N_dst and N_src of each scene).
    static = record['static']
    if record['mask'] is not None:
        index, time, where = _mask_edges(
            record['mask'], _sizes(pairs, 1 if static else obs_len))
    elif static:
        index, where = store['edge_index'], slices['edge_index']
    else:
        index, time, where = (store['frame_edge_index'],
                              store['frame_edge_time'],
                              slices['frame_edge_index'])
    if static:
        store['edge_index'], slices['edge_index'] = index, where
        index, time, where = _static_frames(index, where, obs_len)
    elif record['last']:
        store['edge_index'], slices['edge_index'] = _frame_edges(
            index, time, where, obs_len - 1)
    store['frame_edge_index'], store['frame_edge_time'] = index, time
    slices['frame_edge_index'] = slices['frame_edge_time'] = where


#: The edge attributes of a scene (see :mod:`metatra_pyg.data.scene`).
_EDGE_KEYS = ('edge_index', 'frame_edge_index', 'frame_edge_time')


def _derived(record: Dict[str, Any]) -> Tuple[str, ...]:
    # The edge attributes that a record derives (stored as None).
    static, masked = record['static'], record['mask'] is not None
    keys: Tuple[str, ...] = ()
    if (static and masked) or (not static and record['last']):
        keys += ('edge_index', )
    if static or masked:
        keys += ('frame_edge_index', 'frame_edge_time')
    return keys


def _encode_edges(store: Tree, slices: Tree, pairs: Tensor,
                  obs_len: int) -> Optional[Dict[str, Any]]:
    # The record of one edge type, its derived tensors and slices set to
    # None; None (and nothing changed) when its edges are kept as they are.
    if not all(isinstance(store.get(k), Tensor) and
               store[k].dtype == torch.long for k in _EDGE_KEYS):
        return None
    index, time = store['frame_edge_index'], store['frame_edge_time']
    if not (store['edge_index'].dim() == index.dim() == 2 and
            store['edge_index'].size(0) == index.size(0) == 2 and
            time.shape == index.shape[1:]):
        return None
    last_index, last_where = store['edge_index'], slices['edge_index']
    frames = (index, time, slices['frame_edge_index'])
    static = all(map(_same, _static_frames(last_index, last_where, obs_len),
                     frames))
    last = all(map(_same, _frame_edges(*frames, obs_len - 1),
                   (last_index, last_where)))
    if static:
        unit = (last_index, torch.zeros_like(last_index[0]), last_where)
    else:
        unit = frames
    mask = _mask_bits(*unit, _sizes(pairs, 1 if static else obs_len))
    if mask is not None and mask.numel() >= unit[0].numel():
        mask = None  # not smaller than the indices as int8
    record = {'static': static, 'last': last, 'mask': mask}
    derived = _derived(record)
    if not derived:
        return None
    stored = {k: None if k in derived else store[k] for k in _EDGE_KEYS}
    stored_slices = {k: None if k in derived else slices[k]
                     for k in _EDGE_KEYS}
    _decode_edges(stored, stored_slices, record, pairs, obs_len)
    if not all(_same(stored[k], store[k]) and
               _same(stored_slices[k], slices[k]) for k in _EDGE_KEYS):
        return None
    for k in derived:
        store[k] = slices[k] = None
    return record


# -- slices ----------------------------------------------------------------
def _pack(store: Tree) -> Tree:
    # The tensors of a store that equal an earlier key's as that key's name.
    out: Tree = {}
    for key, value in store.items():
        twin = next((k for k, v in out.items() if _same(v, value)), None) \
            if isinstance(value, Tensor) else None
        out[key] = value if twin is None else twin
    return out


def _unpack(store: Tree) -> Tree:
    return {key: store[value] if isinstance(value, str) else value
            for key, value in store.items()}


def _pack_slices(slices: Tree) -> Tree:
    # Graph-level slices are at the top, those of node and edge types in
    # dicts.
    return _pack({k: _pack(v) if isinstance(v, dict) else v
                  for k, v in slices.items()})


def _unpack_slices(slices: Tree) -> Tree:
    return _unpack({k: _unpack(v) if isinstance(v, dict) else v
                    for k, v in slices.items()})


# -- the encoded form ------------------------------------------------------
def _pairs(slices: Tree, edge_type: Tuple[str, str, str]) -> Tensor:
    # [B, 2]: N_dst and N_src of each scene.
    src, _, dst = edge_type
    return torch.stack([_counts(slices[dst]['x']), _counts(slices[src]['x'])],
                       1)


def encode_scenes(tree: Tree, slices: Optional[Tree],
                  tracks: Sequence[Tracks] = ()) -> Dict[str, Any]:
    r"""The compact form of collated scenes (see the module docstring).

    Args:
        tree (Dict): The collated scenes'
            :meth:`~torch_geometric.data.HeteroData.to_dict`; its derived
            tensors are replaced by :obj:`None` (in place).
        slices (Dict, optional): Their slices (:obj:`None` for a single
            scene, which is stored as it is).
        tracks (Sequence[Tracks]): The tables the scenes' windows were cut
            from; without them positions are stored as they are.

    Returns:
        Dict[str, Any]: :obj:`scenes` (the tree), :obj:`slices`,
        :obj:`positions` (or :obj:`None`), :obj:`edges` (a record per edge
        type) and :obj:`obs_len`; tensors and plain data only.
    """
    out: Dict[str, Any] = {'scenes': tree, 'slices': slices,
                           'positions': None, 'edges': {}, 'obs_len': None}
    if slices is None:
        return out
    slices = {k: dict(v) if isinstance(v, dict) else v
              for k, v in slices.items()}
    nodes = [v['x'] for v in tree.values() if isinstance(v, dict) and
             isinstance(v.get('x'), Tensor) and v['x'].dim() == 3]
    if nodes:
        obs_len = out['obs_len'] = nodes[0].size(1)
        for key, store in tree.items():
            if isinstance(key, tuple) and all(
                    isinstance(tree.get(nt, {}).get('x'), Tensor)
                    for nt in key[::2]):
                record = _encode_edges(store, slices[key],
                                       _pairs(slices, key), obs_len)
                if record is not None:
                    out['edges'][key] = record
    out['positions'] = _encode_positions(tree, slices, tracks)
    out['slices'] = _pack_slices(slices)
    return out


def decode_scenes(encoded: Dict[str, Any]) -> Tuple[Tree, Optional[Tree]]:
    r"""The collated scenes and slices of :func:`encode_scenes`, bit for bit
    (the tree is filled in place).

    Raises:
        Exception: Of some kind (:obj:`KeyError`, :obj:`ValueError`,
            :obj:`RuntimeError`, ...) when :obj:`encoded` is malformed.
    """
    tree, slices = encoded['scenes'], encoded['slices']
    if slices is None:
        return tree, None
    slices = _unpack_slices(slices)
    if encoded['positions'] is not None:
        _decode_positions(tree, slices, encoded['positions'])
    for key, record in encoded['edges'].items():
        _decode_edges(tree[key], slices[key], record, _pairs(slices, key),
                      encoded['obs_len'])
    return tree, slices
