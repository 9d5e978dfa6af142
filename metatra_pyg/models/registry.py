r"""The learned models by name: the one place where a name (a run config's
``backbone``, the class name a checkpoint stores, ``train --config``)
becomes a model class, and a model is built for a dataset's scenes."""
import inspect
from typing import Any, Dict, Optional

import torch

from metatra_pyg.data import SceneSchema
from metatra_pyg.models.lstm_cvae import LSTMCVAE
from metatra_pyg.models.metatra import MetaTra

#: The learned models, by the name run configs and checkpoints use.
MODELS: Dict[str, type] = {'MetaTra': MetaTra, 'LSTMCVAE': LSTMCVAE}

#: The constructor arguments that come from the scenes' schema.
SCHEMA_ARGUMENTS = ('node_types', 'edge_types')


def model_class(name: Any, what: str = 'model') -> type:
    r"""The class of the model :obj:`name`.

    Raises:
        ValueError: In one line (:obj:`"unknown <what> ..."`) for a name
            that is not in :data:`MODELS`.
    """
    if not isinstance(name, str) or name not in MODELS:
        expected = ' or '.join(f'"{n}"' for n in MODELS)
        raise ValueError(f'unknown {what} {name!r}; expected {expected}')
    return MODELS[name]


def schema_arguments(model_cls: type,
                     schema: SceneSchema) -> Dict[str, Any]:
    r"""The node and edge types of :obj:`schema`, for the arguments of
    :data:`SCHEMA_ARGUMENTS` that :obj:`model_cls` takes."""
    params = inspect.signature(model_cls).parameters
    types = dict(zip(SCHEMA_ARGUMENTS, schema.metadata()))
    return {k: v for k, v in types.items() if k in params}


def build(name: str, schema: Optional[SceneSchema] = None,
          **config: Any) -> torch.nn.Module:
    r"""A fresh model :obj:`name` with the constructor arguments
    :obj:`config`.

    Args:
        name (str): A name of :data:`MODELS`.
        schema (SceneSchema, optional): The scenes' schema, which gives the
            node and edge types; without it :obj:`config` has them (e.g. a
            checkpoint's stored config).
        **config: The other constructor arguments.
    """
    cls = model_class(name)
    if schema is not None:
        config = {**schema_arguments(cls, schema), **config}
    return cls(**config)
