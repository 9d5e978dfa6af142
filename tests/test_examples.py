r"""The tutorials of ``examples/`` run as scripts, at a tiny size, from an
empty folder, and print what they promise."""
import os
import os.path as osp
import re
import runpy
import sys

import pytest

ROOT = osp.dirname(osp.dirname(osp.abspath(__file__)))
EXAMPLES = osp.join(ROOT, 'examples')


def run_example(name, args, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, 'argv', [name, *args])
    runpy.run_path(osp.join(EXAMPLES, name), run_name='__main__')
    return capsys.readouterr().out


def test_every_example_is_tested():
    with open(__file__) as f:
        text = f.read()
    for name in os.listdir(EXAMPLES):
        if name.endswith('.py'):
            assert f"'{name}'" in text, name


def test_predict_own_csv(tmp_path, monkeypatch, capsys):
    out = run_example('predict_own_csv.py', [], tmp_path, monkeypatch,
                      capsys)
    assert out.strip() == '4 agents, 960 rows in pred_demo/pred.csv'
    with open(tmp_path / 'pred_demo' / 'pred.csv') as f:
        assert f.readline().strip() == \
            'window_start,agent,sample,step,frame,x,y'


@pytest.mark.slow  # processes the eth fold's three splits (about 15 s)
def test_train_eth_ucy(tmp_path, monkeypatch, capsys, data_root):
    monkeypatch.setenv('METATRA_DATA', data_root)
    out = run_example('train_eth_ucy.py', ['--tiny'], tmp_path, monkeypatch,
                      capsys)
    assert re.search(r'^MetaTra on eth: minADE20 \d\.\d+ / minFDE20 \d\.\d+ '
                     r'm$', out, re.M), out
    assert (tmp_path / 'runs' / 'tutorial' / 'best.pt').is_file()


def test_own_model_dual_tt(tmp_path, monkeypatch, capsys):
    out = run_example('own_model_dual_tt.py', ['--steps', '3'], tmp_path,
                      monkeypatch, capsys)
    first, last = map(float, re.search(r'error (\S+) -> (\S+) after 3',
                                       out).groups())
    assert last < first


def test_mgtp_own_backbone(tmp_path, monkeypatch, capsys):
    out = run_example('mgtp_own_backbone.py', ['--tiny'], tmp_path,
                      monkeypatch, capsys)
    assert re.search(r'^2 outer steps; on the held-out plaza: ADE \d', out,
                     re.M), out
    assert (tmp_path / 'runs' / 'mgtp_tutorial' / 'best.pt').is_file()


def test_new_dataset_format(tmp_path, monkeypatch, capsys):
    out = run_example('new_dataset_format.py', [], tmp_path, monkeypatch,
                      capsys)
    assert re.search(r'^\d+ train, \d+ val, \d+ test windows$', out, re.M)
    assert 'constant velocity on lobby: ADE' in out
