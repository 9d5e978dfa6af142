r"""Speed of MetaTra's hot path on CPU.

Measures, with a MetaTra of the benchmarks' size
(:obj:`metatra_pyg.apps.experiment.DEFAULT_CONFIG['model']`, with each decoder
of ``--decoders``: ``cvae`` as it is, ``modes`` with the mode decoder and the
``last_moving`` heading) and **randomly initialised weights** (timing does
not depend on training):

* **full ETH-UCY test evaluation**:
  :func:`metatra_pyg.analysis.evaluation.evaluate` with K=20 on the
  target-test splits of the five leave-one-scene-out folds,
  at 1 and 2 threads, the decoders alternating within each repeat (data
  loading excluded: the processed datasets are read first);
* **profile split** of one such evaluation per decoder (1 thread): seconds in
  the edge features (:func:`~metatra_pyg.models.metatra.relative_features`),
  the Dual-TT encoder, the decoder (with the CVAE prior), and the rest
  (frames, batching, the metric), from timing hooks;
* **per-window latency**: :meth:`MetaTra.sample` with K=20 on single windows
  (batches of one);
* **training throughput**: agents per second (wall and process CPU) of
  :meth:`MetaTra.loss` plus backward on batches of 32 ETH-UCY test windows
  (the training batch size), collated once beforehand, for each decoder;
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
from collections import defaultdict
from typing import Callable, Dict, List

import numpy as np
import torch
from torch_geometric.loader import DataLoader
from tqdm import tqdm

from metatra_pyg.data import SceneBuilder, Tracks
from metatra_pyg.data.transforms import augmentation
from metatra_pyg.data.windowing import sliding_windows
from metatra_pyg.datasets.eth_ucy import ETHUCY, FOLDS
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.apps.experiment import DEFAULT_CONFIG
from metatra_pyg.models import metatra
from metatra_pyg.models.metatra import DECODERS, MetaTra
from metatra_pyg.engine.train import TrainConfig, epoch_loader

HERE = osp.dirname(osp.abspath(__file__))
SCENE_SIZES = (10, 30, 100, 300, 1000)
#: What ``--parts`` can measure, in the order measured.
PARTS = ('full_evaluation', 'profile_split', 'window_latency',
         'train_throughput', 'train_epoch', 'scene_scaling')
K = 20


def make_model(dataset: ETHUCY, decoder: str = 'cvae') -> MetaTra:
    r"""A randomly initialised MetaTra of the benchmarks' size with
    :obj:`decoder` (the mode decoder with the :obj:`"last_moving"`
    heading)."""
    torch.manual_seed(0)
    config = dict(DEFAULT_CONFIG['model'], decoder=decoder)
    if decoder == 'modes':
        config['heading'] = 'last_moving'
    return MetaTra(*dataset.schema.metadata(), obs_len=dataset.obs_len,
                   pred_len=dataset.pred_len, **config).eval()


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


def full_evaluation(models: Dict[str, MetaTra], tests: List[ETHUCY],
                    repeats: int) -> Dict:
    r"""Min and median seconds of the whole test evaluation per decoder
    and thread count; the decoders alternate within each repeat."""
    def run(model: MetaTra) -> Callable[[], None]:
        def evaluate_all() -> None:
            for dataset in tests:
                evaluate(model, dataset, k=K, progress=False)
        return evaluate_all

    out = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        times: Dict[str, List[Dict]] = defaultdict(list)
        for name, model in models.items():
            run(model)()  # warm-up
        for _ in range(repeats):
            for name, model in models.items():
                times[name].append(repeat(run(model), 1))
        for name, rows in times.items():
            wall = [r['wall_min_s'] for r in rows]
            cpu = [r['cpu_min_s'] for r in rows]
            out[f'{name}_threads_{threads}'] = {
                'wall_min_s': min(wall),
                'wall_median_s': statistics.median(wall),
                'cpu_min_s': min(cpu), 'cpu_median_s': statistics.median(cpu),
                'repeats': repeats}
    torch.set_num_threads(1)
    return out


def profile_split(model: MetaTra, tests: List[ETHUCY]) -> Dict:
    r"""Wall seconds of one whole test evaluation (1 thread) spent in the
    edge features, the encoder, the decoder and the rest."""
    spent: Dict[str, float] = defaultdict(float)
    starts: Dict[str, float] = {}

    def timing_hooks(name: str, module: torch.nn.Module) -> List:
        def start(*_) -> None:
            starts[name] = time.perf_counter()

        def stop(*_) -> None:
            spent[name] += time.perf_counter() - starts.pop(name)
        return [module.register_forward_pre_hook(start),
                module.register_forward_hook(stop)]

    def timed_features(*args, **kwargs):
        begin = time.perf_counter()
        out = features(*args, **kwargs)
        spent['edge_features'] += time.perf_counter() - begin
        return out

    def timed_sampling(*args, **kwargs):
        begin = time.perf_counter()
        out = sampling(*args, **kwargs)
        spent['decoder'] += time.perf_counter() - begin
        return out

    features = metatra.relative_features
    parts = [('encoder', model.encoder)]
    if hasattr(model, 'cvae'):
        parts.append(('cvae_prior', model.cvae))
    # The flow decoder samples through its sample method, not forward.
    sampling = getattr(model.decoder, 'sample', None)
    if sampling is None:
        parts.append(('decoder', model.decoder))
    else:
        model.decoder.sample = timed_sampling
    hooks = [h for name, module in parts for h in timing_hooks(name, module)]
    metatra.relative_features = timed_features
    torch.set_num_threads(1)
    try:
        begin = time.perf_counter()
        for dataset in tests:
            evaluate(model, dataset, k=K, progress=False)
        total = time.perf_counter() - begin
    finally:
        metatra.relative_features = features
        if sampling is not None:
            del model.decoder.sample
        for hook in hooks:
            hook.remove()
    split = {name: spent[name] for name in
             ('edge_features', 'encoder', 'decoder', 'cvae_prior')
             if name in spent}
    split['rest'] = total - sum(split.values())
    split['total'] = total
    return split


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
    :func:`~metatra_pyg.engine.train.epoch_loader` under the default training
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

    agents = dataset.num_agents()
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
            '| decoder, threads | wall min (s) | wall median (s) | '
            'CPU min (s) |',
            '| --- | --- | --- | --- |']
        for key, row in result['full_evaluation'].items():
            name, threads = key.split('_threads_')
            lines.append(f"| {name}, {threads} | {row['wall_min_s']:.2f} "
                         f"| {row['wall_median_s']:.2f} | "
                         f"{row['cpu_min_s']:.2f} |")
    if 'profile_split' in result:
        names = ('edge_features', 'encoder', 'decoder', 'cvae_prior',
                 'rest', 'total')
        lines += ['', '## Profile split of one evaluation (1 thread, wall '
                  's, timing hooks)', '',
                  '| decoder | ' + ' | '.join(names) + ' |',
                  '| --- |' + ' --- |' * len(names)]
        for name, split in result['profile_split'].items():
            lines.append(f'| {name} | ' + ' | '.join(
                f'{split[n]:.2f}' if n in split else '-' for n in names)
                + ' |')
    if 'window_latency' in result:
        lat = result['window_latency']
        lines += ['', '## Per-window latency (batch of 1, K=20, 1 thread)',
                  '', f"{lat['windows']} windows, median "
                  f"{lat['agents_median']} agents: min {lat['ms_min']:.1f} "
                  f"ms, median {lat['ms_median']:.1f} ms."]
    if 'train_throughput' in result:
        lines += ['', '## Training throughput (forward + backward, batch 32, '
                  '1 thread, batches collated beforehand)', '']
        for name, tr in result['train_throughput'].items():
            lines.append(
                f"- {name}: {tr['agents']} agents in {tr['batches']} "
                f"batches: {tr['agents_per_s_best']:.0f} agents/s best, "
                f"{tr['agents_per_s_median']:.0f} median "
                f"({tr['agents_per_cpu_s_median']:.0f} per CPU second).")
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
    parser.add_argument('--decoders', nargs='+', default=list(DECODERS),
                        choices=DECODERS, help='the decoders to time (the '
                        'first one for the latency, epoch and scaling '
                        'parts)')
    args = parser.parse_args()

    torch.set_num_threads(1)
    load_before = [round(v, 2) for v in os.getloadavg()]
    tests = [ETHUCY.leave_one_domain_out(fold, args.root)[2]
             for fold in tqdm(FOLDS, desc='datasets', leave=False)]
    models = {name: make_model(tests[0], name) for name in args.decoders}
    model = models[args.decoders[0]]
    result = {
        'machine': f'{platform.processor() or platform.machine()}, '
                   f'{os.cpu_count()} cores',
        'torch': torch.__version__, 'model': DEFAULT_CONFIG['model'],
        'decoders': args.decoders,
        'k': K, 'windows': sum(len(d) for d in tests),
        'agents': sum(d.num_agents() for d in tests),
        'load_before': load_before,
    }
    parts = {
        'full_evaluation': lambda: full_evaluation(models, tests,
                                                   args.repeats),
        'profile_split': lambda: {name: profile_split(m, tests)
                                  for name, m in models.items()},
        'window_latency': lambda: window_latency(model, tests,
                                                 args.latency_windows),
        'train_throughput': lambda: {name: train_throughput(
            m, tests, args.train_batches, args.repeats)
            for name, m in models.items()},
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
