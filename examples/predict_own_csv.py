r"""Tutorial: predict the futures of your own tracks with a pretrained model.

A track file has one row per agent and annotated frame (``frame, agent, x,
y``; see "Your own data" in the README). This script writes such a CSV for a
few walkers, asks the pretrained ETH-UCY model ``eth_ucy/zara1`` for 20
futures of every agent seen in the last 8 frames, and writes them as
``window_start, agent, sample, step, frame, x, y`` rows::

    python examples/predict_own_csv.py --out pred_demo
"""
import argparse
import csv
import os
import os.path as osp

import numpy as np

from metatra_pyg.apps.predict import predict_tracks, write_prediction_csv


def write_tracks(path: str, agents: int = 4, frames: int = 10) -> None:
    r"""Walkers at about 1.2 m/s, annotated every 10 frames (0.4 s)."""
    rng = np.random.default_rng(0)
    with open(path, 'w', newline='') as f:
        out = csv.writer(f)
        out.writerow(['frame', 'agent', 'x', 'y'])
        for agent in range(agents):
            start = rng.uniform(0, 5, size=2)
            heading = rng.uniform(0, 2 * np.pi)
            step = 0.48 * np.array([np.cos(heading), np.sin(heading)])
            for t in range(frames):
                x, y = start + t * step
                out.writerow([10 * t, agent, f'{x:.3f}', f'{y:.3f}'])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', default='pred_demo')
    p.add_argument('--model', default='eth_ucy/zara1')
    args = p.parse_args()
    os.makedirs(args.out, exist_ok=True)
    tracks = osp.join(args.out, 'tracks.csv')
    write_tracks(tracks)
    result = predict_tracks(args.model, tracks, k=20)
    output = osp.join(args.out, 'pred.csv')
    write_prediction_csv(result, output, overwrite=True)
    table = result.table()
    print(f'{len(np.unique(table[:, 1]))} agents, '
          f'{len(table)} rows in {output}')


if __name__ == '__main__':
    main()
