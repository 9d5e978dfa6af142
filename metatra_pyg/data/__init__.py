r"""Tracks tables, windowing, relation typing and scene graphs."""
from metatra_pyg.data.errors import TrackFormatError
from metatra_pyg.data.tracks import Tracks
from metatra_pyg.data.windowing import Window, sliding_windows
from metatra_pyg.data.neighborhood import radius_edges
from metatra_pyg.data.relations import (RelationRule, NeighborRelation,
                                        GroupRelation, TeamRelation,
                                        MergedRelation, relation_rules)
from metatra_pyg.data.scene import (NUM_FEATURES, SceneGraph, SceneSchema,
                                    SceneBuilder, empty_scene, step_features,
                                    time_expanded_edge_index,
                                    time_edge_index_dict,
                                    static_time_edge_index, absolute,
                                    scenes_from_tracks)

__all__ = [
    'TrackFormatError', 'Tracks', 'Window', 'sliding_windows', 'radius_edges',
    'RelationRule', 'NeighborRelation', 'GroupRelation', 'TeamRelation',
    'MergedRelation', 'relation_rules',
    'NUM_FEATURES', 'SceneGraph', 'SceneSchema', 'SceneBuilder',
    'empty_scene', 'step_features', 'time_expanded_edge_index',
    'time_edge_index_dict', 'static_time_edge_index', 'absolute',
    'scenes_from_tracks'
]
