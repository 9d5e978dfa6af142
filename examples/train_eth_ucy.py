r"""Tutorial: train MetaTra on ETH-UCY and score it on the held-out scene,
from Python.

The leave-one-scene-out protocol: train on four scenes, select on their
validation files, test on the fifth (here ``eth``). The datasets are found
under ``$METATRA_DATA/eth_ucy`` (else the cache folder; see
:meth:`~metatra_pyg.datasets.TrajectoryDataset.default_root`). The full
recipe trains 10 epochs (``metatra_pyg/configs/default.json``); ``--tiny``
trains a small model for one epoch on a slice of the windows, in seconds::

    python examples/train_eth_ucy.py --fold eth --out runs/tutorial
    python examples/train_eth_ucy.py --tiny
"""
import argparse

from metatra_pyg.datasets import ETHUCY
from metatra_pyg.analysis.evaluation import evaluate
from metatra_pyg.models import CVMS, MetaTra
from metatra_pyg.engine.train import TrainConfig, train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--fold', default='eth', choices=ETHUCY.FOLDS)
    p.add_argument('--out', default='runs/tutorial')
    p.add_argument('--tiny', action='store_true',
                   help='a small model, one epoch, a slice of the data')
    args = p.parse_args()

    train_set, val_set, test_set = ETHUCY.leave_one_domain_out(args.fold)
    hidden, epochs = 64, 10
    if args.tiny:
        train_set, val_set, test_set = (train_set[:64], val_set[:16],
                                        test_set[:16])
        hidden, epochs = 8, 1
    model = MetaTra(*train_set.schema.metadata(), hidden_channels=hidden,
                    num_layers=1, zeta=0.1, variety_k=20,
                    input_frame='heading', edge_features=True,
                    extrapolation='velocity')
    config = TrainConfig(epochs=epochs, batch_size=32, lr=1e-3,
                         progress=False)
    history = train(model, train_set, val_set, config, args.out)
    print(f'best source-validation minADE20: {history["best_val_minADE"]:.3f}')
    for name, predictor in [('MetaTra', model), ('CVM-S', CVMS(12))]:
        res = evaluate(predictor, test_set, k=20, progress=False)
        print(f'{name} on {args.fold}: minADE20 {res["minADE"]:.3f} / '
              f'minFDE20 {res["minFDE"]:.3f} {res["protocol"]["unit"]}')


if __name__ == '__main__':
    main()
