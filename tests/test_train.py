from collections import Counter
from dataclasses import asdict

import numpy as np
import pytest
import torch
from torch_geometric.loader import DataLoader

from metatra_pyg.engine.checkpoint import load_checkpoint
from metatra_pyg.data import NeighborRelation, SceneSchema, Tracks
from metatra_pyg.datasets.base import TrajectoryDataset
from metatra_pyg.engine.work_groups import DataShards, DistributedShards
from metatra_pyg.engine.train import (LATE_FIELDS, TrainConfig, domain_weights,
                                      epoch_loader, num_agents,
                                      sharded_backward, stored_config, train)

from gloo import run_gloo
from killable import Killable


class Lines(TrajectoryDataset):
    # Straight walkers with noise, as a tiny in-memory dataset.
    FOLDS = ('a', )

    def __init__(self, root, split='train'):
        super().__init__(root, split, obs_len=4, pred_len=3)

    raw_file_names = []
    checksums = {}
    schema = SceneSchema(('pedestrian', ), (NeighborRelation(1.0), ))

    def download(self):
        pass

    def read_tracks(self):
        rng = np.random.default_rng(len(self.split))
        rows = [(f, a, 0.3 * f + rng.normal(0, 0.02), a)
                for a in range(3) for f in range(30)]
        r = np.array(rows, dtype=float)
        return [('a', Tracks(r[:, 0], r[:, 1], r[:, 2:], 0.4, 'm', 'l'))]


class TinyModel(torch.nn.Module):
    def __init__(self, obs_len=4, pred_len=3):
        super().__init__()
        self.config = dict(obs_len=obs_len, pred_len=pred_len)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(obs_len * 4, 16), torch.nn.Dropout(0.2),
            torch.nn.ReLU(), torch.nn.Linear(16, pred_len * 2))
        self.calls = 0
        self.fail_at = None

    def forward(self, x):
        return self.net(x.flatten(1)).view(x.size(0), -1, 2)

    def loss(self, batch):
        self.calls += 1
        if self.fail_at == self.calls:
            raise KeyboardInterrupt  # a killed job
        s = batch['pedestrian']
        return (self(s.x) - s.y).norm(dim=-1).mean()

    def sample(self, batch, k, generator=None):
        s = batch['pedestrian']
        return {'pedestrian': self(s.x).unsqueeze(0).expand(k, -1, -1, -1)}


def test_train_selects_on_val_and_resumes_exactly(tmp_path):
    data = Lines(str(tmp_path / 'd'))
    val = Lines(str(tmp_path / 'd'), 'val')
    config = TrainConfig(epochs=4, batch_size=8, lr=1e-2, val_k=1,
                         progress=False, threads=1)
    torch.manual_seed(123)
    full = TinyModel()
    history = train(full, data, val, config, str(tmp_path / 'full'))
    assert len(history['epochs']) == 4
    assert history['epochs'][-1]['train_loss'] < \
        history['epochs'][0]['train_loss']
    best = load_checkpoint(str(tmp_path / 'full' / 'best.pt'))
    assert best['epoch'] + 1 == history['best_epoch']

    torch.manual_seed(123)  # the same initial weights as `full`
    killed = TinyModel()
    killed.fail_at = 2 * len(data) // 8 + 2 + 1  # inside epoch 3
    with pytest.raises(KeyboardInterrupt):
        train(killed, data, val, config, str(tmp_path / 'resumed'))
    resumed = TinyModel()  # a new process would start from new weights
    history2 = train(resumed, data, val, config, str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert history2['best_epoch'] == history['best_epoch']

    with pytest.raises(ValueError, match='another training config'):
        train(TinyModel(), data, val, TrainConfig(epochs=5, progress=False),
              str(tmp_path / 'resumed'))


def test_a_cpu_budget_ends_the_epoch_early_and_validates(tmp_path):
    train_set, val_set = Lines(str(tmp_path)), Lines(str(tmp_path), 'val')
    model = TinyModel()
    config = TrainConfig(epochs=20, batch_size=2, max_seconds=1e-9,
                         progress=False, threads=1)
    history = train(model, train_set, val_set, config, str(tmp_path / 'r'))
    [record] = history['epochs']
    assert model.calls == 1  # one batch, then the budget was spent
    assert record['train_cpu_seconds'] > 0 and 'val_minADE' in record
    again = TinyModel()  # rerunning a finished budgeted run trains no more
    assert train(again, train_set, val_set, config,
                 str(tmp_path / 'r'))['epochs'] == history['epochs']
    assert again.calls == 0


def test_a_finished_run_is_extended_when_only_its_limits_grow(
        tmp_path, capsys):
    data, val = Lines(str(tmp_path / 'd')), Lines(str(tmp_path / 'd'), 'val')

    def run(out, epochs, **options):
        torch.manual_seed(7)
        model = TinyModel()
        config = TrainConfig(**{'epochs': epochs, 'batch_size': 8,
                                'lr': 1e-2, 'val_k': 1, 'threads': 1,
                                'lr_step': 1, **options})
        history = train(model, data, val, config, str(tmp_path / out))
        return model, history, capsys.readouterr().err

    straight, history, err = run('straight', 3)
    assert 'epoch 1/3: loss ' in err and ', val minADE ' in err
    assert err.rstrip().endswith('done: 3 epochs')
    assert '{"epoch"' not in err  # the records go to history.json
    _, _, err = run('grown', 2)
    _, _, err = run('grown', 2)
    assert 'this run is complete: 2 epochs done; nothing to do' in err
    grown, history2, err = run('grown', 3)
    assert 'extending the run in' in err and 'epochs 2 -> 3' in err
    for a, b in zip(straight.state_dict().values(),
                    grown.state_dict().values()):
        assert torch.equal(a, b)  # as if it had been asked for 3 at once
    figures = ('epoch', 'train_loss', 'val_minADE', 'val_minFDE')
    assert [[r[k] for k in figures] for r in history2['epochs']] == \
        [[r[k] for k in figures] for r in history['epochs']]
    with pytest.raises(ValueError, match=r'\(epochs 3 -> 2\); only a '
                       r'larger epochs or max_seconds extends a run'):
        run('grown', 2)  # fewer epochs: refused
    with pytest.raises(ValueError, match='lr 0.01 -> 0.02'):
        run('grown', 4, **{'lr': 2e-2})
    run('cosine', 2, lr_schedule='cosine')
    with pytest.raises(ValueError, match=r'\(epochs 2 -> 3\); only a '
                       r'larger max_seconds extends'):
        run('cosine', 3, lr_schedule='cosine')


def test_a_budget_cut_says_where_it_stopped(tmp_path, capsys):
    data, val = Lines(str(tmp_path)), Lines(str(tmp_path), 'val')
    config = TrainConfig(epochs=20, batch_size=2, max_seconds=1e-9,
                         threads=1)
    train(TinyModel(), data, val, config, str(tmp_path / 'r'))
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith('stopped by the budget of 1e-09 training CPU '
                              's (max_seconds) in epoch 1 after 1 of ')
    train(TinyModel(), data, val, config, str(tmp_path / 'r'))
    assert capsys.readouterr().err.startswith(
        'this run is complete: its budget, max_seconds 1e-09 training CPU s,'
        ' is spent after epoch 1; nothing to do')


def test_without_a_terminal_progress_is_a_status_line(capsys):
    from metatra_pyg.engine.training_log import TrainingLog
    log = TrainingLog('epoch', 2, every=0.0)
    assert list(log.steps(range(3), 3, 'epoch 1/2')) == [0, 1, 2]
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith('epoch 1/2: 1/3 steps, ETA ')
    assert len(lines) == 3 and '\r' not in ''.join(lines)


def test_weight_decay_reaches_the_optimizer_and_shrinks_the_weights(
        tmp_path):
    data, val = Lines(str(tmp_path / 'd')), Lines(str(tmp_path / 'd'), 'val')
    norms = {}
    for decay in (0.0, 10.0):
        torch.manual_seed(0)
        model = TinyModel()
        config = TrainConfig(epochs=2, batch_size=8, lr=1e-2, val_k=1,
                             weight_decay=decay, progress=False, threads=1)
        train(model, data, val, config, str(tmp_path / str(decay)))
        last = load_checkpoint(str(tmp_path / str(decay) / 'last.pt'))
        assert last['optimizer']['param_groups'][0]['weight_decay'] == decay
        norms[decay] = sum(p.norm() for p in model.parameters())
    assert norms[10.0] < norms[0.0]
    for bad in (-1e-4, float('nan')):
        with pytest.raises(ValueError, match='weight_decay'):
            TrainConfig(weight_decay=bad)


def test_cosine_schedule_warms_up_then_decays_to_zero():
    from metatra_pyg.engine.train import lr_scheduler
    param = torch.nn.Parameter(torch.zeros(1))
    opt = torch.optim.Adam([param], lr=1.0)
    sched = lr_scheduler(opt, TrainConfig(epochs=10, lr_schedule='cosine',
                                          warmup_epochs=2))
    rates = []
    for _ in range(10):
        rates.append(opt.param_groups[0]['lr'])
        opt.step()
        sched.step()
    assert rates[0] < rates[1] < rates[2] == 1.0
    assert all(a > b for a, b in zip(rates[2:], rates[3:]))
    assert opt.param_groups[0]['lr'] == pytest.approx(0.0, abs=1e-12)
    assert lr_scheduler(opt, TrainConfig(lr_step=0)) is None
    with pytest.raises(ValueError, match='lr_schedule'):
        TrainConfig(lr_schedule='linear')


def imbalanced(train_set):
    # Domains of 54, 20, 6 and 30 scenes.
    parts = train_set.domain_indices()
    keep = [idx[:n] for idx, n in zip(parts.values(), (54, 20, 6, 30))]
    return train_set[torch.cat(keep)]


def epoch_domains(data, config, epochs):
    labels = data.domain_of_scene
    drawn = []
    for epoch in range(epochs):
        loader = epoch_loader(data, config, epoch)
        drawn.append([labels[i] for batch in loader.batch_sampler
                      for i in batch])
    return drawn


def test_domain_balanced_sampling_draws_every_domain_equally(crowds):
    data = imbalanced(crowds[0])
    sizes = {d: len(i) for d, i in data.domain_indices().items()}
    proportional = TrainConfig(batch_size=8)
    balanced = TrainConfig(batch_size=8, sampling='domain_balanced')

    # Today's epochs: a shuffled pass, each domain exactly by its size.
    for epoch, drawn in enumerate(epoch_domains(data, proportional, 3)):
        assert Counter(drawn) == sizes
        shuffle = torch.Generator().manual_seed(epoch)
        reference = DataLoader(data, batch_size=8, shuffle=True,
                               generator=shuffle)
        assert list(reference.batch_sampler) == list(epoch_loader(
            data, proportional, epoch).batch_sampler)

    # Balanced: as many scenes and batches per epoch, each domain 1/4.
    epochs = epoch_domains(data, balanced, 200)
    assert all(len(drawn) == len(data) for drawn in epochs)
    assert len(epoch_loader(data, balanced, 0)) == len(
        epoch_loader(data, proportional, 0))
    counts = Counter(d for drawn in epochs for d in drawn)
    total = sum(counts.values())
    for domain in sizes:
        assert counts[domain] / total == pytest.approx(0.25, abs=0.01)
    proportional_counts = Counter(
        d for drawn in epoch_domains(data, proportional, 200) for d in drawn)
    assert proportional_counts['erratic'] / total == pytest.approx(6 / 110)

    # Seeded per epoch (so resuming is exact) and by the run seed.
    assert epoch_domains(data, balanced, 2) == epochs[:2]
    indices = [list(epoch_loader(data, c, 0).batch_sampler)
               for c in (balanced, TrainConfig(batch_size=8, seed=1,
                                               sampling='domain_balanced'))]
    assert indices[0] != indices[1]
    assert domain_weights(data).sum() == pytest.approx(1.0)

    # Groups count as one domain: corridor + erratic together 1/3.
    grouped = TrainConfig(batch_size=8, sampling='domain_balanced',
                          domain_groups={'erratic': 'corridor'})
    counts = Counter(d for drawn in epoch_domains(data, grouped, 200)
                     for d in drawn)
    assert (counts['corridor'] + counts['erratic']) / total == \
        pytest.approx(1 / 3, abs=0.01)
    assert counts['dense_slow'] / total == pytest.approx(1 / 3, abs=0.01)

    with pytest.raises(ValueError, match='sampling'):
        TrainConfig(sampling='balanced')
    with pytest.raises(ValueError, match='domain_groups only'):
        TrainConfig(domain_groups='merged')
    with pytest.raises(ValueError, match='preset'):
        TrainConfig(sampling='domain_balanced', domain_groups='scenes')


def tiny_lstm():
    return Killable(['pedestrian'], obs_len=4, pred_len=3,
                    hidden_channels=8, latent_dim=3)


def test_domain_balanced_training_resumes_exactly(crowds, tmp_path):
    train_set, val_set, _ = crowds
    config = TrainConfig(epochs=3, batch_size=32, val_k=1, progress=False,
                         threads=1, sampling='domain_balanced', lr_step=1)
    torch.manual_seed(5)
    full = tiny_lstm()
    train(full, train_set, val_set, config, str(tmp_path / 'full'))
    stored = load_checkpoint(str(tmp_path / 'full' / 'last.pt'))
    assert stored['train_config']['sampling'] == 'domain_balanced'

    torch.manual_seed(5)
    killed = tiny_lstm()
    killed.fail_at = len(epoch_loader(train_set, config, 0)) + 2  # epoch 2
    with pytest.raises(KeyboardInterrupt):
        train(killed, train_set, val_set, config, str(tmp_path / 'resumed'))
    resumed = tiny_lstm()
    train(resumed, train_set, val_set, config, str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)


def test_options_at_their_defaults_are_not_stored():
    stored = stored_config(TrainConfig(), LATE_FIELDS)
    assert not set(LATE_FIELDS) & set(stored)  # checkpoints as before
    assert stored == {k: v for k, v in asdict(TrainConfig()).items()
                      if k not in LATE_FIELDS}
    config = TrainConfig(sampling='domain_balanced', domain_groups='merged',
                         data_shards=2)
    assert stored_config(config, LATE_FIELDS) == asdict(config)


# -- data shards and data-parallel ERM ---------------------------------------
def test_sharded_gradients_are_the_batch_gradient(crowds):
    # Shards of unequal agent counts: weighting each shard's mean loss by
    # its agents gives the gradient of the batch's mean over agents; the
    # plain mean of the shard losses would not.
    from torch_geometric.data import Batch
    parts = crowds[0].domain_indices().values()
    scenes = [crowds[0][int(i)] for idx in parts for i in idx[:2]][:7]
    assert len({sum(map(num_agents, scenes[s::2])) for s in range(2)}) == 2
    torch.manual_seed(0)
    model = TinyModel().eval()  # no dropout: deterministic
    loss = model.loss(Batch.from_data_list(scenes))
    loss.backward()
    loss = float(loss.detach())
    full = [p.grad.clone() for p in model.parameters()]
    for num_shards in (2, 3):
        model.zero_grad()
        value = sharded_backward(model, scenes, DataShards(num_shards),
                                 (0, 0, 0), torch.device('cpu'))
        assert value == pytest.approx(loss, abs=1e-6)
        for p, g in zip(model.parameters(), full):
            assert torch.allclose(p.grad, g, atol=1e-6)
    with torch.no_grad():
        shard_losses = [float(model.loss(Batch.from_data_list(
            scenes[s::2]))) for s in range(2)]
    assert abs(sum(shard_losses) / 2 - loss) > 1e-4


def test_data_shards_must_cover_the_processes():
    with pytest.raises(ValueError, match='data_shards must be an integer'):
        TrainConfig(data_shards=0)
    with pytest.raises(RuntimeError, match='not initialised'):
        DistributedShards(2)
    with pytest.raises(ValueError, match='data_shards=1'):
        train(TinyModel(), [], [], TrainConfig(progress=False),
              'unused', shards=DataShards(2))


SHARDED = dict(epochs=2, batch_size=6, lr=1e-2, data_shards=2, val_k=2,
               threads=1, progress=False)


def tiny_lstm_cvae(cls=None):
    from metatra_pyg.models.lstm_cvae import LSTMCVAE
    torch.manual_seed(0)
    return (cls or LSTMCVAE)(['pedestrian'], obs_len=4, pred_len=3,
                             hidden_channels=8, latent_dim=3)


def small_splits(crowds):
    return crowds[0][:18], crowds[1][:12]


def data_parallel_worker(rank, root, kwargs, out_dir):
    from metatra_pyg.datasets import SyntheticCrowds
    splits = SyntheticCrowds.leave_one_domain_out('plaza', root, **kwargs)
    shards = DistributedShards(2)
    assert list(shards.shards) == [rank]
    model = tiny_lstm_cvae()
    if rank == 1:  # rank 0's weights reach every process
        torch.nn.init.constant_(next(model.parameters()), 7.0)
    history = train(model, *small_splits(splits), TrainConfig(**SHARDED),
                    out_dir, shards=shards)
    return {'state': model.state_dict(), 'history': history}


@pytest.mark.slow
def test_two_processes_train_as_one_and_resume_from_rank_0(
        crowds, crowds_root, crowds_kwargs, tmp_path):
    train_set, val_set = small_splits(crowds)
    config = TrainConfig(**SHARDED)
    single = tiny_lstm_cvae()
    history = train(single, train_set, val_set, config, str(tmp_path / 'one'))
    # A single-process run killed in epoch 2 is resumed by two processes.
    killed = tiny_lstm_cvae(Killable)
    killed.fail_at = 2 * 3 + 1  # the first shard of epoch 2
    with pytest.raises(KeyboardInterrupt):
        train(killed, train_set, val_set, config, str(tmp_path / 'two'))
    results = run_gloo(data_parallel_worker, 2, tmp_path, crowds_root,
                       crowds_kwargs, str(tmp_path / 'two'))
    for result in results:
        for name, value in single.state_dict().items():
            assert torch.allclose(result['state'][name], value,
                                  atol=1e-6), name
        assert result['history']['best_epoch'] == history['best_epoch']
    for name, value in load_checkpoint(str(tmp_path / 'two' / 'last.pt'))[
            'state_dict'].items():
        assert torch.allclose(value, single.state_dict()[name], atol=1e-6)


def test_sharded_training_in_one_process_resumes_exactly(crowds, tmp_path):
    train_set, val_set = small_splits(crowds)
    config = TrainConfig(**SHARDED)
    full = tiny_lstm_cvae()
    train(full, train_set, val_set, config, str(tmp_path / 'full'))
    killed = tiny_lstm_cvae(Killable)
    killed.fail_at = 2 * 3 + 2  # inside epoch 2
    with pytest.raises(KeyboardInterrupt):
        train(killed, train_set, val_set, config, str(tmp_path / 'resumed'))
    resumed = tiny_lstm_cvae()
    train(resumed, train_set, val_set, config, str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)
    # One shard per step is another run (its own seeds), not the same one.
    plain = tiny_lstm_cvae()
    plain_config = TrainConfig(**{**SHARDED, 'data_shards': 1})
    train(plain, train_set, val_set, plain_config, str(tmp_path / 'plain'))
    assert not torch.equal(next(plain.parameters()),
                           next(full.parameters()))


def test_train_takes_a_device(tmp_path):
    data = Lines(str(tmp_path / 'd'))
    val = Lines(str(tmp_path / 'd'), 'val')
    config = TrainConfig(epochs=1, batch_size=8, val_k=1, progress=False,
                         threads=1)
    torch.manual_seed(1)
    a = TinyModel()
    train(a, data, val, config, str(tmp_path / 'a'), device='cpu')
    torch.manual_seed(1)
    b = TinyModel()
    train(b, data, val, config, str(tmp_path / 'b'))
    assert torch.equal(next(a.parameters()), next(b.parameters()))
    with pytest.raises(ValueError, match="device 'tpu'"):
        train(TinyModel(), data, val, config, str(tmp_path / 'c'),
              device='tpu')
