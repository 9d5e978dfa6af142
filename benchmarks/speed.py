r"""Speed of MetaTra's hot path on CPU.

Measures, with a MetaTra of the benchmarks' size
(:obj:`metatra_pyg.experiment.DEFAULT_CONFIG['model']`) and **randomly
initialised weights** (timing does not depend on training):

* **full ETH-UCY test evaluation**: :func:`metatra_pyg.evaluation.evaluate`
  with K=20 on the target-test splits of the five leave-one-scene-out folds,
  at 1 and 2 threads (data loading excluded: the processed datasets are read
  first);
* **per-window latency**: :meth:`MetaTra.sample` with K=20 on single windows
  (batches of one);
* **training throughput**: agents per second (wall and process CPU) of
  :meth:`MetaTra.loss` plus backward on batches of 32 ETH-UCY test windows
  (the training batch size), collated once beforehand;
* **a training epoch**: one pass over the zara1 test windows as a run
  trains on them (shuffled batches of 32, the default augmentation,
  loading and collating included, Adam), in process CPU seconds, with the
  share of the loading alone;
* **scene-size scaling**: :meth:`MetaTra.sample` with K=20 on one synthetic
  scene of 10 to 1,000 pedestrians (constant density, 2 m^2 per agent), time
  and peak memory. Memory is the peak resident set during one call minus the
  resident set before it (Linux :obj:`VmHWM`, reset through
  :obj:`/proc/self/clear_refs`), in a fresh process per size; it includes the
  allocator's slack.

The machine may be shared: every figure is repeated and reported as min and
median of wall-clock seconds, with the process CPU seconds and the load
average (:func:`os.getloadavg`) before and after. Writes
``benchmarks/results/speed.json`` and ``benchmarks/results/speed.md``.

    python benchmarks/speed.py --repeats 3
    python -m benchmarks.speed --parts train_epoch --out /tmp/epoch
"""
import argparse
import copy
import json
import multiprocessing as mp
import os
import os.path as osp
import platform
import statistics
import time
from typing import Callable, Dict, List

import numpy as np
import torch
from torch_geometric.loader import DataLoader
from tqdm import tqdm

from metatra_pyg.data import SceneBuilder, Tracks
from metatra_pyg.data.transforms import augmentation
from metatra_pyg.data.windowing import sliding_windows
from metatra_pyg.datasets.eth_ucy import ETHUCY, FOLDS
from metatra_pyg.evaluation import evaluate
from metatra_pyg.experiment import DEFAULT_CONFIG
from metatra_pyg.models.metatra import MetaTra
from metatra_pyg.train import TrainConfig, epoch_loader

HERE = osp.dirname(osp.abspath(__file__))
SCENE_SIZES = (10, 30, 100, 300, 1000)
#: What ``--parts`` can measure, in the order measured.
PARTS = ('full_evaluation', 'window_latency', 'train_throughput',
         'train_epoch', 'scene_scaling')
K = 20


def make_model(dataset: ETHUCY) -> MetaTra:
    r"""A randomly initialised MetaTra of the benchmarks' size."""
    torch.manual_seed(0)
    return MetaTra(*dataset.schema.metadata(), obs_len=dataset.obs_len,
                   pred_len=dataset.pred_len,
                   **DEFAULT_CONFIG['model']).eval()


def repeat(fn: Callable[[], None], repeats: int) -> Dict:
    r"""Min and median wall and CPU seconds of :obj:`repeats` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return {'wall_min_s': min(wall), 'wall_median_s': statistics.median(wall),
            'cpu_min_s': min(cpu), 'cpu_median_s': statistics.median(cpu),
            'repeats': repeats}


def full_evaluation(model: MetaTra, tests: List[ETHUCY],
                    repeats: int) -> Dict:
    def run() -> None:
        for dataset in tests:
            evaluate(model, dataset, k=K, progress=False)

    out = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        run()  # warm-up
        out[f'threads_{threads}'] = repeat(run, repeats)
    torch.set_num_threads(1)
    return out


def window_latency(model: MetaTra, tests: List[ETHUCY],
                   num_windows: int) -> Dict:
    scenes = [d[i] for d in tests for i in range(0, len(d),
                                                 max(1, len(d) // 20))]
    scenes = scenes[:num_windows]
    batches = list(DataLoader(scenes, batch_size=1))
    seconds = []
    with torch.inference_mode():
        model.sample(batches[0], K)
        for batch in batches:
            start = time.perf_counter()
            model.sample(batch, K)
            seconds.append(time.perf_counter() - start)
    agents = [int(b['pedestrian'].num_nodes) for b in batches]
    return {'windows': len(batches),
            'agents_median': statistics.median(agents),
            'ms_min': 1e3 * min(seconds),
            'ms_median': 1e3 * statistics.median(seconds)}


def train_throughput(model: MetaTra, tests: List[ETHUCY],
                     num_batches: int, repeats: int) -> Dict:
    scenes = [d[i] for d in tests for i in range(len(d))]
    batches = list(DataLoader(scenes, batch_size=32, shuffle=True,
                              generator=torch.Generator().manual_seed(0))
                   )[:num_batches]
    agents = sum(int(b['pedestrian'].num_nodes) for b in batches)
    model.train()

    def run() -> None:
        for batch in batches:
            model.zero_grad()
            model.loss(batch).backward()

    run()
    out = repeat(run, repeats)
    model.eval()
    out.update(batches=len(batches), agents=agents,
               agents_per_s_best=agents / out['wall_min_s'],
               agents_per_s_median=agents / out['wall_median_s'],
               agents_per_cpu_s_median=agents / out['cpu_median_s'])
    return out


def synthetic_scene(num_agents: int, obs_len: int = 8, pred_len: int = 12):
    r"""One window of :obj:`num_agents` pedestrians walking straight at
    1.3 m/s in random directions, spread at 2 m^2 per agent."""
    rng = np.random.default_rng(num_agents)
    steps = obs_len + pred_len
    side = np.sqrt(2.0 * num_agents)
    start = rng.uniform(0, side, (num_agents, 1, 2))
    angle = rng.uniform(0, 2 * np.pi, (num_agents, 1))
    vel = 1.3 * 0.4 * np.stack([np.cos(angle), np.sin(angle)], -1)
    pos = start + vel * np.arange(steps)[None, :, None]
    frame = np.tile(np.arange(steps) * 10.0, num_agents)
    agent = np.repeat(np.arange(num_agents), steps)
    tracks = Tracks(frame, agent, pos.reshape(-1, 2), 0.4, 'm', 'synthetic')
    return next(iter(sliding_windows(tracks, steps)))


def resident_kb(field: str) -> int:
    r"""A field of /proc/self/status in kB (e.g. VmRSS, VmHWM)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(field + ':'):
                return int(line.split()[1])
    raise RuntimeError(f'no {field} in /proc/self/status')


def _scene_worker(num_agents: int, schema, repeats: int, queue) -> None:
    torch.set_num_threads(1)
    builder = SceneBuilder(schema, 8, 12)
    scene = builder(synthetic_scene(num_agents), 'synthetic')
    batch = next(iter(DataLoader([scene], batch_size=1)))
    torch.manual_seed(0)
    model = MetaTra(*schema.metadata(), obs_len=8, pred_len=12,
                    **DEFAULT_CONFIG['model']).eval()
    with torch.inference_mode():
        before = resident_kb('VmRSS')
        with open('/proc/self/clear_refs', 'w') as f:
            f.write('5')  # resets VmHWM to the current resident set
        model.sample(batch, K)
        peak = resident_kb('VmHWM')
        timing = repeat(lambda: model.sample(batch, K), repeats)
    edges = {et[1]: int(scene[et].frame_edge_index.size(1))
             for et in scene.edge_types}
    queue.put({'agents': num_agents, 'frame_edges': edges,
               'peak_rss_growth_mb': (peak - before) / 1024, **timing})


def scene_scaling(schema, repeats: int) -> List[Dict]:
    ctx = mp.get_context('spawn')
    out = []
    for n in tqdm(SCENE_SIZES, desc='scene sizes', leave=False):
        queue = ctx.Queue()
        proc = ctx.Process(target=_scene_worker,
                           args=(n, schema, repeats, queue))
        proc.start()
        out.append(queue.get())
        proc.join()
    return out


def train_epoch(dataset: ETHUCY, repeats: int) -> Dict:
    r"""One training epoch as a run pays it: the batches of
    :func:`~metatra_pyg.train.epoch_loader` under the default training
    config (shuffled, 32 scenes), with the default augmentation
    (:func:`~metatra_pyg.data.transforms.augmentation`), loading and
    collating included, forward, backward and an Adam step; and the
    loading alone (the same epoch without the model). The scenes are read
    once first, as a run's later epochs find them."""
    torch.manual_seed(0)
    model = make_model(dataset).train()
    optimizer = torch.optim.Adam(model.parameters())
    dataset = copy.copy(dataset)
    dataset.transform = augmentation(DEFAULT_CONFIG['augment'])
    for i in range(len(dataset)):
        dataset[i]

    config = TrainConfig(**DEFAULT_CONFIG['train'])

    def epoch() -> None:
        for batch in epoch_loader(dataset, config, 0):
            optimizer.zero_grad()
            model.loss(batch).backward()
            optimizer.step()

    def loading() -> None:
        for _ in epoch_loader(dataset, config, 0):
            pass

    agents = int(dataset._data['pedestrian'].num_nodes)
    out = {'windows': len(dataset), 'agents': agents,
           'epoch': repeat(epoch, repeats), 'loading': repeat(loading,
                                                              repeats)}
    out['agents_per_cpu_s_median'] = agents / out['epoch']['cpu_median_s']
    out['loading_share'] = (out['loading']['cpu_median_s'] /
                            out['epoch']['cpu_median_s'])
    return out


def markdown(result: Dict) -> str:
    lines = [
        '# MetaTra speed (CPU)', '',
        f"{result['machine']}; torch {result['torch']}; random weights; "
        f"model {result['model']}.",
        f"Load average before/after: {result['load_before']} / "
        f"{result['load_after']} (shared machine)."]
    if 'full_evaluation' in result:
        lines += [
            '', f"## Full ETH-UCY test evaluation (K={K}, "
            f"{result['windows']} windows, {result['agents']} agents)", '',
            '| threads | wall min (s) | wall median (s) | CPU min (s) |',
            '| --- | --- | --- | --- |']
        for key, row in result['full_evaluation'].items():
            lines.append(f"| {key.split('_')[1]} | {row['wall_min_s']:.2f} "
                         f"| {row['wall_median_s']:.2f} | "
                         f"{row['cpu_min_s']:.2f} |")
    if 'window_latency' in result:
        lat = result['window_latency']
        lines += ['', '## Per-window latency (batch of 1, K=20, 1 thread)',
                  '', f"{lat['windows']} windows, median "
                  f"{lat['agents_median']} agents: min {lat['ms_min']:.1f} "
                  f"ms, median {lat['ms_median']:.1f} ms."]
    if 'train_throughput' in result:
        tr = result['train_throughput']
        lines += ['', '## Training throughput (forward + backward, batch 32, '
                  '1 thread, batches collated beforehand)', '',
                  f"{tr['agents']} agents in {tr['batches']} batches: "
                  f"{tr['agents_per_s_best']:.0f} agents/s best, "
                  f"{tr['agents_per_s_median']:.0f} median "
                  f"({tr['agents_per_cpu_s_median']:.0f} per CPU second)."]
    if 'train_epoch' in result:
        ep = result['train_epoch']
        lines += ['', '## A training epoch (zara1 test windows, augmentation, '
                  'loading, forward, backward, Adam; 1 thread)', '',
                  f"{ep['windows']} windows, {ep['agents']} agents: epoch "
                  f"{ep['epoch']['cpu_median_s']:.2f} CPU-s median "
                  f"({ep['agents_per_cpu_s_median']:.0f} agents per CPU "
                  f"second), of which loading "
                  f"{ep['loading']['cpu_median_s']:.2f} CPU-s "
                  f"({100 * ep['loading_share']:.0f} %)."]
    if 'scene_scaling' in result:
        lines += ['', '## One synthetic scene (K=20, 1 thread)', '',
                  '| agents | frame edges (neighbor, group) | wall min (ms) | '
                  'wall median (ms) | peak RSS growth (MB) |',
                  '| --- | --- | --- | --- | --- |']
        for row in result['scene_scaling']:
            e = row['frame_edges']
            lines.append(f"| {row['agents']} | {e.get('neighbor')}, "
                         f"{e.get('group')} | {1e3 * row['wall_min_s']:.1f} "
                         f"| {1e3 * row['wall_median_s']:.1f} | "
                         f"{row['peak_rss_growth_mb']:.1f} |")
    return '\n'.join(lines) + '\n'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--root', default=osp.join(
        os.environ.get('METATRA_DATA', 'datasets'), 'eth_ucy'))
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--latency-windows', type=int, default=100)
    parser.add_argument('--train-batches', type=int, default=20)
    parser.add_argument('--out', default=osp.join(HERE, 'results', 'speed'))
    parser.add_argument('--parts', nargs='+', default=list(PARTS),
                        choices=PARTS, help='what to measure')
    args = parser.parse_args()

    torch.set_num_threads(1)
    load_before = [round(v, 2) for v in os.getloadavg()]
    tests = [ETHUCY.leave_one_domain_out(fold, args.root)[2]
             for fold in tqdm(FOLDS, desc='datasets', leave=False)]
    model = make_model(tests[0])
    result = {
        'machine': f'{platform.processor() or platform.machine()}, '
                   f'{os.cpu_count()} cores',
        'torch': torch.__version__, 'model': DEFAULT_CONFIG['model'],
        'k': K, 'windows': sum(len(d) for d in tests),
        'agents': sum(int(d._data['pedestrian'].num_nodes) for d in tests),
        'load_before': load_before,
    }
    parts = {
        'full_evaluation': lambda: full_evaluation(model, tests,
                                                   args.repeats),
        'window_latency': lambda: window_latency(model, tests,
                                                 args.latency_windows),
        'train_throughput': lambda: train_throughput(
            model, tests, args.train_batches, args.repeats),
        'train_epoch': lambda: train_epoch(tests[FOLDS.index('zara1')],
                                           args.repeats),
        'scene_scaling': lambda: scene_scaling(tests[0].schema,
                                               args.repeats)}
    for part in PARTS:
        if part in args.parts:
            result[part] = parts[part]()
    result['load_after'] = [round(v, 2) for v in os.getloadavg()]
    os.makedirs(osp.dirname(args.out), exist_ok=True)
    with open(args.out + '.json', 'w') as f:
        json.dump(result, f, indent=2)
    with open(args.out + '.md', 'w') as f:
        f.write(markdown(result))
    print(markdown(result))


if __name__ == '__main__':
    main()
