r"""The training protocol a checkpoint stores: what turns new tracks into
the kind of scenes the model was trained on (schema, step, unit)."""
from dataclasses import dataclass
from typing import Dict, Mapping

from metatra_pyg.data import SceneSchema


@dataclass(frozen=True)
class TrainingProtocol:
    r"""What scenes of new tracks must share with a model's training data.

    Training stores it in the checkpoint (:obj:`extra['protocol']`, see
    :func:`~metatra_pyg.apps.experiment.train_fold`), so a checkpoint alone
    says how to turn a user's tracks into scenes
    (:func:`~metatra_pyg.apps.predict.predict_tracks`).

    Args:
        schema (SceneSchema): Node types and relation rules.
        dt (float): Seconds per step.
        unit (str): Unit of the coordinates.
    """
    schema: SceneSchema
    dt: float
    unit: str

    @classmethod
    def of(cls, dataset) -> 'TrainingProtocol':
        r"""The protocol of a :class:`~metatra_pyg.datasets.TrajectoryDataset`
        (its schema and the step and unit of its scenes)."""
        first = dataset[0]
        return cls(dataset.schema, float(first.dt), first.unit)

    def to_dict(self) -> Dict:
        r"""A JSON-able dict (see :meth:`from_dict`)."""
        return {'schema': self.schema.to_dict(), 'dt': self.dt,
                'unit': self.unit}

    @classmethod
    def from_dict(cls, entry: Mapping) -> 'TrainingProtocol':
        return cls(SceneSchema.from_dict(entry['schema']), float(entry['dt']),
                   entry['unit'])
