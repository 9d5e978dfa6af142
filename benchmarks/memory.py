r"""Memory and time of ``metatra-pyg predict`` on very large scenes.

With a committed checkpoint (by default the ETH-UCY Dual-TT ERM model of
fold eth, seed 0) and synthetic tracks (pedestrians walking straight at
1.3 m/s in random directions, 2 m^2 per agent, one observed window of the
model's :obj:`obs_len` frames at its step), it measures:

* **peak extra memory of predict**: the command
  ``metatra-pyg predict --checkpoint CKPT --input tracks.csv --output
  pred.csv --k 20 --threads 1`` (:func:`metatra_pyg.cli.main`) on one window
  of 10,000 agents, in a fresh process: the peak resident set during the
  command (Linux :obj:`VmHWM`, reset through :obj:`/proc/self/clear_refs`)
  minus the resident set before it, after importing torch, PyG and the
  package (the target is under 2 GB);
* **time to build and predict a 1,000-agent scene**: reading the CSV,
  building the scene graph and sampling K=20 futures
  (:func:`metatra_pyg.apps.predict.predict_tracks`), 1 thread, min and median
  of repeats, with the scene building and the sampling also timed apart
  (the target is under 1 s); wall-clock and process CPU seconds, since the
  machine may be shared (the load average is recorded before and after).

Writes ``benchmarks/results/memory.json``.

    python -m benchmarks.memory [--agents 10000] [--scene-agents 1000]
"""
import argparse
import json
import multiprocessing as mp
import os
import os.path as osp
import platform
import sys
import tempfile
import time
from typing import Dict

import numpy as np

from benchmarks.speed import resident_kb, repeat

HERE = osp.dirname(osp.abspath(__file__))
CHECKPOINT = osp.join(HERE, 'checkpoints', 'eth_ucy_dualtt_erm_second',
                      'eth_s0.pt')
K = 20


def write_tracks(path: str, num_agents: int, num_frames: int,
                 dt: float) -> None:
    r"""A tracks CSV (:obj:`frame,agent,x,y`, frames 1 apart, one frame
    every :obj:`dt` seconds) of :obj:`num_agents` pedestrians at 2 m^2 per
    agent walking straight at 1.3 m/s."""
    rng = np.random.default_rng(num_agents)
    side = np.sqrt(2.0 * num_agents)
    start = rng.uniform(0, side, (num_agents, 1, 2))
    angle = rng.uniform(0, 2 * np.pi, (num_agents, 1))
    vel = 1.3 * dt * np.stack([np.cos(angle), np.sin(angle)], -1)
    pos = start + vel * np.arange(num_frames)[None, :, None]
    frame = np.tile(np.arange(num_frames), (num_agents, 1))
    agent = np.repeat(np.arange(num_agents)[:, None], num_frames, axis=1)
    rows = np.column_stack([frame.ravel(), agent.ravel(),
                            pos.reshape(-1, 2)])
    np.savetxt(path, rows, delimiter=',', fmt=['%d', '%d', '%.4f', '%.4f'],
               header='frame,agent,x,y', comments='')


def _predict_memory_worker(checkpoint: str, tracks: str, output: str,
                           queue) -> None:
    import torch  # noqa: F401  (imported before the baseline)

    from metatra_pyg import cli  # noqa: F401
    from metatra_pyg.apps import predict  # noqa: F401
    before = resident_kb('VmRSS')
    with open('/proc/self/clear_refs', 'w') as f:
        f.write('5')  # resets VmHWM to the current resident set
    start, start_cpu = time.perf_counter(), time.process_time()
    cli.main(['predict', '--checkpoint', checkpoint, '--input', tracks,
              '--output', output, '--k', str(K), '--threads', '1',
              '--source-dt', '0.4'])
    seconds = time.perf_counter() - start
    cpu_seconds = time.process_time() - start_cpu
    peak = resident_kb('VmHWM')
    queue.put({'rss_before_mb': before / 1024,
               'peak_extra_rss_mb': (peak - before) / 1024,
               'seconds': seconds, 'cpu_seconds': cpu_seconds})


def predict_memory(checkpoint: str, num_agents: int, folder: str) -> Dict:
    r"""Peak extra resident memory of the predict command on one window of
    :obj:`num_agents` agents, in a fresh process."""
    from metatra_pyg.engine.checkpoint import checkpoint_protocol, load_model
    obs_len = load_model(checkpoint).config['obs_len']
    dt = checkpoint_protocol(checkpoint).dt
    tracks = osp.join(folder, f'tracks_{num_agents}.csv')
    write_tracks(tracks, num_agents, obs_len, dt)
    output = osp.join(folder, f'pred_{num_agents}.csv')
    ctx = mp.get_context('spawn')
    queue = ctx.Queue()
    proc = ctx.Process(target=_predict_memory_worker,
                       args=(checkpoint, tracks, output, queue))
    proc.start()
    out = queue.get()
    proc.join()
    with open(output) as f:
        rows = sum(1 for _ in f) - 1
    return {'agents': num_agents, 'frames': obs_len, 'k': K,
            'output_rows': rows, **out}


def scene_time(checkpoint: str, num_agents: int, folder: str,
               repeats: int) -> Dict:
    r"""Seconds to read, build and predict one window of
    :obj:`num_agents` agents (1 thread), and of the building and the
    sampling alone."""
    import torch
    from torch_geometric.data import Batch

    from metatra_pyg.engine.checkpoint import checkpoint_protocol, load_model
    from metatra_pyg.data import SceneBuilder
    from metatra_pyg.apps.predict import predict_tracks, read_tracks
    from metatra_pyg.apps.track_windows import (observed_scene,
                                                observed_windows)
    torch.set_num_threads(1)
    model = load_model(checkpoint)
    protocol = checkpoint_protocol(checkpoint)
    obs_len, pred_len = model.config['obs_len'], model.config['pred_len']
    tracks_path = osp.join(folder, f'tracks_{num_agents}.csv')
    write_tracks(tracks_path, num_agents, obs_len, protocol.dt)

    def end_to_end():
        predict_tracks(model, tracks_path, k=K, protocol=protocol,
                       source_dt=protocol.dt)

    tables = read_tracks(tracks_path, protocol, source_dt=protocol.dt)
    (window, ), _ = observed_windows(tables[-1], obs_len)
    builder = SceneBuilder(protocol.schema, obs_len, pred_len)
    batch = Batch.from_data_list([observed_scene(window, builder, 'x')])
    generator = torch.Generator().manual_seed(0)
    end_to_end()  # warm-up
    with torch.inference_mode():
        sample = repeat(lambda: model.predict(batch, K, generator), repeats)
    edges = {et[1]: int(batch[et].frame_edge_index.size(1))
             for et in batch.edge_types}
    return {'agents': num_agents, 'k': K, 'threads': 1,
            'frame_edges': edges,
            'read_build_predict': repeat(end_to_end, repeats),
            'build_scene': repeat(
                lambda: observed_scene(window, builder, 'x'), repeats),
            'sample': sample}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--checkpoint', default=CHECKPOINT)
    parser.add_argument('--agents', type=int, default=10000,
                        help='agents of the window of the memory figure')
    parser.add_argument('--scene-agents', type=int, default=1000,
                        help='agents of the timed scene')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--out', default=osp.join(HERE, 'results',
                                                  'memory.json'))
    args = parser.parse_args()
    import torch
    result = {'machine': f'{platform.processor() or platform.machine()}, '
                         f'{os.cpu_count()} cores',
              'torch': torch.__version__,
              'checkpoint': osp.relpath(args.checkpoint, osp.dirname(HERE)),
              'load_before': [round(v, 2) for v in os.getloadavg()]}
    with tempfile.TemporaryDirectory() as folder:
        result['predict_memory'] = predict_memory(args.checkpoint,
                                                  args.agents, folder)
        result['scene_time'] = scene_time(args.checkpoint,
                                          args.scene_agents, folder,
                                          args.repeats)
    result['load_after'] = [round(v, 2) for v in os.getloadavg()]
    os.makedirs(osp.dirname(args.out), exist_ok=True)
    with open(args.out, 'w') as f:
        json.dump(result, f, indent=2)
        f.write('\n')
    json.dump(result, sys.stdout, indent=2)
    print()


if __name__ == '__main__':
    main()
