"""Built-in synthetic multi-domain crowds, the offline default data.

Each domain is a small social-force simulation (Helbing & Molnar, 1995) in a
rectangular walking area. Agents arrive at the boundary as a Poisson process,
alone or in groups of two or three, walk towards a goal just outside the
opposite side at a preferred speed, are repelled by the agents around them
(more strongly by those ahead) and by the walls of a corridor, and leave
when they cross the boundary; group members are pulled towards their slot in
a side-by-side formation. Domains differ in their :class:`CrowdParams`: how
many agents arrive (density), how fast they walk (speed), and how hard and
how randomly they steer (acceleration).

The tables are sampled every :obj:`DT` = 0.4 s in meters, like ETH-UCY, and
go through the same windowing and scene building as the real datasets.
"""
import math
import zlib
from dataclasses import dataclass
from types import MappingProxyType
from typing import List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from metatra_pyg.data import Tracks

#: Seconds between two recorded frames.
DT = 0.4
#: Integration steps per recorded frame.
SUBSTEPS = 2
#: Body radius of an agent (m).
BODY_RADIUS = 0.25
#: Stiffness of the body contact force (1/s^2).
CONTACT_STIFFNESS = 40.0
#: Weight of the repulsion of agents behind (1 for those ahead).
REAR_WEIGHT = 0.3
#: Lateral distance between group members (m).
GROUP_SPACING = 0.8
#: Gain of the pull towards the formation slot (1/s^2).
FORMATION_GAIN = 2.0
#: Speed limit, as a multiple of an agent's preferred speed.
MAX_SPEED_FACTOR = 1.3
#: Smallest distance (m) from existing agents at which an arrival enters.
ENTRY_CLEARANCE = 1.0
#: How far inside the boundary agents enter, and how far outside the
#: opposite side their goal lies (m).
ENTRY_DEPTH, GOAL_OVERSHOOT = 0.3, 1.0
#: Smallest preferred speed drawn (m/s).
MIN_SPEED = 0.2
#: Bump when the simulation changes, so cached scenes are rebuilt.
GENERATOR_VERSION = 1

LAYOUTS = ('open', 'corridor')


@dataclass(frozen=True)
class CrowdParams:
    r"""The parameters of one synthetic crowd domain.

    Args:
        name (str): The domain name.
        size (Tuple[float, float]): Width (along x) and height (along y) of
            the walking area, in meters.
        layout (str): :obj:`"open"`: agents enter on any of the four sides
            and cross to the opposite one; :obj:`"corridor"`: agents enter at
            either end (x = 0 or x = width) and walk to the other, between
            walls at y = 0 and y = height.
        spawn_rate (float): Mean number of arrivals per second (each is one
            agent or a group).
        group_prob (float): Probability that an arrival is a group (of two
            agents, or of three with probability 1/3).
        speed (float): Mean preferred speed (m/s).
        speed_std (float): Standard deviation of the preferred speed (m/s).
        relaxation (float): Time (s) in which an agent corrects its velocity
            towards the desired one; smaller means harder accelerations.
        heading_noise (float): Standard deviation (rad) of the slowly
            varying deviation of the desired heading from the goal
            direction.
        heading_time (float): Correlation time (s) of that deviation.
        accel_noise (float): Standard deviation (m/s^2) of a white random
            acceleration.
        repulsion (float): Strength (m/s^2) of the agent repulsion at
            contact.
        repulsion_range (float): Decay length (m) of the agent repulsion.
    """
    name: str
    size: Tuple[float, float]
    layout: str
    spawn_rate: float
    group_prob: float
    speed: float
    speed_std: float
    relaxation: float
    heading_noise: float = 0.0
    heading_time: float = 2.0
    accel_noise: float = 0.0
    repulsion: float = 2.0
    repulsion_range: float = 0.3

    def __post_init__(self) -> None:
        object.__setattr__(self, 'size', tuple(map(float, self.size)))
        if self.layout not in LAYOUTS:
            raise ValueError(f'{self.name}: layout must be one of {LAYOUTS} '
                             f'(got {self.layout!r})')
        if len(self.size) != 2 or min(self.size) <= 2 * GROUP_SPACING:
            raise ValueError(f'{self.name}: size must be two lengths above '
                             f'{2 * GROUP_SPACING} m (got {self.size})')
        positive = dict(spawn_rate=self.spawn_rate, speed=self.speed,
                        relaxation=self.relaxation,
                        heading_time=self.heading_time,
                        repulsion_range=self.repulsion_range)
        for key, value in positive.items():
            if not value > 0:
                raise ValueError(f'{self.name}: {key} must be positive '
                                 f'(got {value})')
        if not 0 <= self.group_prob <= 1:
            raise ValueError(f'{self.name}: group_prob must be in [0, 1] '
                             f'(got {self.group_prob})')


#: The built-in domains, by name: from few fast walkers to a slow dense
#: crowd, with a plaza, a two-way corridor and erratic, wandering walkers.
DOMAINS: Mapping[str, CrowdParams] = MappingProxyType({p.name: p for p in (
    CrowdParams('sparse_fast', size=(30, 30), layout='open', spawn_rate=0.2,
                group_prob=0.1, speed=1.8, speed_std=0.15, relaxation=0.8),
    CrowdParams('plaza', size=(24, 24), layout='open', spawn_rate=0.6,
                group_prob=0.3, speed=1.4, speed_std=0.2, relaxation=0.6,
                heading_noise=0.1),
    CrowdParams('corridor', size=(36, 6), layout='corridor', spawn_rate=0.7,
                group_prob=0.2, speed=1.2, speed_std=0.2, relaxation=0.5,
                heading_noise=0.05),
    CrowdParams('dense_slow', size=(14, 14), layout='open', spawn_rate=1.1,
                group_prob=0.3, speed=0.7, speed_std=0.1, relaxation=0.6,
                heading_noise=0.1, accel_noise=0.1),
    CrowdParams('erratic', size=(20, 20), layout='open', spawn_rate=0.3,
                group_prob=0.1, speed=0.9, speed_std=0.3, relaxation=0.25,
                heading_noise=0.8, heading_time=1.5, accel_noise=0.8),
)})


#: The per-agent state of a crowd, one row per agent inside the area.
_STATE = ('id', 'pos', 'vel', 'goal', 'speed', 'wander', 'group', 'slot')


def _left_of(vec: np.ndarray) -> np.ndarray:
    # The unit vector(s) 90 degrees counter-clockwise of vec ([..., 2]).
    left = np.stack([-vec[..., 1], vec[..., 0]], axis=-1)
    return left / np.maximum(np.linalg.norm(left, axis=-1,
                                            keepdims=True), 1e-9)


class _Crowd:
    r"""The agents inside the walking area of one domain.

    Per agent: :obj:`id`, position :obj:`pos` and velocity :obj:`vel`
    (:obj:`[n, 2]`), :obj:`goal` (:obj:`[n, 2]`), preferred :obj:`speed`,
    :obj:`wander` (deviation of the desired heading from the goal direction,
    in rad), :obj:`group` (:obj:`-1` when walking alone) and :obj:`slot` (the
    formation place, in units of :obj:`GROUP_SPACING` left of the course).
    """
    def __init__(self, params: CrowdParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.size = np.array(params.size)
        self.next_id = 0
        self.next_group = 0
        self.id = np.empty(0, dtype=np.int64)
        self.group = np.empty(0, dtype=np.int64)
        for name in ('speed', 'wander', 'slot'):
            setattr(self, name, np.empty(0))
        for name in ('pos', 'vel', 'goal'):
            setattr(self, name, np.empty((0, 2)))

    # -- arrivals and departures -------------------------------------------
    def _entry(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        # An entry point, a goal just outside the opposite side, and the
        # lateral direction of a formation walking from one to the other.
        corridor = self.params.layout == 'corridor'
        side = int(self.rng.integers(2 if corridor else 4))
        axis, far = divmod(side, 2)  # axis 0: enter at x = 0 or x = width
        margin = BODY_RADIUS if corridor else 1.0  # off an open area's corners
        along = self.rng.uniform(margin + GROUP_SPACING, self.size[1 - axis]
                                 - margin - GROUP_SPACING, size=2)
        start, goal, lateral = np.empty(2), np.empty(2), np.zeros(2)
        start[axis] = self.size[axis] - ENTRY_DEPTH if far else ENTRY_DEPTH
        goal[axis] = (-GOAL_OVERSHOOT if far else
                      self.size[axis] + GOAL_OVERSHOOT)
        start[1 - axis], goal[1 - axis] = along
        # Along the side, pointing left of the course (see _formation).
        lateral[1 - axis] = 1.0
        if lateral @ _left_of(goal - start) < 0:
            lateral = -lateral
        return start, goal, lateral

    def arrive(self) -> None:
        r"""Lets this frame's arrivals in, where there is room."""
        p = self.params
        for _ in range(self.rng.poisson(p.spawn_rate * DT)):
            start, goal, lateral = self._entry()
            if self.rng.random() < p.group_prob:
                n = 3 if self.rng.random() < 1 / 3 else 2
                group = np.full(n, self.next_group)
                self.next_group += 1
            else:
                n, group = 1, np.full(1, -1)
            slot = np.arange(n) - (n - 1) / 2
            offset = slot[:, None] * GROUP_SPACING * lateral
            pos = start + offset
            if len(self.pos) and np.linalg.norm(
                    pos[:, None] - self.pos[None],
                    axis=-1).min() < ENTRY_CLEARANCE:
                continue
            speed = max(MIN_SPEED, self.rng.normal(p.speed, p.speed_std))
            course = (goal - start) / np.linalg.norm(goal - start)
            self._append(id=self.next_id + np.arange(n), pos=pos,
                         vel=np.tile(speed * course, (n, 1)),
                         goal=goal + offset, speed=np.full(n, speed),
                         wander=np.zeros(n), group=group, slot=slot)
            self.next_id += n

    def _append(self, **rows: np.ndarray) -> None:
        for name in _STATE:
            setattr(self, name, np.concatenate([getattr(self, name),
                                                rows[name]]))

    def leave(self) -> None:
        r"""Removes the agents that have crossed the boundary."""
        inside = ((self.pos >= 0) & (self.pos <= self.size)).all(axis=1)
        for name in _STATE:
            setattr(self, name, getattr(self, name)[inside])

    # -- forces (accelerations, [n, 2]) --------------------------------------
    def _repulsion(self) -> np.ndarray:
        p = self.params
        dx = self.pos[:, None, 0] - self.pos[None, :, 0]  # [n, n], j to i
        dy = self.pos[:, None, 1] - self.pos[None, :, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        np.fill_diagonal(dist, np.inf)
        inv = 1 / np.maximum(dist, 1e-6)
        gap = 2 * BODY_RADIUS - dist
        magnitude = (p.repulsion * np.exp(gap / p.repulsion_range) +
                     CONTACT_STIFFNESS * np.maximum(gap, 0))
        # Agents react more to those ahead of them than to those behind.
        speed = np.maximum(np.linalg.norm(self.vel, axis=1), 1e-6)
        ahead = -(dx * self.vel[:, None, 0] + dy * self.vel[:, None, 1]) * (
            inv / speed[:, None])  # cos of the angle between course and j
        scale = magnitude * (REAR_WEIGHT + (1 - REAR_WEIGHT) *
                             (1 + ahead) / 2) * inv
        return np.stack([(scale * dx).sum(1), (scale * dy).sum(1)], axis=1)

    def _formation(self) -> np.ndarray:
        # Pulls group members to their slot beside the group centroid, and
        # makes them share one heading deviation.
        force = np.zeros_like(self.pos)
        member = np.flatnonzero(self.group >= 0)
        if len(member) == 0:
            return force
        _, inverse = np.unique(self.group[member], return_inverse=True)
        count = np.bincount(inverse)

        def group_mean(values: np.ndarray) -> np.ndarray:
            if values.ndim == 1:
                return np.bincount(inverse, values) / count
            return np.stack([group_mean(v) for v in values.T], axis=1)

        pos = self.pos[member]
        centroid = group_mean(pos)
        left = _left_of(group_mean(self.goal[member] - pos))
        target = centroid[inverse] + (self.slot[member, None] *
                                      GROUP_SPACING * left[inverse])
        force[member] = FORMATION_GAIN * (target - pos)
        self.wander[member] = group_mean(self.wander[member])[inverse]
        return force

    def _walls(self) -> np.ndarray:
        force = np.zeros_like(self.pos)
        if self.params.layout == 'corridor':
            p = self.params
            near, far = self.pos[:, 1], self.size[1] - self.pos[:, 1]
            force[:, 1] = p.repulsion * (
                np.exp((BODY_RADIUS - near) / p.repulsion_range) -
                np.exp((BODY_RADIUS - far) / p.repulsion_range))
        return force

    def step(self, h: float) -> None:
        r"""Advances the crowd by :obj:`h` seconds."""
        p, n = self.params, len(self.pos)
        if n == 0:
            return
        if p.heading_noise > 0:  # Ornstein-Uhlenbeck wander
            decay = h / p.heading_time
            self.wander += (-self.wander * decay + p.heading_noise *
                            math.sqrt(2 * decay) * self.rng.standard_normal(n))
        force = self._formation() + self._repulsion() + self._walls()
        to_goal = self.goal - self.pos
        angle = np.arctan2(to_goal[:, 1], to_goal[:, 0]) + self.wander
        desired = self.speed[:, None] * np.stack(
            [np.cos(angle), np.sin(angle)], axis=1)
        force += (desired - self.vel) / p.relaxation
        if p.accel_noise > 0:
            force += p.accel_noise * self.rng.standard_normal((n, 2))
        self.vel += force * h
        speed = np.linalg.norm(self.vel, axis=1, keepdims=True)
        limit = MAX_SPEED_FACTOR * self.speed[:, None]
        self.vel *= np.minimum(1, limit / np.maximum(speed, 1e-6))
        self.pos += self.vel * h


def generate_domain(params: CrowdParams, num_frames: int,
                    seed: int = 0) -> Tracks:
    r"""Simulates one crowd domain.

    The crowd first runs unrecorded for the time a walker needs to cross the
    area, so that frame 0 already shows a steady crowd. The same
    :obj:`params`, :obj:`num_frames` and :obj:`seed` always give the same
    table; domains of different names draw different crowds from one seed.

    Args:
        params (CrowdParams): The domain.
        num_frames (int): Recorded frames (:obj:`DT` seconds apart).
        seed (int): Seed of the random generator.

    Returns:
        Tracks: Positions in meters with :obj:`dt=DT`, frames
        :obj:`0 .. num_frames - 1`; each agent's rows are consecutive frames
        from its arrival to its departure.
    """
    if num_frames < 1:
        raise ValueError(f'{params.name}: num_frames must be positive '
                         f'(got {num_frames})')
    rng = np.random.default_rng([seed, zlib.crc32(params.name.encode())])
    crowd = _Crowd(params, rng)
    warmup = math.ceil(max(params.size) / params.speed / DT)
    frames, agents, positions = [], [], []
    for frame in range(-warmup, num_frames):
        crowd.arrive()
        if frame >= 0:
            frames.append(np.full(len(crowd.id), frame))
            agents.append(crowd.id.copy())
            positions.append(crowd.pos.copy())
        for _ in range(SUBSTEPS):
            crowd.step(DT / SUBSTEPS)
        crowd.leave()
    return Tracks(np.concatenate(frames), np.concatenate(agents),
                  np.concatenate(positions), dt=DT, unit='m',
                  source=f'synthetic/{params.name}/seed{seed}')


def resolve_domains(domains: Optional[Sequence[Union[str, CrowdParams]]]
                    ) -> List[CrowdParams]:
    r"""The parameters of :obj:`domains` (names of :data:`DOMAINS` or
    :class:`CrowdParams`; all of :data:`DOMAINS` if :obj:`None`)."""
    if domains is None:
        return list(DOMAINS.values())
    if isinstance(domains, (str, CrowdParams)):
        raise TypeError(f'domains must be a sequence of domains (got '
                        f'{domains!r})')
    params = []
    for domain in domains:
        if isinstance(domain, CrowdParams):
            params.append(domain)
        elif domain in DOMAINS:
            params.append(DOMAINS[domain])
        else:
            raise ValueError(f'unknown synthetic domain {domain!r} (built-in:'
                             f' {list(DOMAINS)})')
    names = [p.name for p in params]
    if not params or len(set(names)) != len(names):
        raise ValueError(f'domains must be distinct and not empty (got '
                         f'{names})')
    return params
