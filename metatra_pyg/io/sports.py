r"""What the team-sport readers share: the ball's agent id, the unit
conversion of US courts, and the per-period tables of pitch tracking."""
from typing import Dict, List

import numpy as np

from metatra_pyg.data import Tracks

#: Agent id of the ball in every sports tracks table.
BALL_ID = -1
FEET_TO_METERS = 0.3048
#: Players of a team on the court (basketball).
PLAYERS_PER_TEAM = 5


def period_tables(frame: np.ndarray, period: np.ndarray, agent: np.ndarray,
                  xy: np.ndarray, line: np.ndarray, dt: float, source: str,
                  team: Dict[int, int]) -> List[Tracks]:
    r"""One table of players and ball per period, leaving out the rows with
    a ``NaN`` coordinate (an agent off the pitch, an untracked ball).

    Args:
        frame, period, agent (np.ndarray): Per row, shape :obj:`[R]`.
        xy (np.ndarray): Positions in meters, shape :obj:`[R, 2]`.
        line (np.ndarray): Source line of each row, shape :obj:`[R]`.
        dt (float): Seconds per frame.
        source (str): The file.
        team (Dict[int, int]): Team of each player id.

    Returns:
        List[Tracks]: By period; the ball (id :data:`BALL_ID`) has node type
        :obj:`"ball"`, every other agent :obj:`"player"`.
    """
    present = ~np.isnan(xy).any(axis=1)
    out = []
    for p in np.unique(period):
        rows = present & (period == p)
        out.append(Tracks(frame[rows], agent[rows], xy[rows], dt, 'm', source,
                          agent_type={BALL_ID: 'ball'}, team=team,
                          line=line[rows], default_type='player'))
    return out
