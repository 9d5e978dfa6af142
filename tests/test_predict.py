import numpy as np
import pytest
import torch

from metatra_pyg.engine.checkpoint import model_entry, save_checkpoint
from metatra_pyg.data import SceneSchema, TrackFormatError
from metatra_pyg.datasets.synthetic import SCHEMA, SyntheticCrowds
from metatra_pyg.models import MetaTra, Prediction
from metatra_pyg.models.baselines import ConstantVelocity
from metatra_pyg.apps.predict import (PREDICTION_COLUMNS, TrainingProtocol,
                                      check_schema, checkpoint_protocol,
                                      plot_predictions, predict_tracks,
                                      read_tracks, write_prediction_csv)

OBS, PRED = 8, 12
SPACING = 10
PROTOCOL = TrainingProtocol(SCHEMA, 0.4, 'm')
# agent -> (first frame index, x0, y0, vx, vy per frame); 11 enters late.
WALKERS = {3: (0, 0.0, 0.0, 0.5, 0.0), 7: (0, 10.0, 5.0, 0.0, -0.4),
           11: (7, 4.0, 2.0, 0.3, 0.3)}
NUM_FRAMES = 10
FIRST_FRAME = 100


def walker_rows(num_frames=NUM_FRAMES):
    rows = []
    for agent, (first, x0, y0, vx, vy) in WALKERS.items():
        for i in range(first, num_frames):
            rows.append((FIRST_FRAME + SPACING * i, agent, x0 + vx * i,
                         y0 + vy * i))
    return sorted(rows)


def write_csv(path, rows, header='agent,frame,y,x'):
    # Columns in another order than the output's, to check the header.
    order = [('frame', 'agent', 'x', 'y').index(c) for c in header.split(',')]
    with open(path, 'w') as f:
        f.write(header + '\n')
        for row in rows:
            f.write(','.join(str(row[i]) for i in order) + '\n')
    return str(path)


class ConstantVelocityPredictor(ConstantVelocity):
    # A learned-model stand-in with exactly known futures.
    def __init__(self, obs_len, pred_len):
        super().__init__(pred_len)
        node_types, edge_types = SCHEMA.metadata()
        self.config = {'node_types': node_types,
                       'edge_types': [list(et) for et in edge_types],
                       'obs_len': obs_len, 'pred_len': pred_len}

    def predict(self, batch, k=20, generator=None):
        return Prediction.from_relative(self.sample(batch, k, generator),
                                        batch)


def tiny_metatra():
    torch.manual_seed(0)
    return MetaTra(*SCHEMA.metadata(), obs_len=OBS, pred_len=PRED,
                   hidden_channels=8, latent_dim=4, heads=1, num_layers=1)


@pytest.fixture
def checkpoint(tmp_path):
    model = tiny_metatra()
    path = str(tmp_path / 'best.pt')
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict(),
                     'extra': {'dataset': 'synthetic',
                               'protocol': PROTOCOL.to_dict()}}, path)
    return path


def test_constant_velocity_round_trip(tmp_path, capsys):
    path = write_csv(tmp_path / 'tracks.csv', walker_rows())
    result = predict_tracks(ConstantVelocityPredictor(OBS, PRED), path, k=2,
                            protocol=PROTOCOL)
    assert 'skipped agent 11' in capsys.readouterr().err
    assert result.frame_step == SPACING
    assert len(result.scenes) == 1
    assert result.scenes[0]['pedestrian'].agent_id.tolist() == [3, 7]
    assert torch.isnan(result.scenes[0]['pedestrian'].y).all()

    table = result.table()
    assert table.shape == (2 * 2 * PRED, len(PREDICTION_COLUMNS))
    start = FIRST_FRAME + SPACING * (NUM_FRAMES - OBS)
    last = FIRST_FRAME + SPACING * (NUM_FRAMES - 1)
    for window_start, agent, sample, step, frame, x, y in table:
        assert window_start == start
        assert frame == last + step * SPACING
        _, x0, y0, vx, vy = WALKERS[int(agent)]
        i = NUM_FRAMES - 1 + step
        assert (x, y) == pytest.approx((x0 + vx * i, y0 + vy * i),
                                       abs=1e-4)
    assert sorted(set(table[:, 1])) == [3, 7]
    assert sorted(set(table[:, 2])) == [0, 1]
    assert sorted(set(table[:, 3])) == list(range(1, PRED + 1))


def test_all_windows(tmp_path, capsys):
    path = write_csv(tmp_path / 'tracks.csv', walker_rows(12))
    result = predict_tracks(ConstantVelocityPredictor(OBS, PRED), path, k=1,
                            all_windows=True, protocol=PROTOCOL)
    starts = [float(s.start_frame) for s in result.scenes]
    assert starts == [FIRST_FRAME + SPACING * i for i in range(12 - OBS + 1)]
    # Agent 11 (frames 7..11) is in no window of 8 frames.
    assert set(result.prediction.flat()[1].tolist()) == set(range(5))
    err = capsys.readouterr().err
    assert err.count('skipped agent 11') == 1
    assert 'present at 1, 2, 3, 4, 5 of the 8' in err


def test_metatra_checkpoint_and_csv(tmp_path, checkpoint, capsys):
    path = write_csv(tmp_path / 'tracks.csv', walker_rows())
    result = predict_tracks(checkpoint, path, k=3, seed=1)
    pred = result.prediction['pedestrian']
    assert pred.shape == (3, 2, PRED, 2)
    assert torch.isfinite(pred).all()
    last = torch.tensor([[WALKERS[a][1] + WALKERS[a][3] * 9,
                          WALKERS[a][2] + WALKERS[a][4] * 9] for a in (3, 7)])
    # Absolute coordinates: near each agent's last position, not the origin.
    assert (pred[:, :, 0] - last).norm(dim=-1).max() < 5
    again = predict_tracks(checkpoint, path, k=3, seed=1)
    assert torch.equal(again.prediction['pedestrian'], pred)

    out = tmp_path / 'out' / 'pred.csv'
    write_prediction_csv(result, str(out))
    lines = out.read_text().splitlines()
    assert lines[0] == ','.join(PREDICTION_COLUMNS)
    table = np.loadtxt(out, delimiter=',', skiprows=1)
    assert table.shape == (3 * 2 * PRED, 7)
    np.testing.assert_allclose(table, result.table(), rtol=1e-6)


def drop_column(lines):
    return [line.rsplit(',', 1)[0] for line in lines]


def set_nan(lines):
    frame, agent, x, y = lines[4].split(',')
    return lines[:4] + [f'{frame},{agent},nan,{y}'] + lines[5:]


def fractional_id(lines):
    frame, agent, x, y = lines[3].split(',')
    return lines[:3] + [f'{frame},2.5,{x},{y}'] + lines[4:]


@pytest.mark.parametrize('edit, match, line', [
    (drop_column, "name 'y' exactly once", 1),
    (set_nan, 'non-finite value', 5),
    (lambda lines: lines[:11], 'the model observes 8', None),
    (lambda lines: [s for s in lines if not s.startswith('130,')],
     'not evenly spaced: frame 140 follows 120', 8),
    (fractional_id, 'agent id 2.5 is not an integer', 4),
])
def test_bad_input(tmp_path, edit, match, line):
    path = write_csv(tmp_path / 'bad.csv', walker_rows(), 'frame,agent,x,y')
    with open(path) as f:
        lines = edit(f.read().splitlines())
    with open(path, 'w') as f:
        f.write('\n'.join(lines) + '\n')
    with pytest.raises(TrackFormatError, match=match) as info:
        predict_tracks(ConstantVelocityPredictor(OBS, PRED), path,
                       protocol=PROTOCOL)
    assert info.value.path == path
    assert info.value.line == line


def test_classes(tmp_path):
    rows = [(f, a, x, y, 'player' if a == 3 else 'ball')
            for f, a, x, y in walker_rows()]
    path = tmp_path / 'sport.csv'
    path.write_text('frame,agent,x,y,class\n' + ''.join(
        ','.join(map(str, r)) + '\n' for r in rows))
    sports = TrainingProtocol(SceneSchema(('player', 'ball'), ()), 0.4, 'm')
    (tracks, ) = read_tracks(str(path), sports)
    assert tracks.type_of(3) == 'player' and tracks.type_of(7) == 'ball'
    with pytest.raises(TrackFormatError, match="class 'player' is not"):
        read_tracks(str(path), PROTOCOL)
    plain = write_csv(tmp_path / 'plain.csv', walker_rows())
    with pytest.raises(TrackFormatError, match='no class column'):
        read_tracks(plain, sports)


def test_training_protocol_round_trip_and_schema_check(tmp_path):
    again = TrainingProtocol.from_dict(PROTOCOL.to_dict())
    assert again.to_dict() == PROTOCOL.to_dict()
    assert again.dt == 0.4 and again.unit == 'm'
    check_schema(tiny_metatra(), again.schema)
    from metatra_pyg.datasets.sports import SPORTS_SCHEMA
    with pytest.raises(ValueError, match='does not match the model'):
        check_schema(tiny_metatra(), SPORTS_SCHEMA)
    model = tiny_metatra()
    path = str(tmp_path / 'bare.pt')
    save_checkpoint({'model': model_entry(model),
                     'state_dict': model.state_dict(), 'extra': {}}, path)
    with pytest.raises(ValueError, match='does not store its training'):
        checkpoint_protocol(path)


def test_plot_predictions(tmp_path):
    scenes = SyntheticCrowds(tmp_path / 'syn', 'test', domains=['plaza'],
                             frames_per_split={'train': 30, 'val': 30,
                                               'test': 30})
    paths = plot_predictions(tiny_metatra(), [scenes[0], scenes[1]],
                             ['a', 'b'], str(tmp_path / 'png'), k=3)
    assert [p.rsplit('/', 1)[1] for p in paths] == ['a.png', 'b.png']
    for p in paths:
        with open(p, 'rb') as f:
            assert f.read(8) == b'\x89PNG\r\n\x1a\n'


def test_10_hz_csv_is_resampled_to_the_model_step(tmp_path):
    # 10 Hz, frames 0..99 one apart: with --source-dt 0.1 the model sees
    # steps of 0.4 s (every 4th frame, the last window ending at frame 99)
    # and predicts 4 frames per step.
    rows = [(f, a, 0.1 * f + a, 0.05 * f) for f in range(100) for a in (1, 2)]
    path = tmp_path / 'ten_hz.csv'
    path.write_text('frame,agent,x,y\n' + ''.join(
        f'{f},{a},{x:.3f},{y:.3f}\n' for f, a, x, y in rows))
    model = ConstantVelocityPredictor(OBS, PRED)
    with pytest.raises(TrackFormatError, match='frames are 1 apart'):
        predict_tracks(model, str(path), k=1, protocol=PROTOCOL)
    result = predict_tracks(model, str(path), k=1, protocol=PROTOCOL,
                            source_dt=0.1)
    assert result.frame_step == 4
    assert float(result.scenes[0].start_frame) == 99 - 4 * (OBS - 1)
    for _, agent, _, step, frame, x, y in result.table():
        assert frame == 99 + 4 * step
        # 1 m/s along x, 0.5 m/s along y: the true positions at that frame.
        assert (x, y) == pytest.approx((0.1 * frame + agent, 0.05 * frame),
                                       abs=1e-4)
    # The same file with a time column (seconds) needs no flag.
    timed = tmp_path / 'timed.csv'
    timed.write_text('time,agent,x,y\n' + ''.join(
        f'{f / 10:.1f},{a},{x:.3f},{y:.3f}\n' for f, a, x, y in rows))
    again = predict_tracks(model, str(timed), k=1, protocol=PROTOCOL)
    np.testing.assert_allclose(again.table()[:, 5:], result.table()[:, 5:])


def test_class_map(tmp_path):
    rows = [(f, a, x, y, 'walker') for f, a, x, y in walker_rows()]
    path = tmp_path / 'mapped.csv'
    path.write_text('frame,agent,x,y,class\n' + ''.join(
        ','.join(map(str, r)) + '\n' for r in rows))
    model = ConstantVelocityPredictor(OBS, PRED)
    with pytest.raises(TrackFormatError, match="class 'walker' is not"):
        predict_tracks(model, str(path), protocol=PROTOCOL)
    result = predict_tracks(model, str(path), k=1, protocol=PROTOCOL,
                            classes={'walker': 'pedestrian'})
    assert result.scenes[0]['pedestrian'].agent_id.tolist() == [3, 7]
    with pytest.raises(ValueError, match="names node type.*cyclist"):
        predict_tracks(model, str(path), protocol=PROTOCOL,
                       classes={'walker': 'cyclist'})


def test_non_finite_predictions_name_the_window_and_agent(tmp_path):
    path = write_csv(tmp_path / 'tracks.csv', walker_rows(12))
    model = tiny_metatra()
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(float('nan'))
    with pytest.raises(FloatingPointError,
                       match=r'tracks.csv: the predicted future of '
                       r'pedestrian agent 3 in window 0 \(tracks.csv, from '
                       r'frame 140\) is nan'):
        predict_tracks(model, path, k=2, protocol=PROTOCOL)
    # An agent 1e30 m away would overflow the model (float32): the reader
    # refuses coordinates past its stated range, naming the line.
    rows = walker_rows(12) + [(FIRST_FRAME + SPACING * i, 5, 1e30, 0.0)
                              for i in range(12)]
    far = write_csv(tmp_path / 'far.csv', sorted(rows))
    with pytest.raises(TrackFormatError, match=r'far.csv:\d+: x 1e\+30 is '
                       r'farther than 1e\+12 from 0'):
        predict_tracks(tiny_metatra(), far, k=2, protocol=PROTOCOL)
