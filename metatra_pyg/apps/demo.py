r"""The end-to-end demo on the built-in synthetic domains (works offline).

Holds one synthetic domain out as the unseen target, trains a small MetaTra
on the other domains (model selection on their validation windows), and
scores it on the target against constant velocity and CVM-S. Writes to the
report folder: ``report.json`` (all figures with their protocol),
``stats.png`` (density / speed / acceleration per domain) and
``prediction.png`` (one target scene with K predicted futures).
"""
import json
import os
import os.path as osp
import sys
import time
from typing import Dict, Optional

import torch

from metatra_pyg.atomic import atomic_write
from metatra_pyg.engine.checkpoint import TrainingProtocol, load_checkpoint
from metatra_pyg.datasets.synthetic import (DOMAINS, FRAMES_PER_SPLIT,
                                            SyntheticCrowds, generate_domain)
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.models.baselines import CVMS, ConstantVelocity
from metatra_pyg.models.metatra import MetaTra
from metatra_pyg.analysis.stats import (domain_statistics, format_table,
                                        plot_statistics)
from metatra_pyg.engine.train import TrainConfig, seed_everything, train
from metatra_pyg.analysis.viz import plot_scene

#: The files of the report folder (besides the training run, :obj:`run/`).
REPORT_FILES = ('report.json', 'stats.png', 'prediction.png')

#: The demo's small model. Its decoder, input frame, KL weight and
#: extrapolation are the ones ``benchmarks/demo_recipe.py`` picks by the
#: lowest best source-validation minADE20 (the target domain plays no part in
#: the choice): the mode decoder, which reads neither the latent size, the
#: variety term, the KL weight nor the extrapolation (the CVAE candidates of
#: the choice do).
DEMO_MODEL = dict(hidden_channels=32, latent_dim=8, num_layers=1,
                  variety_k=20, input_frame='heading', edge_features=True,
                  zeta=0.1, extrapolation='velocity', decoder='modes',
                  heading='last_moving')


def run_demo(out: str, target: str = 'erratic', epochs: int = 6,
             seed: int = 0, data_root: str = 'datasets/synthetic',
             progress: bool = True,
             model_options: Optional[Dict] = None) -> Dict:
    r"""Runs the demo and returns the report (also written as JSON).

    Args:
        out (str): Report folder.
        target (str): The held-out synthetic domain.
        epochs (int): Training epochs of the small model.
        seed (int): Seed of data, initialisation and sampling.
        data_root (str): Where the generated scenes are cached.
        progress (bool): Show progress bars.
        model_options (Dict, optional): :class:`MetaTra` options that replace
            those of :obj:`DEMO_MODEL`.
    """
    start = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    log = (lambda msg: print(msg, file=sys.stderr)) if progress else (
        lambda msg: None)

    tables = [(name, generate_domain(params, FRAMES_PER_SPLIT['train'],
                                     seed))
              for name, params in DOMAINS.items()]
    stats = domain_statistics(tables)
    log(format_table(stats))
    plot_statistics(stats, osp.join(out, 'stats.png'),
                    title='synthetic domains')

    train_set, val_set, test_set = SyntheticCrowds.leave_one_domain_out(
        target, data_root, seed=seed)
    log(f'source train {len(train_set)} / val {len(val_set)} windows '
        f'({", ".join(train_set.domains)}); target {target}: '
        f'{len(test_set)} windows')

    seed_everything(seed)
    model = MetaTra(*train_set.schema.metadata(), obs_len=train_set.obs_len,
                    pred_len=train_set.pred_len,
                    **{**DEMO_MODEL, **(model_options or {})})
    config = TrainConfig(epochs=epochs, batch_size=32, lr=2e-3, lr_step=3,
                         seed=seed,
                         threads=torch.get_num_threads(), progress=progress)
    history = train(model, train_set, val_set, config, osp.join(out, 'run'),
                    extra={'dataset': 'synthetic', 'fold': target,
                           'protocol': TrainingProtocol.of(
                               train_set).to_dict()})
    best = load_checkpoint(osp.join(out, 'run', 'best.pt'))
    model.load_state_dict(best['state_dict'])

    pred_len = test_set.pred_len
    results = {}
    for name, predictor, k in (('cv', ConstantVelocity(pred_len), 1),
                               ('cvm-s', CVMS(pred_len), 20),
                               ('metatra', model, 20)):
        results[name] = evaluate(predictor, test_set, k=k, seed=seed,
                                 progress=False)
        log(f'{name:<8} K={k:<3} minADE {results[name]["minADE"]:.3f}  '
            f'minFDE {results[name]["minFDE"]:.3f} m')

    scene = max((test_set[i] for i in range(min(len(test_set), 50))),
                key=lambda s: s['pedestrian'].x.size(0))
    samples = model.sample(scene, 20, torch.Generator().manual_seed(seed))
    plot_scene(scene, osp.join(out, 'prediction.png'), samples,
               title=f'MetaTra on unseen domain {target!r} (K=20)')

    report = {'target': target, 'source_domains': train_set.domains,
              'num_train_windows': len(train_set),
              'num_val_windows': len(val_set), 'statistics': stats,
              'model': model.config,
              'training': {'epochs': epochs, 'history': history,
                           'config': best['train_config']},
              'results': results,
              'seconds': time.perf_counter() - start}
    text = json.dumps(report, indent=1).encode()
    atomic_write(osp.join(out, 'report.json'), lambda f: f.write(text))
    log(f'wrote {out}/report.json, stats.png, prediction.png '
        f'({report["seconds"]:.0f} s)')
    return report
