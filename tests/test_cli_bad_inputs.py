r"""A corpus of bad inputs through ``metatra-pyg`` (issue 12): each ends in
one line on stderr, ``error: ...``, naming the file (and line), flag or key;
exit code 2 for a bad command line, 1 for bad data; no traceback; and no
file changes. Most cases run in-process (:func:`metatra_pyg.cli.main`), a
few through a real ``python -m metatra_pyg.cli``."""
import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
import urllib.error

import pytest
import torch

from metatra_pyg import cli
from metatra_pyg.cli import commands
from metatra_pyg.engine.checkpoint import model_entry, save_checkpoint
from metatra_pyg.data import TrackFormatError
from metatra_pyg.datasets.synthetic import SCHEMA
from metatra_pyg.models import MetaTra
from metatra_pyg.apps.predict import TrainingProtocol

USAGE, DATA = 2, 1
SMALL = {'train': 30, 'val': 30, 'test': 30}


class Payload:
    r"""Unpickling it runs code: it creates :obj:`marker`."""
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, 'w'))


class ShellPayload(Payload):
    r"""Unpickling it runs a shell command (a global of :mod:`os`, which
    torch words otherwise than :obj:`open`)."""
    def __reduce__(self):
        return (os.system, (f'touch {self.marker}', ))


def tiny_checkpoint(path, nan=False):
    torch.manual_seed(0)
    model = MetaTra(*SCHEMA.metadata(), obs_len=8, pred_len=12,
                    hidden_channels=8, latent_dim=4, heads=1, num_layers=1)
    state = model.state_dict()
    if nan:
        state = {k: torch.full_like(v, float('nan'))
                 if v.is_floating_point() else v for k, v in state.items()}
    save_checkpoint({'model': model_entry(model), 'state_dict': state,
                     'extra': {'dataset': 'synthetic',
                               'options': {'frames_per_split': SMALL},
                               'protocol': TrainingProtocol(
                                   SCHEMA, 0.4, 'm').to_dict()}}, str(path))


@pytest.fixture(scope='module')
def base(tmp_path_factory):
    r"""A folder of inputs (:obj:`in/`), good and bad, and an empty one for
    outputs (:obj:`out/`)."""
    base = tmp_path_factory.mktemp('bad_inputs')
    d = base / 'in'
    d.mkdir()
    (base / 'out').mkdir()
    tiny_checkpoint(d / 'best.pt')
    tiny_checkpoint(d / 'nan_weights.pt', nan=True)
    rows = [f'{5 * i},{a},{0.4 * i + a},{-0.2 * i}'
            for i in range(11) for a in (1, 2)]
    good = 'frame,agent,x,y\n' + '\n'.join(rows) + '\n'
    head = 'frame,agent,x,y\n' + '\n'.join(rows[:5]) + '\n'
    texts = {
        'tracks.csv': good,
        'existing.csv': 'keep me\n',
        'empty.csv': '',
        'header_only.csv': 'frame,agent,x,y\n',
        'bad_header.csv': 'frame,agent,x\n0,1,0.0\n',
        'bad_line.csv': head + 'foo,1,2\n',
        'nan.csv': head + '25,1,nan,0\n',
        'inf.csv': head + '25,1,0,-inf\n',
        'duplicate.csv': good + rows[0] + '\n',
        'ckpt.json': '{"model": "MetaTra"}\n',
        'bad.json': '{"train": {"epochs": 1,}}\n',
        'list.json': '[1, 2]\n',
        'section.json': '{"trian": {"epochs": 1}}\n',
        'key.json': '{"train": {"epochz": 1}}\n',
        'type.json': '{"train": {"epochs": "ten"}}\n',
        'model_key.json': '{"model": {"hidden": 8}}\n',
        'backbone.json': '{"backbone": "Transformer"}\n',
        'augment.json': '{"augment": {"mirror": true}}\n',
        'extends_gone.json': '{"extends": "nope.json"}\n',
        'extends_bad.json': '{"extends": "key.json"}\n',
        'extends_self.json': '{"extends": "extends_self.json"}\n',
        'manifest_bad.json': '{"models": [\n',
        'manifest_key.json': json.dumps({'models': [{
            'name': 'mine/tiny', 'dataset': 'synthetic', 'fold': 'plaza',
            'protocol': 'loo', 'file': 'best.pt'}]}),
        'manifest_sha.json': json.dumps({'models': [{
            'name': 'mine/tiny', 'dataset': 'synthetic', 'fold': 'plaza',
            'protocol': 'loo', 'url': f'file://{d}/best.pt',
            'sha256': '0' * 64}]}),
        'underscore.csv': head + '25,1,1_6,0\n',
        'huge_id.csv': head + '25,1e20,0.5,0\n',
        'far.csv': head + '25,1,1e30,0\n',
        'lr_nan.json': '{"train": {"lr": NaN}}\n',
        'lr_negative.json': '{"mgtp": {"inner_lr": -0.1}}\n',
        'dropout_2.json': '{"model": {"dropout": 2}}\n',
        'hidden_0.json': '{"model": {"hidden_channels": 0}}\n',
        'hidden_huge.json': '{"model": {"hidden_channels": 1000000}}\n',
        'epochs_0.json': '{"train": {"epochs": 0}}\n',
        'one_apart.csv': 'frame,agent,x,y\n' + ''.join(
            f'{i},1,{0.4 * i},0\n' for i in range(10)),
        'walkers.csv': 'frame,agent,x,y,class\n' + ''.join(
            f'{r},walker\n' for r in rows),
    }
    for name, text in texts.items():
        (d / name).write_text(text)
    (d / 'latin1.csv').write_bytes(b'frame,agent,x,y\n0,1,\xe9,0\n')
    raw = (d / 'best.pt').read_bytes()
    (d / 'truncated.pt').write_bytes(raw[:len(raw) // 2])
    (d / 'random.pt').write_bytes(bytes(range(256)) * 8)
    (d / 'empty.pt').write_bytes(b'')
    huge = torch.load(str(d / 'best.pt'), weights_only=True)
    huge['model']['config']['hidden_channels'] = 10**6
    torch.save(huge, str(d / 'huge.pt'))
    torch.save(torch.zeros(3), str(d / 'tensor.pt'))
    torch.save({'weights': torch.zeros(3)}, str(d / 'no_model.pt'))
    torch.save({'model': Payload(base / 'marker')}, str(d / 'code.pt'))
    torch.save({'model': ShellPayload(base / 'marker')}, str(d / 'shell.pt'))
    (d / 'pngs').mkdir()  # a plot and a demo report of before
    (d / 'pngs' / 'plaza_00000.png').write_bytes(b'not yours to replace')
    (d / 'pngs' / 'report.json').write_text('{}\n')
    (d / 'pngs' / 'tracks_00000.png').write_bytes(b'yours too')
    (d / 'folder').mkdir()
    mine = d / 'mine'  # your own track files, two domains
    mine.mkdir()
    for name, speed in (('plaza', 0.3), ('station', 0.5)):
        rows = [f'{10 * f}\t{a}\t{speed * f:.3f}\t{a:.1f}'
                for a in range(3) for f in range(40)]
        (mine / f'{name}.txt').write_text('\n'.join(rows) + '\n')
    twins = d / 'twins'  # two files, one stem
    twins.mkdir()
    for name in ('plaza.txt', 'plaza.csv'):
        (twins / name).write_text((mine / 'plaza.txt').read_text())
    (d / 'stats_out').mkdir()  # a stats output of before
    (d / 'stats_out' / 'files_stats.json').write_text('{}\n')
    (d / 'no_tracks').mkdir()
    broken = d / 'broken'  # one track file with a NaN on line 3
    broken.mkdir()
    (broken / 'hall.txt').write_text('0\t1\t0.0\t0.0\n10\t1\t0.1\t0.0\n'
                                     '20\t1\tnan\t0.0\n')
    return base


def snapshot(base):
    r"""sha256 of every file under :obj:`base` but the dataset caches."""
    out = {}
    for folder, dirs, files in os.walk(base):
        dirs[:] = [x for x in dirs if x != 'processed']
        for name in files:
            path = os.path.join(folder, name)
            with open(path, 'rb') as f:
                out[os.path.relpath(path, base)] = hashlib.sha256(
                    f.read()).hexdigest()
    return out


def expand(base, argv):
    return [a.format(d=base / 'in', o=base / 'out') for a in argv]


def assert_one_line_error(base, argv, code, match, capsys):
    before = snapshot(base)
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        cli.main(expand(base, argv))
    err = capsys.readouterr().err
    assert e.value.code == code, err
    assert err.startswith('error: ') and err.endswith('\n'), err
    assert err.count('\n') == 1 and 'Traceback' not in err, err
    assert match.format(d=base / 'in', o=base / 'out') in err, err
    assert 'weights_only' not in err, err  # never torch's advice
    assert snapshot(base) == before  # no input changed, nothing written
    return err


PREDICT = ['predict', '--checkpoint', '{d}/best.pt', '--input',
           '{d}/tracks.csv', '--output', '{o}/pred.csv']


def predict(**replace):
    argv = list(PREDICT)
    for flag, value in replace.items():
        argv[argv.index(f'--{flag}') + 1] = value
    return argv


CV = ['evaluate', '--baseline', 'cv']
FILES = CV + ['--dataset', 'files', '--root', '{d}/mine']
TRAIN = ['train', '--dataset', 'synthetic', '--root', '{o}/syn', '--fold',
         'plaza', '--out', '{o}/run']
PLOT = ['plot', '--baseline', 'cv', '--dataset', 'synthetic', '--root',
        '{o}/syn', '--fold', 'plaza', '--out', '{o}/png']

CASES = [
    # -- the command line (exit code 2) ------------------------------------
    ('no-command', [], USAGE, 'required: command'),
    ('unknown-command', ['fly'], USAGE, "invalid choice: 'fly'"),
    ('unknown-flag', PREDICT + ['--bogus'], USAGE,
     'unrecognized arguments: --bogus'),
    ('missing-flag', PREDICT[:3] + PREDICT[5:], USAGE,
     'required: --input'),
    ('k-zero', PREDICT + ['--k', '0'], USAGE, 'argument --k: must be'),
    ('k-negative', PREDICT + ['--k', '-3'], USAGE, 'argument --k'),
    ('k-not-int', PREDICT + ['--k', '1.5'], USAGE,
     "argument --k: expected an integer, got '1.5'"),
    ('threads-zero', PREDICT + ['--threads', '0'], USAGE,
     'argument --threads'),
    ('seed-negative', PREDICT + ['--seed', '-1'], USAGE, 'argument --seed'),
    ('output-is-input', predict(output='{d}/tracks.csv'), USAGE,
     'same file as --input'),
    ('output-is-checkpoint', predict(output='{d}/best.pt') + ['--overwrite'],
     USAGE, 'same file as --checkpoint'),
    ('output-exists', predict(output='{d}/existing.csv'), USAGE,
     'exists; pass --overwrite'),
    ('output-is-folder', predict(output='{d}/folder') + ['--overwrite'],
     USAGE, 'is a folder'),
    ('evaluate-k-zero', FILES + ['--k', '0'], USAGE, 'argument --k'),
    ('batch-size-zero', FILES + ['--batch-size', '0'], USAGE,
     'argument --batch-size'),
    ('horizon-negative', FILES + ['--horizons', '1', '-2'], USAGE,
     'argument --horizons'),
    ('sigma-negative', CV + ['--sigma', '-1'], USAGE, 'argument --sigma'),
    ('dt-nan', FILES + ['--dt', 'nan'], USAGE, 'argument --dt'),
    ('obs-len-zero', FILES + ['--obs-len', '0'], USAGE,
     'argument --obs-len'),
    ('dt-fixed-eth-ucy', CV + ['--dataset', 'eth_ucy', '--dt', '0.5'],
     USAGE, '--dt: the dataset eth_ucy has a fixed step'),
    ('dt-fixed-synthetic', ['stats', '--dataset', 'synthetic', '--dt', '1'],
     USAGE, '--dt: the dataset synthetic has a fixed step'),
    ('unit-fixed', CV + ['--unit', 'px'], USAGE,
     '--unit: the dataset eth_ucy has a fixed unit'),
    ('unit-unknown', CV + ['--dataset', 'sdd', '--unit', 'feet'], USAGE,
     "--unit 'feet' is not a unit of sdd; choose from px, m"),
    ('fold-unknown', CV + ['--fold', 'zara3'], USAGE,
     "--fold 'zara3' is not a domain of eth_ucy; choose from eth, hotel, "
     "univ, zara1, zara2, all"),
    ('fold-unknown-files', FILES + ['--fold', 'hall'], USAGE,
     "--fold 'hall' is not a domain of files; choose from plaza, station"),
    ('baseline-and-checkpoint', CV + ['--checkpoint', '{d}/best.pt'], USAGE,
     'exactly one of --baseline, --checkpoint'),
    ('no-model', ['evaluate'], USAGE, 'exactly one of'),
    ('json-is-csv', FILES + ['--json', '{o}/r', '--csv', '{o}/r'], USAGE,
     '--json and --csv name the same file'),
    ('json-is-checkpoint', ['evaluate', '--checkpoint', '{d}/best.pt',
                            '--json', '{d}/best.pt', '--overwrite'], USAGE,
     '--json: the output {d}/best.pt is the same file as --checkpoint'),
    ('json-exists', FILES + ['--json', '{d}/existing.csv'], USAGE,
     'exists; pass --overwrite'),
    ('csv-in-data', FILES + ['--csv', '{d}/mine/plaza.txt', '--overwrite'],
     USAGE, 'is a file in the dataset folder'),
    ('epochs-zero', TRAIN + ['--epochs', '0'], USAGE, 'argument --epochs'),
    ('max-seconds-zero', TRAIN + ['--max-seconds', '0'], USAGE,
     'argument --max-seconds: must be a finite number > 0'),
    ('max-seconds-negative', TRAIN + ['--max-seconds', '-5'], USAGE,
     'argument --max-seconds'),
    ('max-seconds-inf', TRAIN + ['--max-seconds', 'inf'], USAGE,
     'argument --max-seconds'),
    ('paths-zero', TRAIN + ['--C', '0'], USAGE, 'argument --C'),
    ('train-fold-all', TRAIN[:5] + ['--fold', 'all', '--out', '{o}/run'],
     USAGE, 'train needs one --fold'),
    ('train-fold-unknown', TRAIN[:5] + ['--fold', 'mall', '--out', '{o}/r'],
     USAGE, "--fold 'mall' is not a domain of synthetic"),
    ('out-is-file', TRAIN[:7] + ['--out', '{d}/tracks.csv'], USAGE,
     'is a file, not a folder'),
    ('plot-num-zero', PLOT + ['--num', '0'], USAGE, 'argument --num'),
    ('plot-index-negative', PLOT + ['--index', '-1'], USAGE,
     'argument --index'),
    ('plot-fold-all', PLOT[:7] + ['--fold', 'all', '--out', '{o}/png'],
     USAGE, 'plot needs one --fold'),
    ('protocol-unknown', CV + ['--protocol', 'tajnet'], USAGE,
     "argument --protocol: invalid choice: 'tajnet'"),
    ('protocol-not-of-dataset', CV + ['--protocol', 'trajnet'], USAGE,
     "--protocol 'trajnet' is not a protocol of eth_ucy; choose from loo"),
    ('protocol-not-of-synthetic', ['stats', '--dataset', 'synthetic',
                                   '--protocol', 'games'], USAGE,
     "--protocol 'games' is not a protocol of synthetic"),
    ('protocol-with-fold', CV + ['--dataset', 'sdd', '--protocol',
                                 'trajnet', '--fold', 'coupa'], USAGE,
     '--fold: the trajnet protocol of sdd has fixed splits, no folds'),
    ('protocol-with-fold-all', PLOT + ['--dataset', 'nba', '--protocol',
                                       'games'], USAGE,
     '--fold: the games protocol of nba has fixed splits'),
    ('train-no-fold', TRAIN[:5] + ['--out', '{o}/run'], USAGE,
     'train needs one --fold (the held-out domain of --protocol loo)'),
    ('plot-no-fold', PLOT[:7] + ['--out', '{o}/png'], USAGE,
     'plot needs one --fold'),
    ('demo-epochs-zero', ['demo', '--epochs', '0'], USAGE,
     'argument --epochs'),
    ('demo-target-unknown', ['demo', '--target', 'mall'], USAGE,
     "argument --target: invalid choice: 'mall'"),
    ('device-unknown', PREDICT + ['--device', 'tpu'], USAGE,
     "argument --device: device 'tpu': expected one of cpu, cuda, auto or "
     "cuda:N"),
    ('device-bad-index', TRAIN + ['--device', 'cuda:x'], USAGE,
     "argument --device: device 'cuda:x': expected one of"),
    ('evaluate-device-unknown', FILES + ['--device', 'gpu'], USAGE,
     "argument --device: device 'gpu'"),
    ('model-unknown', predict(checkpoint='eth_ucy/zara9'), USAGE,
     "--checkpoint: 'eth_ucy/zara9' is neither a checkpoint file nor a "
     "known model name (metatra-pyg models lists them: eth_ucy/eth, "),
    ('evaluate-model-unknown', ['evaluate', '--checkpoint', 'nba/CLE'],
     USAGE, "--checkpoint: 'nba/CLE' is neither a checkpoint file"),
    ('plot-model-unknown', PLOT[:1] + ['--checkpoint', 'eth_ucy/every_scene']
     + PLOT[3:], USAGE, "--checkpoint: 'eth_ucy/every_scene' is neither"),
    ('data-shards-zero', TRAIN + ['--data-shards', '0'], USAGE,
     'argument --data-shards: must be an integer >= 1'),
    ('data-shards-mgtp', TRAIN + ['--method', 'mgtp', '--data-shards', '2'],
     USAGE, '--data-shards is for --method erm'),
    ('train-no-out', TRAIN[:7], USAGE,
     'train needs --out (the run folder), unless --print-config'),
    ('models-extra-argument', ['models', 'eth_ucy'], USAGE,
     'unrecognized arguments: eth_ucy'),
    ('source-dt-zero', PREDICT + ['--source-dt', '0'], USAGE,
     'argument --source-dt: must be a finite number > 0'),
    ('source-dt-nan', FILES + ['--source-dt', 'nan'], USAGE,
     'argument --source-dt'),
    ('source-dt-not-files', CV + ['--source-dt', '0.1'], USAGE,
     '--source-dt: the dataset eth_ucy has no --source-dt; --source-dt is '
     'for files'),
    ('class-map-no-type', PREDICT + ['--class-map', 'walker'], USAGE,
     "argument --class-map: expected label=node_type pairs separated by "
     "commas, got 'walker'"),
    ('class-map-empty-label', FILES + ['--class-map', '=pedestrian'], USAGE,
     'argument --class-map: expected label=node_type'),
    ('class-map-twice', PREDICT + ['--class-map', 'a=pedestrian,a=bike'],
     USAGE, "argument --class-map: label 'a' is mapped twice"),
    ('class-map-not-files', CV + ['--class-map', 'a=pedestrian'], USAGE,
     '--class-map: the dataset eth_ucy has no --class-map'),
    ('min-agents-zero', FILES + ['--min-agents', '0'], USAGE,
     'argument --min-agents: must be an integer >= 1'),
    ('stats-min-agents', ['stats', '--dataset', 'files', '--root',
                          '{d}/mine', '--out', '{o}/stats', '--min-agents',
                          '3'], USAGE,
     '--min-agents: stats describes the raw tracks, not windows or scene '
     'graphs; leave out --min-agents'),
    ('relations-unknown', CV + ['--relations', 'collapsed'], USAGE,
     "argument --relations: choose typed or merged (got 'collapsed')"),
    ('files-not-files', CV + ['--files', 'a.txt'], USAGE,
     '--files: the dataset eth_ucy has no --files'),
    ('eth-test-scale-not-eth-ucy', FILES + ['--eth-test-scale', '0.6'],
     USAGE, '--eth-test-scale: the dataset files has no --eth-test-scale; '
     '--eth-test-scale is for eth_ucy'),
    ('eth-test-scale-zero', CV + ['--eth-test-scale', '0'], USAGE,
     'argument --eth-test-scale: must be a finite number > 0'),
    ('stats-out-exists', ['stats', '--dataset', 'files', '--root',
                          '{d}/mine', '--out', '{d}/stats_out'], USAGE,
     '--out (json): the output {d}/stats_out/files_stats.json exists; pass '
     '--overwrite'),
    ('plot-png-exists', PLOT[:-2] + ['--out', '{d}/pngs', '--index', '0'],
     USAGE, '--out (plaza_00000.png): the output {d}/pngs/plaza_00000.png '
     'exists; pass --overwrite'),
    ('demo-report-exists', ['demo', '--out', '{d}/pngs'], USAGE,
     '--out (report.json): the output {d}/pngs/report.json exists; pass '
     '--overwrite'),
    ('train-init-is-best', TRAIN + ['--init', '{o}/run/best.pt'], USAGE,
     '--init {o}/run/best.pt is the best.pt that training in --out '
     '{o}/run replaces'),
    ('train-init-is-last', TRAIN + ['--init', '{o}/run/./last.pt'], USAGE,
     'is the last.pt that training in --out'),
    ('predict-plot-exists', PREDICT + ['--plot', '{d}/pngs'] + [
        '--output', '{o}/p.csv'], USAGE,
     '--plot (tracks_00000.png): the output {d}/pngs/tracks_00000.png '
     'exists; pass --overwrite'),
    ('predict-plot-is-file', PREDICT + ['--plot', '{d}/tracks.csv'], USAGE,
     '--plot {d}/tracks.csv is a file, not a folder'),
    ('sigma-with-checkpoint', ['evaluate', '--checkpoint', '{d}/best.pt',
                               '--sigma', '10'], USAGE,
     '--sigma is the noise of --baseline cvm-s; leave it out with '
     '--checkpoint'),
    ('sigma-with-cv', CV + ['--sigma', '10'], USAGE,
     'leave it out with --baseline cv'),
    ('k-with-cv', FILES + ['--k', '5'], USAGE,
     '--k: the cv baseline is deterministic (one sample)'),
    ('k-huge', PREDICT + ['--k', '1000000000'], USAGE,
     'argument --k: must be an integer from 1 to 10000'),
    ('mgtp-flag-with-erm', TRAIN + ['--C', '2'], USAGE,
     '--C is for --method mgtp; leave it out with --method erm'),
    ('first-order-with-erm', TRAIN + ['--first-order'], USAGE,
     '--first-order is for --method mgtp'),
    ('epochs-with-mgtp', TRAIN + ['--method', 'mgtp', '--epochs', '2'],
     USAGE, '--epochs is for --method erm'),
    ('eth-test-scale-other-fold', CV + ['--fold', 'zara1',
                                        '--eth-test-scale', '0.6'], USAGE,
     '--eth-test-scale scales the eth test scene only; leave it out with '
     '--fold zara1'),
    ('json-empty-name', FILES + ['--json', ''], USAGE,
     '--json: the output file name is empty'),
    ('output-empty-name', predict(output=''), USAGE,
     '--output: the output file name is empty'),
    # -- bad data (exit code 1) --------------------------------------------
    ('input-missing', predict(input='{d}/nope.csv'), DATA,
     '{d}/nope.csv: file is missing'),
    ('input-folder', predict(input='{d}/folder'), DATA,
     '{d}/folder: is a folder, not a file'),
    ('input-empty', predict(input='{d}/empty.csv'), DATA,
     'empty.csv: file is empty'),
    ('input-header-only', predict(input='{d}/header_only.csv'), DATA,
     'header_only.csv: no rows after the header'),
    ('input-bad-header', predict(input='{d}/bad_header.csv'), DATA,
     'bad_header.csv:1: header'),
    ('input-bad-line', predict(input='{d}/bad_line.csv'), DATA,
     'bad_line.csv:7: expected 4 fields'),
    ('input-nan', predict(input='{d}/nan.csv'), DATA,
     'nan.csv:7: non-finite value'),
    ('input-inf', predict(input='{d}/inf.csv'), DATA,
     'inf.csv:7: non-finite value'),
    ('input-duplicate', predict(input='{d}/duplicate.csv'), DATA,
     'duplicate.csv:24: duplicate row'),
    ('input-not-utf8', predict(input='{d}/latin1.csv'), DATA,
     'latin1.csv:2: not UTF-8'),
    ('input-underscore', predict(input='{d}/underscore.csv'), DATA,
     "underscore.csv:7: x '1_6' is not a number"),
    ('input-id-past-2-53', predict(input='{d}/huge_id.csv'), DATA,
     'huge_id.csv:7: agent id 1e+20 is larger than 2^53'),
    ('input-coordinate-1e30', predict(input='{d}/far.csv'), DATA,
     'far.csv:7: x 1e+30 is farther than 1e+12 from 0'),
    ('input-character-device', predict(input='/dev/zero'), DATA,
     '/dev/zero: is a character device, not a regular file'),
    ('input-frames-1-apart', predict(input='{d}/one_apart.csv'), DATA,
     'one_apart.csv: frames are 1 apart: give the seconds per frame '
     '(--source-dt'),
    ('input-class-not-mapped', predict(input='{d}/walkers.csv'), DATA,
     "walkers.csv:2: class 'walker' is not in classes ['pedestrian']"),
    ('class-map-unknown-type', predict(input='{d}/walkers.csv') + [
        '--class-map', 'walker=cyclist'], DATA,
     'the class map names node type(s) cyclist; the model predicts '
     'pedestrian'),
    ('files-missing', FILES + ['--files', 'nope.txt'], DATA,
     '{d}/mine/nope.txt: file is missing'),
    ('files-not-a-track-file', FILES + ['--files', '../ckpt.json'], DATA,
     'ckpt.json:1: 2 fields and no header'),
    ('files-root-is-a-file', CV + ['--dataset', 'files', '--root',
                                   '{d}/mine/plaza.txt'], DATA,
     'plaza.txt: is a file, not a folder of track files'),
    ('checkpoint-missing', predict(checkpoint='{d}/nope.pt'), DATA,
     '{d}/nope.pt: no such checkpoint'),
    ('checkpoint-folder', predict(checkpoint='{d}/folder'), DATA,
     'is a folder, not a checkpoint file'),
    ('checkpoint-random', predict(checkpoint='{d}/random.pt'), DATA,
     'random.pt: not a readable checkpoint'),
    ('checkpoint-truncated', predict(checkpoint='{d}/truncated.pt'), DATA,
     'truncated.pt: not a readable checkpoint'),
    ('checkpoint-json', predict(checkpoint='{d}/ckpt.json'), DATA,
     'ckpt.json: not a readable checkpoint'),
    ('checkpoint-empty', predict(checkpoint='{d}/empty.pt'), DATA,
     'empty.pt: not a readable checkpoint (the file is empty)'),
    ('checkpoint-tensor', predict(checkpoint='{d}/tensor.pt'), DATA,
     'holds a Tensor, not a dict'),
    ('checkpoint-no-model', predict(checkpoint='{d}/no_model.pt'), DATA,
     'no_model.pt: not a model checkpoint of metatra-pyg'),
    ('checkpoint-runs-code', predict(checkpoint='{d}/code.pt'), DATA,
     'code.pt: refused: it holds objects other than tensors'),
    ('checkpoint-runs-shell', predict(checkpoint='{d}/shell.pt'), DATA,
     'shell.pt: refused: it holds objects other than tensors'),
    ('evaluate-checkpoint-bad', ['evaluate', '--checkpoint',
                                 '{d}/random.pt'], DATA,
     'random.pt: not a readable checkpoint'),
    ('config-missing', TRAIN + ['--config', '{d}/nope.json'], DATA,
     '--config {d}/nope.json: no such file'),
    ('config-folder', TRAIN + ['--config', '{d}/folder'], DATA,
     'is a folder, not a JSON file'),
    ('config-bad-json', TRAIN + ['--config', '{d}/bad.json'], DATA,
     'bad.json:1:24: not valid JSON'),
    ('config-not-object', TRAIN + ['--config', '{d}/list.json'], DATA,
     'a run config is a JSON object'),
    ('config-unknown-section', TRAIN + ['--config', '{d}/section.json'],
     DATA, 'unknown section "trian"'),
    ('config-unknown-key', TRAIN + ['--config', '{d}/key.json'], DATA,
     'unknown key "epochz" in section "train"; expected one of batch_size'),
    ('config-wrong-type', TRAIN + ['--config', '{d}/type.json'], DATA,
     '"train.epochs" must be int (like 50), not "ten"'),
    ('config-model-key', TRAIN + ['--config', '{d}/model_key.json'], DATA,
     'unknown key "hidden" in section "model"'),
    ('config-backbone', TRAIN + ['--config', '{d}/backbone.json'], DATA,
     "unknown backbone 'Transformer'"),
    ('config-augment-key', TRAIN + ['--config', '{d}/augment.json'], DATA,
     "augment.json: unknown augment keys ['mirror']"),
    ('config-extends-missing', TRAIN + ['--config', '{d}/extends_gone.json'],
     DATA, 'extends_gone.json: extends {d}/nope.json: no such file'),
    ('config-extends-bad-key', TRAIN + ['--config', '{d}/extends_bad.json'],
     DATA, 'unknown key "epochz" in section "train"'),
    ('config-extends-itself', TRAIN + ['--config', '{d}/extends_self.json'],
     DATA, 'extends_self.json, which extends it back'),
    ('config-lr-nan', TRAIN + ['--print-config', '--config',
                               '{d}/lr_nan.json'], DATA,
     'lr_nan.json: "train.lr" must be a finite number > 0, not NaN'),
    ('config-lr-negative', TRAIN + ['--config', '{d}/lr_negative.json'],
     DATA, '"mgtp.inner_lr" must be a finite number > 0, not -0.1'),
    ('config-dropout-2', TRAIN + ['--print-config', '--config',
                                  '{d}/dropout_2.json'], DATA,
     '"model.dropout" must be below 1, not 2'),
    ('config-hidden-0', TRAIN + ['--config', '{d}/hidden_0.json'], DATA,
     'hidden_0.json: the config does not build MetaTra'),
    ('config-hidden-huge', TRAIN + ['--print-config', '--config',
                                    '{d}/hidden_huge.json'], DATA,
     'the config makes a MetaTra of 6.7e+13 parameters, more than the '
     'limit of 1e+08'),
    ('config-epochs-0', TRAIN + ['--config', '{d}/epochs_0.json'], DATA,
     '"train.epochs" must be a finite number > 0, not 0'),
    ('checkpoint-huge-model', predict(checkpoint='{d}/huge.pt'), DATA,
     'huge.pt: the config makes a MetaTra of '),
    ('files-same-stem', CV + ['--dataset', 'files', '--root', '{d}/twins'],
     DATA, 'plaza.csv and plaza.txt have the same stem, the domain name '
     "'plaza'; rename one"),
    ('files-root-missing', CV + ['--dataset', 'files', '--root',
                                 '{d}/nope'], DATA,
     '{d}/nope: no such folder'),
    ('files-root-no-tracks', CV + ['--dataset', 'files', '--root',
                                   '{d}/no_tracks'], DATA, 'no track files'),
    ('files-root-nan', ['stats', '--dataset', 'files', '--root',
                        '{d}/broken', '--out', '{o}/stats'], DATA,
     'hall.txt:3: '),
]


@pytest.mark.parametrize('argv, code, match',
                         [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(base, capsys, argv, code, match):
    err = assert_one_line_error(base, argv, code, match, capsys)
    assert not (base / 'marker').exists()  # no code ran from a file
    # KeyError texts are shown without the quotes of their repr.
    assert not err.startswith(('error: "', "error: '"))


def test_corpus_is_large_enough():
    assert len(CASES) >= 40


def test_plot_index_outside_the_test_scenes(base, capsys):
    # The checkpoint's small synthetic options (shared with the next test).
    argv = PLOT[:1] + ['--checkpoint', '{d}/best.pt'] + PLOT[3:]
    err = assert_one_line_error(base, argv + ['--index', '100000'], USAGE,
                                '--index 100000 is outside the', capsys)
    assert err.endswith(' test scenes of plaza\n')


def test_non_finite_predictions_are_an_error_naming_window_and_agent(
        base, capsys):
    argv = ['evaluate', '--checkpoint', '{d}/nan_weights.pt', '--dataset',
            'synthetic', '--root', '{o}/syn', '--fold', 'plaza', '--json',
            '{o}/nan.json', '--csv', '{o}/nan.csv']
    assert_one_line_error(base, argv, DATA,
                          'plaza: the predicted future of pedestrian agent 4 '
                          'in window 0 (plaza, from frame 0) is nan', capsys)
    assert not (base / 'out' / 'nan.json').exists()


def test_offline_download_is_one_line(base, capsys, monkeypatch):
    import metatra_pyg.datasets.eth_ucy as eth_ucy

    def offline(url, folder, *args, **kwargs):
        raise urllib.error.URLError('[Errno -3] Temporary failure in name '
                                    'resolution')

    monkeypatch.setattr(eth_ucy, 'download_url', offline)
    err = assert_one_line_error(
        base, CV + ['--fold', 'eth', '--root', '{o}/eth_ucy'], DATA,
        'eth_ucy/raw: download failed ([Errno -3] Temporary failure in name '
        'resolution); without network, put the raw files there (', capsys)
    # It names a document that ships with the package: the module's
    # docstring, which says which files go where.
    assert err.rstrip().endswith('; see python -m pydoc '
                                 'metatra_pyg.datasets.eth_ucy)')
    assert 'raw/all_data' in eth_ucy.__doc__


def test_unexpected_errors_are_one_line_too(base, capsys, monkeypatch):
    def broken(args):
        raise TypeError("unsupported operand type(s) for +: 'int' and "
                        "'str'")

    monkeypatch.setattr(commands, 'cmd_predict', broken)
    err = assert_one_line_error(base, PREDICT, DATA, 'TypeError: '
                                'unsupported operand', capsys)
    assert '--debug shows the traceback' in err


@pytest.mark.parametrize('where', ['global', 'subcommand'])
def test_debug_shows_the_traceback(base, where):
    argv = expand(base, predict(input='{d}/nan.csv'))
    argv = ['--debug'] + argv if where == 'global' else argv + ['--debug']
    with pytest.raises(TrackFormatError, match='nan.csv:7: non-finite'):
        cli.main(argv)


def test_keyboard_interrupt_is_one_line(base, capsys, monkeypatch):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, 'cmd_predict', interrupted)
    with pytest.raises(SystemExit) as e:
        cli.main(expand(base, PREDICT))
    assert e.value.code == 130
    assert capsys.readouterr().err == 'error: interrupted\n'


SUBPROCESS_CASES = [
    (predict(input='{d}/nan.csv'), DATA, 'nan.csv:7: non-finite value'),
    (PREDICT + ['--k', '0'], USAGE, 'argument --k: must be an integer'),
    (TRAIN + ['--config', '{d}/bad.json'], DATA,
     'bad.json:1:24: not valid JSON'),
]


@pytest.mark.slow
def test_real_command_lines_show_no_traceback(base):
    # The real entry point; the runs overlap to keep the test short.
    before = snapshot(base)
    procs = [subprocess.Popen([sys.executable, '-m', 'metatra_pyg.cli',
                               *expand(base, argv)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
             for argv, _, _ in SUBPROCESS_CASES]
    for proc, (argv, code, match) in zip(procs, SUBPROCESS_CASES):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == code, err
        assert err.startswith('error: ') and err.count('\n') == 1, err
        assert 'Traceback' not in err and match in err, err
        assert out == ''
    assert snapshot(base) == before


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(['--version'])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == \
        f'metatra-pyg {cli.arguments.package_version()}'


@pytest.mark.parametrize('command', ['stats', 'evaluate', 'train', 'demo',
                                     'predict', 'plot'])
def test_help_shows_defaults_and_folds(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, '--help'])
    assert e.value.code == 0
    out = ' '.join(capsys.readouterr().out.split())
    assert '(default: ' in out and '--debug' in out
    if command in ('evaluate', 'train', 'plot'):
        assert 'eth_ucy: eth, hotel, univ, zara1, zara2' in out
        assert 'synthetic: sparse_fast, plaza' in out
    if command in ('stats', 'evaluate', 'train', 'plot'):
        assert 'sdd: loo, trajnet' in out and 'nba: loo, games' in out
        assert '(default: loo)' in out
    if command == 'predict':
        assert 'samples per agent (default: 20)' in out


def test_config_errors_name_the_file_without_quotes(base, capsys):
    # A JSON config with a BOM and CRLF still reads; a bad one names its
    # line and column.
    path = base / 'out' / 'crlf.json'
    path.write_bytes(b'\xef\xbb\xbf{\r\n "train": {\r\n  "lr": 1e-3,\r\n'
                     b'  "epochs": 2\r\n }\r\n,}')
    try:
        err = assert_one_line_error(
            base, TRAIN + ['--config', str(path)], DATA,
            'crlf.json:6:2: not valid JSON', capsys)
        assert json.dumps(str(path))[1:-1] in err
    finally:
        path.unlink()


@pytest.mark.skipif(torch.cuda.is_available(), reason='CUDA is available')
@pytest.mark.parametrize('argv', [PREDICT, TRAIN, FILES])
def test_cuda_without_cuda_is_one_line(base, capsys, argv):
    assert_one_line_error(base, argv + ['--device', 'cuda'], USAGE,
                          "argument --device: device 'cuda': CUDA is not "
                          "available", capsys)


@pytest.mark.parametrize('manifest, argv, match', [
    ('manifest_bad.json', ['models'], 'manifest_bad.json:2:1: not valid '
     'JSON'),
    ('manifest_key.json', ['models'], 'manifest_key.json: model 1 '
     '(mine/tiny): needs "sha256"'),
    ('nope.json', ['models'], 'nope.json: no such model manifest'),
    ('manifest_bad.json', predict(checkpoint='mine/tiny'),
     'manifest_bad.json:2:1: not valid JSON'),
    ('manifest_sha.json', predict(checkpoint='mine/tiny'),
     'model mine/tiny ({d}/manifest_sha.json): the download of '
     'file://{d}/best.pt has sha256 '),
])
def test_bad_model_manifests_are_one_line(base, capsys, monkeypatch,
                                          manifest, argv, match):
    from metatra_pyg.apps.pretrained import MANIFESTS_VARIABLE
    monkeypatch.setenv(MANIFESTS_VARIABLE, str(base / 'in' / manifest))
    err = assert_one_line_error(base, argv, DATA, match, capsys)
    if manifest == 'manifest_sha.json':
        assert err.rstrip().endswith('; refusing it (not kept)')


# -- outputs that must not destroy anything (issue 31) ----------------------
def test_fifo_output_is_written_in_place(base, tmp_path):
    # A device or FIFO output (e.g. /dev/null) stays what it is: written in
    # place, not replaced by a regular file, and it needs no --overwrite.
    fifo = tmp_path / 'pred.fifo'
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    cli.main(expand(base, predict(output=str(fifo))))
    reader.join(timeout=60)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert got and got[0].startswith(b'window_start,agent,sample')


def test_killed_writes_leave_no_temp_files(base, tmp_path):
    # The temporary file of a killed predict (its pid has ended) is removed
    # by the next write of the same output.
    ended = subprocess.run([sys.executable, '-c', 'import os; '
                            'print(os.getpid())'], capture_output=True,
                           text=True, check=True)
    out = tmp_path / 'pred.csv'
    orphan = tmp_path / f'pred.csv.tmp{int(ended.stdout)}'
    orphan.write_text('window_start,agent\n1,')
    cli.main(expand(base, predict(output=str(out))))
    assert out.read_text().startswith('window_start,agent,sample')
    assert sorted(os.listdir(tmp_path)) == ['pred.csv']


# -- a fast --help (issue 31) -----------------------------------------------
def test_the_catalog_of_the_help_matches_the_datasets():
    # The facts --help shows without importing the datasets are theirs
    # (else: python -m metatra_pyg.cli.catalog prints the new tables).
    from metatra_pyg.cli import catalog
    assert catalog.current() == {
        name: getattr(catalog, name) for name in (
            'LEAVE_ONE_OUT', 'DATASETS', 'PROTOCOL_DESCRIPTIONS',
            'SYNTHETIC_DOMAINS', 'EVALUATE_CSV_COLUMNS')}


HELP_SCRIPT = '''
import resource, sys
from metatra_pyg.cli import main
for argv in sys.argv[1:]:
    try:
        main(argv.split())
    except SystemExit as e:
        assert e.code == 0, (argv, e.code)
assert 'torch' not in sys.modules, 'torch was imported'
print(resource.getrusage(resource.RUSAGE_SELF).ru_utime
      + resource.getrusage(resource.RUSAGE_SELF).ru_stime, file=sys.stderr)
'''


def test_help_and_version_do_not_import_torch():
    commands = ['--help', '--version'] + [
        f'{c} --help' for c in ('stats', 'evaluate', 'train', 'demo',
                                'predict', 'plot', 'models')]
    proc = subprocess.run([sys.executable, '-c', HELP_SCRIPT, *commands],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert 'usage: metatra-pyg train' in proc.stdout
    assert float(proc.stderr.split()[-1]) < 1.0  # CPU seconds, all nine


def test_ctrl_c_during_start_up_is_one_line(base):
    # SIGINT while the command still imports torch and the datasets.
    proc = subprocess.Popen([sys.executable, '-m', 'metatra_pyg.cli',
                             *expand(base, FILES)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    # Wait until torch's library is loading (inside the guarded imports;
    # a fixed sleep can end before Python's own start-up on a busy machine).
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        with open(f'/proc/{proc.pid}/maps') as f:
            if 'libtorch' in f.read():
                break
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err == 'error: interrupted\n' and out == ''


def test_predict_plots_ones_own_tracks_without_ground_truth(
        base, tmp_path, monkeypatch):
    # The PNG of a prediction shows what was observed and predicted; there
    # is no ground truth to show.
    import matplotlib.figure
    legends = []
    save = matplotlib.figure.Figure.savefig

    def savefig(fig, path, **kwargs):
        legends.append([t.get_text() for ax in fig.axes
                        for t in ax.get_legend().get_texts()])
        save(fig, path, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, 'savefig', savefig)
    cli.main(expand(base, predict(output=str(tmp_path / 'p.csv'))) + [
        '--plot', str(tmp_path / 'png'), '--k', '3'])
    assert os.listdir(tmp_path / 'png') == ['tracks_00000.png']
    assert legends == [['predicted (K=3)', 'observed']]


# -- inputs that are not what they seem, and precision (issue 31) -----------
def test_a_fifo_input_is_named_as_such(base, tmp_path, capsys):
    fifo = tmp_path / 'tracks.fifo'
    os.mkfifo(fifo)
    assert_one_line_error(base, predict(input=str(fifo)), DATA,
                          f'{fifo}: is a FIFO, not a regular file', capsys)


def test_a_gzip_bomb_is_refused_before_filling_memory(
        base, tmp_path, capsys, monkeypatch):
    import gzip
    import metatra_pyg.io.text as text
    monkeypatch.setattr(text, 'MAX_TEXT_BYTES', 4096)
    bomb = tmp_path / 'bomb.csv.gz'
    with gzip.open(bomb, 'wt') as f:
        f.write('frame,agent,x,y\n' + '0,1,0.0,0.0\n' * 1000)
    assert_one_line_error(base, predict(input=str(bomb)), DATA,
                          'bomb.csv.gz:342: more than 0.00390625 MiB of text '
                          '(decompressed)', capsys)


def test_projected_coordinates_and_unix_frames_come_back_exactly(
        base, tmp_path):
    # UTM-like offsets of 10^6 m: the same tracks shifted by the offset get
    # the same predictions shifted by it (to 0.1 mm); frames of 10^12 (Unix
    # milliseconds) are written back as read.
    offset, first = 654321.25, 1_700_000_000_000
    rows = [(first + 400 * i, a, 0.4 * i + a, -0.2 * i) for i in range(11)
            for a in (1, 2)]
    tables = {}
    for name, dx in (('near', 0.0), ('far', offset)):
        path = tmp_path / f'{name}.csv'
        path.write_text('frame,agent,x,y\n' + ''.join(
            f'{f},{a},{x + dx!r},{y + dx!r}\n' for f, a, x, y in rows))
        out = tmp_path / f'{name}_pred.csv'
        cli.main(expand(base, predict(input=str(path), output=str(out))))
        lines = out.read_text().splitlines()[1:]
        tables[name] = [line.split(',') for line in lines]
    near, far = tables['near'], tables['far']
    assert [r[:5] for r in near] == [r[:5] for r in far]
    assert near[0][0] == str(first + 400 * 3)  # window_start, as read
    assert near[0][4] == str(first + 400 * 11)  # first predicted frame
    for a, b in zip(near, far):
        for i in (5, 6):
            assert abs(float(b[i]) - offset - float(a[i])) < 1e-4, (a, b)


# -- configs, manifests and the API (issue 31) -------------------------------
def test_a_long_extends_chain_and_deep_json_are_one_line(
        base, tmp_path, capsys):
    for i in range(40):
        (tmp_path / f'c{i}.json').write_text(
            json.dumps({'extends': f'c{i + 1}.json'}))
    (tmp_path / 'c40.json').write_text('{}')
    assert_one_line_error(base, TRAIN + ['--config', str(tmp_path / 'c0.json'),
                                         '--print-config'], DATA,
                          'c0.json: more than 32 run configs extend one '
                          'another in a row', capsys)
    (tmp_path / 'deep.json').write_text('[' * 100000 + ']' * 100000)
    assert_one_line_error(base, TRAIN + ['--config',
                                         str(tmp_path / 'deep.json')], DATA,
                          'deep.json: JSON nested too deeply', capsys)


def test_a_fifo_model_url_is_an_error_not_a_hang(base, tmp_path, capsys,
                                                 monkeypatch):
    from metatra_pyg.apps.pretrained import MANIFESTS_VARIABLE
    fifo = tmp_path / 'model.fifo'
    os.mkfifo(fifo)
    manifest = tmp_path / 'fifo.json'
    manifest.write_text(json.dumps({'models': [{
        'name': 'mine/fifo', 'dataset': 'synthetic', 'fold': 'plaza',
        'protocol': 'loo', 'url': f'file://{fifo}', 'sha256': '0' * 64}]}))
    monkeypatch.setenv(MANIFESTS_VARIABLE, str(manifest))
    monkeypatch.setenv('METATRA_CACHE', str(tmp_path / 'cache'))
    assert_one_line_error(base, predict(checkpoint='mine/fifo'), DATA,
                          f'file://{fifo} is a FIFO, not a regular file',
                          capsys)


def test_the_api_checks_k_and_the_baselines():
    from metatra_pyg.analysis.evaluation import evaluate
    from metatra_pyg.models.baselines import CVMS, ConstantVelocity
    with pytest.raises(ValueError, match='k must be an integer >= 1'):
        evaluate(ConstantVelocity(12), [], k=0)
    with pytest.raises(ValueError, match='sigma_degrees must be a finite'):
        CVMS(12, -3)
    with pytest.raises(ValueError, match='pred_len must be an integer'):
        ConstantVelocity(0)


def test_many_skipped_agents_are_a_few_lines(base, tmp_path, capsys):
    # 300 agents seen at only some observed frames: five named, one count.
    rows = [f'{5 * i},{a},{0.4 * i + a},{-0.2 * i}'
            for i in range(11) for a in (1, 2)]
    rows += [f'{5 * 10},{100 + a},{a},0' for a in range(300)]
    path = tmp_path / 'partial.csv'
    path.write_text('frame,agent,x,y\n' + '\n'.join(rows) + '\n')
    capsys.readouterr()
    cli.main(expand(base, predict(input=str(path),
                                  output=str(tmp_path / 'p.csv'))))
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 7, err  # 5 agents, the count, "wrote ..."
    assert 'and 295 more agents skipped' in err[5]


@pytest.mark.parametrize('layer', ['RelationAttention', 'DualTT'])
def test_the_layers_name_a_bad_input(layer):
    # One ValueError naming the input and the expected shape, not torch's
    # "mat1 and mat2 shapes cannot be multiplied", an index error or a
    # KeyError of an unknown node type.
    from metatra_pyg import nn
    meta = (['pedestrian'], [('pedestrian', 'neighbor', 'pedestrian')])
    et = meta[1][0]
    if layer == 'DualTT':
        module, x = nn.DualTT(4, 8, meta, heads=2, num_layers=1), \
            torch.randn(3, 8, 4)
        wrong, shape = torch.randn(3, 8, 5), r'\[\*, \*, 4\]'
    else:
        module, x = nn.RelationAttention(4, 8, meta, heads=2), \
            torch.randn(3, 4)
        wrong, shape = torch.randn(3, 5), r'\[\*, 4\]'
    edges = torch.tensor([[0, 1], [1, 2]])
    module({'pedestrian': x}, {et: edges})  # the good input runs
    with pytest.raises(ValueError, match=r"x_dict\['pedestrian'\] must "
                       r'have shape ' + shape + r' \(got \[3, '):
        module({'pedestrian': wrong}, {et: edges})
    with pytest.raises(ValueError, match=r'edge_index_dict\[.*\] has target '
                       r'index 7, outside the 3 target nodes'):
        module({'pedestrian': x}, {et: torch.tensor([[0], [7]])})
    with pytest.raises(ValueError, match="x_dict has node type 'car', which "
                       "the layer does not know"):
        module({'pedestrian': x, 'car': x}, {et: edges})
    with pytest.raises(ValueError, match='must be a floating-point tensor'):
        module({'pedestrian': x.long()}, {et: edges})
