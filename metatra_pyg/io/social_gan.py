r"""Social-GAN trajectory text files (ETH-UCY): one row
:obj:`frame ped_id x y` per line."""
import numpy as np

from metatra_pyg.data import TrackFormatError, Tracks
from metatra_pyg.io.text import integer_ids, parse_table, read_lines


def read_social_gan_txt(path: str, dt: float = 0.4) -> Tracks:
    r"""Reads a Social-GAN trajectory file.

    Each non-blank line is one row :obj:`frame ped_id x y`, separated by tabs
    or spaces; :obj:`frame` and :obj:`ped_id` may be printed as integers or
    floats (:obj:`780`, :obj:`1.0`), :obj:`x` and :obj:`y` are in meters.

    Args:
        path (str): The text file.
        dt (float): Seconds between consecutive annotated frames (0.4 s,
            i.e. every 10th video frame at 25 fps, for ETH-UCY).

    Returns:
        Tracks: The validated table, with :obj:`R` rows (:obj:`xy` of shape
        :obj:`[R, 2]`), :obj:`unit="m"`, :obj:`source=path` and the 1-based
        line of every row.

    Raises:
        TrackFormatError: Naming :obj:`path` and, where it applies, the line:
            the file is missing or holds no rows, a line does not have four
            fields, a field is not a number, a :obj:`ped_id` is not a whole
            number, a value is NaN or infinite, or a (frame, ped_id) pair
            occurs twice.
    """
    cols, line = parse_table(read_lines(path), path,
                             ('frame', 'ped_id', 'x', 'y'))
    if len(line) == 0:
        raise TrackFormatError('no rows', path)
    agent = integer_ids(cols['ped_id'], 'ped_id', path, line)
    xy = np.stack([cols['x'], cols['y']], axis=1)
    return Tracks(cols['frame'], agent, xy, dt, 'm', path,
                  line=line).validate()
