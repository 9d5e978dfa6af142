from dataclasses import asdict, replace

import pytest
import torch

from metatra_pyg.engine.checkpoint import load_checkpoint
from metatra_pyg.engine.work_groups import PathGroup
from metatra_pyg.meta import (LatentModel, MetaOptimizer, MGTPConfig,
                              adam_step, functional_loss, gradient,
                              learning_rates, lookahead_step, meta_gradient,
                              outer_step_limit, run_path, scenes_drawn,
                              serial_update, spt_step, train_mgtp)
from metatra_pyg.meta.config import LATE_FIELDS
from metatra_pyg.engine.train import stored_config
from metatra_pyg.meta.tasks import DomainTaskSampler
from metatra_pyg.models.lstm_cvae import LSTMCVAE

from killable import Killable
from metatra_pyg.models.metatra import MetaTra

SMALL = dict(paths=2, serial_steps=2, batch_size=4, threads=1,
             progress=False, val_k=2)


class SmoothNet(torch.nn.Module):
    # A float64 MLP with a squared loss: smooth, no latents, no noise.
    def __init__(self):
        super().__init__()
        self.config = {}
        self.net = torch.nn.Sequential(torch.nn.Linear(16, 5),
                                       torch.nn.Tanh(),
                                       torch.nn.Linear(5, 6)).double()

    def forward(self, x):
        return self.net(x.double().flatten(1)).view(-1, 3, 2)

    def loss(self, batch):
        s = batch['pedestrian']
        return ((self(s.x) - s.y.double())**2).mean()

    def sample(self, batch, k, generator=None):
        pred = self(batch['pedestrian'].x).float()
        return {'pedestrian': pred.expand(k, -1, -1, -1)}


def tiny_lstm(cls=LSTMCVAE):
    return cls(['pedestrian'], obs_len=4, pred_len=3, hidden_channels=8,
               latent_dim=3)


def a_task(crowds, seed=0):
    sampler = DomainTaskSampler(crowds[0], batch_size=3)
    return sampler.sample(1, torch.Generator().manual_seed(seed))


@pytest.mark.slow
def test_second_order_gradient_matches_finite_differences(crowds):
    torch.manual_seed(0)
    model, task, lam = SmoothNet(), a_task(crowds), 0.5
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    names = list(params)
    sizes = [params[n].numel() for n in names]
    shapes = [params[n].shape for n in names]

    def objective(flat):
        theta = {n: t.view(s).requires_grad_() for n, t, s in
                 zip(names, flat.split(sizes), shapes)}
        loss_s = functional_loss(model, theta, SmoothNet.loss,
                                 task.meta_train)
        grads = torch.autograd.grad(loss_s, list(theta.values()))
        adapted = {n: theta[n] - lam * g for n, g in zip(names, grads)}
        loss_t = functional_loss(model, adapted, SmoothNet.loss,
                                 task.meta_test)
        return float((loss_s + loss_t).detach())

    flat = torch.cat([p.detach().reshape(-1) for p in params.values()])
    eps, numeric = 1e-6, torch.zeros_like(flat)
    for i in range(flat.numel()):
        step = torch.zeros_like(flat)
        step[i] = eps
        numeric[i] = (objective(flat + step) - objective(flat - step)) / (
            2 * eps)

    def flat_grad(first_order):
        grads, _, _ = meta_gradient(model, params, task, lam, first_order)
        return torch.cat([grads[n].reshape(-1) for n in names])

    second = flat_grad(first_order=False)
    assert torch.allclose(second, numeric, rtol=1e-5, atol=1e-8)
    # The first-order variant misses a clearly measurable term.
    assert (flat_grad(first_order=True) - numeric).abs().max() > 1e-3


def test_plain_outer_step_is_the_papers_rule(crowds):
    torch.manual_seed(0)
    model = tiny_lstm()
    config = MGTPConfig(outer_lr=0.3, **SMALL)
    sampler = DomainTaskSampler(crowds[0], config.batch_size)
    theta = {n: p.detach().clone() for n, p in model.named_parameters()}
    ends = [run_path(model, theta, sampler, config, 5, c)[0]
            for c in range(config.paths)]
    losses = spt_step(model, sampler, config, 5,
                      MetaOptimizer(model, config))
    for name, p in model.named_parameters():
        mean = sum(end[name] for end in ends) / config.paths
        expected = theta[name] + 0.3 * (mean - theta[name])
        assert torch.allclose(p.detach(), expected, atol=1e-7)
    assert set(losses) == {'meta_train_loss', 'meta_test_loss'}


def test_adam_outer_step_moves_more_than_the_plain_rule(crowds):
    sampler = DomainTaskSampler(crowds[0], 4)
    moved = {}
    for mode in ('plain', 'adam'):
        torch.manual_seed(0)
        model = tiny_lstm()
        start = [p.detach().clone() for p in model.parameters()]
        config = MGTPConfig(outer_optimizer=mode, **SMALL)
        spt_step(model, sampler, config, 0, MetaOptimizer(model, config))
        moved[mode] = max(float((p.detach() - s).abs().max())
                          for p, s in zip(model.parameters(), start))
    assert moved['plain'] < 1e-4 < moved['adam'] <= 1.01e-3


def test_adam_step_is_torchs_adam():
    torch.manual_seed(0)
    weight = torch.randn(4, 3, requires_grad=True)
    reference = torch.optim.Adam([weight], lr=0.01)
    params = {'w': weight.detach().clone()}
    moments = {'exp_avg.w': torch.zeros(4, 3),
               'exp_avg_sq.w': torch.zeros(4, 3)}
    for step in range(1, 4):
        grad = torch.randn(4, 3)
        weight.grad = grad.clone()
        reference.step()
        params, moments = adam_step(params, {'w': grad}, moments, step, 0.01)
        assert torch.allclose(params['w'], weight.detach(), atol=1e-7)


@pytest.mark.slow
def test_serial_adam_paths_share_and_average_their_moments(crowds):
    torch.manual_seed(0)
    model = tiny_lstm()
    config = MGTPConfig(serial_optimizer='adam', outer_lr=1.0, **SMALL)
    sampler = DomainTaskSampler(crowds[0], config.batch_size)
    optimizer = MetaOptimizer(model, config)
    spt_step(model, sampler, config, 0, optimizer)  # non-zero moments
    assert optimizer.adam_steps == config.serial_steps
    theta = {n: p.detach().clone() for n, p in model.named_parameters()}
    start = dict(optimizer.moments)
    runs = [run_path(model, theta, sampler, config, 1, c, start,
                     optimizer.adam_steps) for c in range(config.paths)]
    spt_step(model, sampler, config, 1, optimizer)
    for name, p in model.named_parameters():  # kappa = 1: the mean end
        mean = sum(r[0][name] for r in runs) / config.paths
        assert torch.allclose(p.detach(), mean, atol=1e-7)
    for key, value in optimizer.moments.items():
        mean = sum(r[1][key] for r in runs) / config.paths
        assert torch.allclose(value, mean, atol=1e-9)
        assert not torch.equal(value, start[key])
    assert optimizer.adam_steps == 2 * config.serial_steps


@pytest.mark.slow
def test_metatra_plugs_in_with_metamix(crowds):
    torch.manual_seed(0)
    model = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                    hidden_channels=8, latent_dim=3, heads=2, num_layers=1)
    assert isinstance(model, LatentModel)
    params = dict(model.named_parameters())
    grads, _, _ = meta_gradient(model, params, a_task(crowds), 0.0015,
                                metamix='paper')
    assert all(g.abs().sum() > 0 for g in grads.values())  # reaches all
    start = [p.detach().clone() for p in model.parameters()]
    config = MGTPConfig(outer_optimizer='adam', **SMALL)
    losses = spt_step(model, DomainTaskSampler(crowds[0], 4), config, 0,
                      MetaOptimizer(model, config))
    assert all(torch.isfinite(torch.tensor(v)) for v in losses.values())
    assert any(not torch.equal(p, s)
               for p, s in zip(model.parameters(), start))


@pytest.mark.parametrize('mode', ['paper', 'convex'])
def test_mode_decoder_metatra_plugs_in_with_feature_metamix(crowds, mode):
    # (The latent path would fail: the mode decoder has no posterior.)
    torch.manual_seed(0)
    model = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                    hidden_channels=8, heads=2, num_layers=1,
                    decoder='modes', num_modes=4)
    params = dict(model.named_parameters())
    results = []
    for _ in range(2):  # second order, and deterministic under a seed
        torch.manual_seed(1)
        results.append(meta_gradient(model, params, a_task(crowds), 0.0015,
                                     metamix=mode))
    (grads, train_loss, test_loss), (again, _, test_again) = results
    assert grads.keys() == params.keys()
    assert all(torch.isfinite(g).all() and g.abs().sum() > 0
               for g in grads.values())  # reaches all, finite
    assert torch.equal(test_loss, test_again)
    assert all(torch.equal(grads[n], again[n]) for n in grads)
    torch.manual_seed(1)
    _, _, unmixed = meta_gradient(model, params, a_task(crowds), 0.0015)
    assert not torch.equal(test_loss, unmixed)  # the mix changes L_T
    start = [p.detach().clone() for p in model.parameters()]
    config = MGTPConfig(outer_optimizer='adam', metamix=mode, **SMALL)
    losses = spt_step(model, DomainTaskSampler(crowds[0], 4), config, 0,
                      MetaOptimizer(model, config))
    assert all(torch.isfinite(torch.tensor(v)) for v in losses.values())
    assert any(not torch.equal(p, s)
               for p, s in zip(model.parameters(), start))


def test_metamix_refuses_the_flow_decoder(crowds, tmp_path):
    torch.manual_seed(0)
    flow = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                   hidden_channels=8, heads=2, num_layers=1, decoder='flow')
    with pytest.raises(TypeError, match='metamix_space=None'):
        train_mgtp(flow, crowds[0], crowds[1],
                   MGTPConfig(outer_steps=1, **SMALL), str(tmp_path))
    with pytest.raises(TypeError, match='feature hooks'):
        meta_gradient(flow, dict(flow.named_parameters()), a_task(crowds),
                      0.0015, metamix='paper')


def test_metamix_needs_the_latent_hooks(crowds, tmp_path):
    assert not isinstance(SmoothNet(), LatentModel)
    with pytest.raises(TypeError, match='latent hooks'):
        train_mgtp(SmoothNet(), crowds[0], crowds[1],
                   MGTPConfig(outer_steps=1, **SMALL), str(tmp_path))


def test_config_is_validated():
    with pytest.raises(ValueError, match='outer_optimizer'):
        MGTPConfig(outer_optimizer='sgd')
    with pytest.raises(ValueError, match='metamix'):
        MGTPConfig(metamix='mixup')
    with pytest.raises(ValueError, match='paths'):
        MGTPConfig(paths=0)
    with pytest.raises(ValueError, match='serial_optimizer'):
        MGTPConfig(serial_optimizer='rmsprop')


def test_a_cpu_budget_ends_training_with_a_validated_step(crowds, tmp_path):
    train_set, val_set, _ = crowds
    config = MGTPConfig(outer_steps=50, val_every=10, metamix='off',
                        max_seconds=1e-9, **SMALL)
    history = train_mgtp(tiny_lstm(), train_set, val_set, config,
                         str(tmp_path))
    [record] = history['steps']  # the budget ran out in the first step
    assert record['train_cpu_seconds'] > 0 and 'val_minADE' in record
    assert history['best_step'] == 1
    rerun = train_mgtp(tiny_lstm(), train_set, val_set, config,
                       str(tmp_path))  # a finished budgeted run
    assert rerun['steps'] == history['steps']


def test_an_epochs_budget_stops_after_that_many_passes(crowds, tmp_path):
    config = MGTPConfig(paths=2, serial_steps=2, batch_size=5, epochs=1.5)
    # 40 scenes per outer step: 1.5 passes over 100 scenes need 4 steps
    assert outer_step_limit(config, 100) == 4
    assert outer_step_limit(config, 80) == 3
    assert outer_step_limit(MGTPConfig(epochs=0.0, outer_steps=7), 100) == 7
    assert outer_step_limit(MGTPConfig(epochs=1e6, outer_steps=7), 100) == 7
    with pytest.raises(ValueError, match='epochs'):
        MGTPConfig(epochs=-1.0)
    train_set, val_set, _ = crowds
    config = MGTPConfig(outer_steps=50, val_every=10, metamix='off',
                        epochs=0.5, **SMALL)
    history = train_mgtp(tiny_lstm(), train_set, val_set, config,
                         str(tmp_path))
    steps = outer_step_limit(config, len(train_set))
    assert 1 <= steps < 50 and len(history['steps']) == steps
    assert scenes_drawn(config, steps) >= 0.5 * len(train_set) > \
        scenes_drawn(config, steps - 1)
    assert 'val_minADE' in history['steps'][-1]  # the last step validates


class DomainGuard(LSTMCVAE):
    # Fails as soon as a window of `forbidden` is trained on or scored.
    forbidden = None
    seen = {'loss': 0, 'sample': 0}

    def check(self, batch, stage):
        assert self.forbidden not in set(batch.domain), \
            f'a {self.forbidden!r} window reached {stage}'
        self.seen[stage] += 1

    def posterior(self, batch):
        self.check(batch, 'loss')
        return super().posterior(batch)

    def sample(self, batch, k=20, generator=None):
        self.check(batch, 'sample')
        return super().sample(batch, k, generator)


def test_the_target_domain_never_reaches_training_or_selection(crowds,
                                                               tmp_path):
    train_set, val_set, test_set = crowds
    DomainGuard.forbidden = test_set.domains[0]
    DomainGuard.seen = {'loss': 0, 'sample': 0}
    config = MGTPConfig(outer_steps=2, val_every=1, **SMALL)
    train_mgtp(tiny_lstm(DomainGuard), train_set, val_set, config,
               str(tmp_path / 'clean'))
    assert DomainGuard.seen['loss'] > 0 and DomainGuard.seen['sample'] > 0
    # The guard does fire when the target is used for selection.
    with pytest.raises(AssertionError, match='reached sample'):
        train_mgtp(tiny_lstm(DomainGuard), train_set, test_set, config,
                   str(tmp_path / 'leaky'))


@pytest.mark.parametrize('serial', ['sgd', 'adam'])
def test_train_mgtp_selects_on_val_and_resumes_exactly(crowds, tmp_path,
                                                       serial):
    train_set, val_set, _ = crowds
    config = MGTPConfig(outer_steps=4, val_every=2, outer_optimizer='adam',
                        serial_optimizer=serial, metamix='off', **SMALL)
    torch.manual_seed(3)
    full = tiny_lstm(Killable)
    history = train_mgtp(full, train_set, val_set, config,
                         str(tmp_path / 'full'))
    assert [r['step'] for r in history['steps']] == [1, 2, 3, 4]
    assert ['val_minADE' in r for r in history['steps']] == [
        False, True, False, True]
    best = load_checkpoint(str(tmp_path / 'full' / 'best.pt'))
    assert best['outer_step'] + 1 == history['best_step']

    torch.manual_seed(3)  # the same initial weights as `full`
    killed = tiny_lstm(Killable)
    calls_per_step = 2 * config.paths * config.serial_steps
    killed.fail_at = 2 * calls_per_step + 3  # inside outer step 3
    with pytest.raises(KeyboardInterrupt):
        train_mgtp(killed, train_set, val_set, config,
                   str(tmp_path / 'resumed'))
    resumed = tiny_lstm(Killable)  # a new process starts from new weights
    history2 = train_mgtp(resumed, train_set, val_set, config,
                          str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert history2['best_step'] == history['best_step']
    assert len(history2['steps']) == 4

    with pytest.raises(ValueError, match='another training config'):
        train_mgtp(tiny_lstm(), train_set, val_set,
                   MGTPConfig(outer_steps=5, **SMALL),
                   str(tmp_path / 'resumed'))
    with pytest.raises(ValueError, match='does not run'):
        train_mgtp(tiny_lstm(), train_set, val_set, config,
                   str(tmp_path / 'other'), paths=PathGroup(3))


def flat(tensors):
    return torch.cat([t.detach().reshape(-1) for t in tensors.values()])


def clipped_copies(params, grads, clip):
    # ERM's side: parameter copies holding `grads` clipped by
    # torch.nn.utils.clip_grad_norm_, ready for a torch optimizer step.
    copies = [torch.nn.Parameter(p.detach().clone()) for p in
              params.values()]
    for c, g in zip(copies, grads.values()):
        c.grad = g.clone()
    torch.nn.utils.clip_grad_norm_(copies, clip)
    return copies


@pytest.mark.parametrize('clip', [0.05, 1e6])
def test_grad_clip_bounds_the_serial_update_like_erm(crowds, clip):
    torch.manual_seed(0)
    model, task = SmoothNet(), a_task(crowds)
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    config = MGTPConfig(inner_lr=0.1, grad_clip=clip, metamix='off',
                        **SMALL)
    grads, _, _ = meta_gradient(model, params, task, config.inner_lr)
    norm = float(flat(grads).norm())
    assert norm > 0.05  # the small bound does clip
    new, _, _, _ = serial_update(model, params, task, config)
    step = flat(new) - flat(params)
    assert float(step.norm()) <= config.inner_lr * clip * (1 + 1e-6)
    # ERM's rule: torch.nn.utils.clip_grad_norm_ on the same gradient.
    copies = clipped_copies(params, grads, clip)
    clipped = torch.cat([c.grad.reshape(-1) for c in copies])
    assert torch.allclose(step, -config.inner_lr * clipped, rtol=1e-9,
                          atol=1e-15)
    expected = config.inner_lr * min(norm, clip)
    assert float(step.norm()) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize('serial_optimizer', ['sgd', 'adam'])
def test_weight_decay_of_the_serial_update_is_torchs(crowds,
                                                     serial_optimizer):
    # The serial update with weight decay w is the torch optimizer's step
    # (SGD or Adam, weight_decay=w) on the same clipped meta-gradient.
    torch.manual_seed(0)
    model, task = SmoothNet(), a_task(crowds)
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    config = MGTPConfig(inner_lr=0.1, grad_clip=0.05, weight_decay=0.3,
                        serial_optimizer=serial_optimizer, metamix='off',
                        **SMALL)
    moments = {f'{k}.{n}': torch.zeros_like(p) for n, p in params.items()
               for k in ('exp_avg', 'exp_avg_sq')}
    grads, _, _ = meta_gradient(model, params, task, config.inner_lr)
    new, _, _, _ = serial_update(model, params, task, config, moments)
    copies = clipped_copies(params, grads, config.grad_clip)
    cls = torch.optim.SGD if serial_optimizer == 'sgd' else torch.optim.Adam
    cls(copies, lr=config.inner_lr, weight_decay=config.weight_decay).step()
    assert torch.allclose(flat(new), torch.cat([c.detach().reshape(-1)
                                                for c in copies]),
                          atol=1e-7)
    plain, _, _, _ = serial_update(
        model, params, task, replace(config, weight_decay=0.0),
        moments)
    assert not torch.allclose(flat(new), flat(plain), atol=1e-4)


def test_learning_rate_schedule_is_erms_step_schedule_in_mgtp_epochs():
    # 2 paths x 2 serial steps x 2 tasks x 5 scenes = 40 scenes per outer
    # step; with N = 100 scenes an MGTP epoch is 2.5 outer steps.
    config = MGTPConfig(paths=2, serial_steps=2, batch_size=5, inner_lr=0.1,
                        outer_lr=0.8, lr_step=2, lr_gamma=0.5,
                        lr_decay='both')
    assert [scenes_drawn(config, t) for t in (0, 1, 5)] == [0, 40, 200]
    param = torch.nn.Parameter(torch.zeros(1))
    erm = torch.optim.SGD([param], lr=1.0)
    schedule = torch.optim.lr_scheduler.StepLR(erm, 2, 0.5)
    epoch = 0
    for t in range(26):
        while epoch < scenes_drawn(config, t) // 100:  # ERM epochs so far
            erm.step()
            schedule.step()
            epoch += 1
        factor = erm.param_groups[0]['lr']
        serial, outer = learning_rates(config, t, 100)
        assert serial == pytest.approx(0.1 * factor)
        assert outer == pytest.approx(0.8 * factor)
    # After 5 outer steps (200 scenes, 2 epochs) the first decay, after 10
    # (4 epochs) the second.
    assert [learning_rates(config, t, 100)[0] for t in (4, 5, 9, 10)] == \
        pytest.approx([0.1, 0.05, 0.05, 0.025])
    serial_only = MGTPConfig(**{**asdict(config), 'lr_decay': 'serial'})
    assert learning_rates(serial_only, 10, 100) == pytest.approx(
        (0.025, 0.8))
    outer_only = MGTPConfig(**{**asdict(config), 'lr_decay': 'outer'})
    assert learning_rates(outer_only, 10, 100) == pytest.approx((0.1, 0.2))
    off = MGTPConfig(inner_lr=0.1, outer_lr=0.8)
    assert learning_rates(off, 10 ** 6, 100) == (0.1, 0.8)


def test_spt_step_uses_the_scheduled_rates(crowds):
    torch.manual_seed(0)
    model = tiny_lstm()
    config = MGTPConfig(outer_lr=0.5, lr_step=1, lr_gamma=0.5,
                        lr_decay='both', metamix='off', **SMALL)
    sampler = DomainTaskSampler(crowds[0], config.batch_size)
    step = 13  # 13 * 32 = 416 scenes = 2 epochs of the 207 scenes
    serial, outer = learning_rates(config, step, len(crowds[0]))
    assert (serial, outer) == pytest.approx((config.inner_lr / 4, 0.125))
    theta = {n: p.detach().clone() for n, p in model.named_parameters()}
    ends = [run_path(model, theta, sampler, config, step, c,
                     serial_lr=serial)[0] for c in range(config.paths)]
    unscheduled = run_path(model, theta, sampler, config, step, 0)[0]
    assert any(not torch.allclose(ends[0][n], unscheduled[n])
               for n in theta)
    optimizer = MetaOptimizer(model, config)
    record = spt_step(model, sampler, config, step, optimizer)
    assert record['serial_lr'] == serial and record['outer_lr'] == outer
    assert optimizer.outer.param_groups[0]['lr'] == outer
    for name, p in model.named_parameters():
        mean = sum(end[name] for end in ends) / config.paths
        expected = theta[name] + outer * (mean - theta[name])
        assert torch.allclose(p.detach(), expected, atol=1e-7)


def test_keep_variety_reaches_the_meta_test_loss(crowds, monkeypatch):
    torch.manual_seed(0)
    model = MetaTra(*crowds[0].schema.metadata(), obs_len=4, pred_len=3,
                    hidden_channels=8, latent_dim=3, heads=2, num_layers=1,
                    variety_k=3)
    params = dict(model.named_parameters())
    losses = {}
    for keep in (False, True):
        torch.manual_seed(1)
        _, train_loss, losses[keep] = meta_gradient(
            model, params, a_task(crowds), 0.0015, metamix='paper',
            keep_variety=keep)
    assert losses[True] > losses[False]
    config = MGTPConfig(metamix_keep_variety=True, **SMALL)
    seen = []
    original = gradient.metamix_loss

    def spy(*args):
        seen.append(args[-1])
        return original(*args)

    monkeypatch.setattr(gradient, 'metamix_loss', spy)
    serial_update(model, {n: p.detach().clone().requires_grad_()
                          for n, p in params.items()}, a_task(crowds),
                  config)
    assert seen == [True]


def test_new_options_are_validated_and_stored_only_when_set():
    for bad in (dict(lr_decay='inner'), dict(lr_step=-1),
                dict(weight_decay=-1e-4), dict(weight_decay=float('nan')),
                dict(lr_gamma=0.0), dict(task_sampling='uniform'),
                dict(domain_groups='scenes'),
                dict(domain_groups={'zara3': 3}), dict(serial_lr=-0.1),
                dict(lookahead='adam')):
        with pytest.raises(ValueError):
            MGTPConfig(**bad)
    stored = stored_config(MGTPConfig(), LATE_FIELDS)
    assert not set(LATE_FIELDS) & set(stored)
    config = MGTPConfig(task_sampling='proportional', lr_step=2,
                        domain_groups='merged', metamix_keep_variety=True)
    assert set(LATE_FIELDS) - set(stored_config(config, LATE_FIELDS)) == {
        'lr_gamma', 'lr_decay', 'epochs', 'weight_decay', 'lookahead',
        'serial_lr'}


def test_resume_with_the_parity_options_is_exact(crowds, tmp_path):
    train_set, val_set, _ = crowds
    parts = train_set.domain_indices()
    small = train_set[torch.cat([idx[:12] for idx in parts.values()])]
    # 32 scenes per outer step, an MGTP epoch is 48: the rates decay
    # before outer steps 3 and 4.
    config = MGTPConfig(outer_steps=4, val_every=2, outer_optimizer='adam',
                        serial_optimizer='adam', metamix='off',
                        grad_clip=0.5, lr_step=1, lr_decay='both',
                        task_sampling='proportional',
                        domain_groups={'erratic': 'corridor'}, **SMALL)
    torch.manual_seed(3)
    full = tiny_lstm(Killable)
    history = train_mgtp(full, small, val_set, config,
                         str(tmp_path / 'full'))
    rates = [r['serial_lr'] / config.inner_lr for r in history['steps']]
    assert rates == pytest.approx([1, 1, 0.5, 0.25])
    stored = load_checkpoint(str(tmp_path / 'full' / 'last.pt'))
    assert stored['mgtp_config']['task_sampling'] == 'proportional'

    torch.manual_seed(3)
    killed = tiny_lstm(Killable)
    killed.fail_at = 2 * (2 * config.paths * config.serial_steps) + 3
    with pytest.raises(KeyboardInterrupt):
        train_mgtp(killed, small, val_set, config, str(tmp_path / 'resumed'))
    resumed = tiny_lstm(Killable)
    history2 = train_mgtp(resumed, small, val_set, config,
                          str(tmp_path / 'resumed'))
    for a, b in zip(full.state_dict().values(),
                    resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert history2['steps'][-1]['serial_lr'] == \
        history['steps'][-1]['serial_lr']


def test_lookahead_steps():
    params = {'a': torch.tensor([1.0, 2.0]), 'b': torch.tensor([[3.0]])}
    grads = [torch.tensor([3.0, 0.0]), torch.tensor([[4.0]])]
    sgd = lookahead_step(params, grads, 0.1)
    assert torch.equal(sgd['a'], torch.tensor([1.0, 2.0]) - 0.1 * grads[0])
    normed = lookahead_step(params, grads, 0.1, 'normalized')
    step = torch.cat([(params[n] - normed[n]).flatten() for n in params])
    # Length lambda * sqrt(P) (P = 3) along the gradient (norm 5).
    assert float(step.norm()) == pytest.approx(0.1 * 3 ** 0.5)
    assert torch.allclose(step, 0.1 * 3 ** 0.5 * torch.tensor(
        [3.0, 0.0, 4.0]) / 5)
    with pytest.raises(ValueError, match='unknown lookahead'):
        lookahead_step(params, grads, 0.1, 'adam')
    with pytest.raises(ValueError, match='unknown lookahead'):
        MGTPConfig(lookahead='adam')


def test_normalized_lookahead_is_differentiable_twice(crowds):
    torch.manual_seed(0)
    model, task = SmoothNet(), a_task(crowds)
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    grads, _, test_loss = meta_gradient(model, params, task, 0.05,
                                        lookahead='normalized')
    first, _, _ = meta_gradient(model, params, task, 0.05, True,
                                lookahead='normalized')
    assert torch.isfinite(flat(grads)).all()
    assert not torch.allclose(flat(grads), flat(first))
    config = MGTPConfig(lookahead='normalized', metamix='off', **SMALL)
    assert stored_config(config, LATE_FIELDS)['lookahead'] == 'normalized'
    assert 'lookahead' not in stored_config(replace(config, lookahead='sgd'),
                                            LATE_FIELDS)


def test_serial_lr_decouples_the_serial_step_from_the_lookahead(crowds):
    torch.manual_seed(0)
    model, task = SmoothNet(), a_task(crowds)
    params = {n: p.detach().clone().requires_grad_()
              for n, p in model.named_parameters()}
    config = MGTPConfig(inner_lr=0.5, serial_lr=0.01, metamix='off',
                        **SMALL)
    grads, _, _ = meta_gradient(model, params, task, 0.5)
    new, _, _, _ = serial_update(model, params, task, config)
    assert torch.allclose(flat(new), flat(params) - 0.01 * flat(grads))
    assert learning_rates(config, 0, 10) == (0.01, config.outer_lr)
    assert learning_rates(replace(config, serial_lr=0.0), 0, 10)[0] == 0.5
