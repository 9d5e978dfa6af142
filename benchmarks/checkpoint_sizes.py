r"""The size table of the committed checkpoints (``benchmarks/README.md``).

For every folder ``benchmarks/checkpoints/<name>/`` that git tracks (a
study's checkpoints kept out of git and fetched ones are left out; outside
a git checkout every folder present counts): the number of
checkpoints, their weight format (read from each file: ``weights_dtype``,
float32 when absent, and ``inference_only``), their size in KiB and the size
per checkpoint, and the size of the benchmark's results
(``results/<name>.json``, ``.md`` and the ``results/<name>_runs/`` folder).
Sizes are of the files' content (``du -sk --apparent-size``), so they do not
depend on the file system.
Prints the markdown table, with a total row::

    python -m benchmarks.checkpoint_sizes
"""
import argparse
import glob
import os
import os.path as osp
import subprocess
from typing import Dict, List

import torch

HERE = osp.dirname(osp.abspath(__file__))


def content_kib(paths: List[str]) -> int:
    r"""KiB of content (apparent size) of the files :obj:`paths` and of
    the files in the folders among them; missing paths count 0."""
    size = sum(os.stat(p).st_size for p in paths if osp.isfile(p))
    size += sum(os.stat(osp.join(path, f)).st_size for p in paths
                for path, _, files in os.walk(p) for f in files)
    return round(size / 1024)


def committed_folders(checkpoints: str) -> List[str]:
    r"""The checkpoint folders under :obj:`checkpoints` that hold files git
    tracks (every folder present when it is not a git checkout)."""
    try:
        out = subprocess.run(['git', 'ls-files', '-z', '--', '.'],
                             cwd=checkpoints, capture_output=True,
                             check=True).stdout.decode()
    except (OSError, subprocess.CalledProcessError):
        return sorted(f for f in glob.glob(osp.join(checkpoints, '*'))
                      if osp.isdir(f))
    names = {p.split('/')[0] for p in out.split('\0') if '/' in p}
    return sorted(osp.join(checkpoints, name) for name in names)


def weight_format(path: str) -> str:
    r"""The format of one checkpoint, e.g. :obj:`"int8, inference-only"`."""
    ckpt = torch.load(path, map_location='cpu', weights_only=True)
    fmt = ckpt.get('weights_dtype') or 'float32'
    return fmt + (', inference-only' if ckpt.get('inference_only') else '')


def benchmark_row(folder: str) -> Dict:
    name = osp.basename(folder)
    files = sorted(glob.glob(osp.join(folder, '*.pt')))
    results = osp.join(HERE, 'results', name)
    kib = content_kib(files)
    return {'name': name, 'count': len(files),
            'formats': ' / '.join(sorted({weight_format(f) for f in files})),
            'kib': kib, 'per_checkpoint': kib // max(len(files), 1),
            'results_kib': content_kib([results + '.json', results + '.md',
                                        results + '_runs'])}


def markdown(rows: List[Dict]) -> str:
    lines = ['| benchmark (`checkpoints/<name>/`) | checkpoints | weights | '
             'size (KiB) | per checkpoint (KiB) | results JSON + md + runs '
             '(KiB) |', '| --- | --- | --- | --- | --- | --- |']
    lines += [f'| {r["name"]} | {r["count"]} | {r["formats"]} | '
              f'{r["kib"]:,} | {r["per_checkpoint"]:,} | '
              f'{r["results_kib"]:,} |' for r in rows]
    lines.append(f'| **all** | **{sum(r["count"] for r in rows)}** | | '
                 f'**{sum(r["kib"] for r in rows):,}** | | |')
    return '\n'.join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--checkpoints', default=osp.join(HERE, 'checkpoints'),
                   help='the folder of the benchmarks\' checkpoint folders')
    args = p.parse_args()
    print(markdown([benchmark_row(f)
                    for f in committed_folders(args.checkpoints)]))


if __name__ == '__main__':
    main()
