r"""Readers of the raw trajectory formats, one module per format, apart from
the datasets that use them (:mod:`metatra_pyg.datasets`). Every reader
returns validated :class:`~metatra_pyg.data.Tracks` tables and raises
:class:`~metatra_pyg.data.TrackFormatError` naming the file and line.

* :mod:`~metatra_pyg.io.social_gan`: Social-GAN text files (ETH-UCY).
* :mod:`~metatra_pyg.io.trajnet`: the TrajNet split of SDD, meters and
  pixels.
* :mod:`~metatra_pyg.io.sdd_raw`: the raw SDD annotations and scales.
* :mod:`~metatra_pyg.io.socialvae_nba`: SocialVAE's NBA clip tables.
* :mod:`~metatra_pyg.io.nba_arrays`: GroupNet's and LED's NBA arrays.
* :mod:`~metatra_pyg.io.metrica_csv`: Metrica's CSV tracking pair.
* :mod:`~metatra_pyg.io.epts`: FIFA EPTS tracking text + XML metadata.
* :mod:`~metatra_pyg.io.track_files`: users' own track files (CSV or
  whitespace-separated text).
* :mod:`~metatra_pyg.io.text`, :mod:`~metatra_pyg.io.sports`: what they
  share; :mod:`~metatra_pyg.io.integrity`: sha256 and the checksum tables
  (package data).
"""
from metatra_pyg.io.integrity import (file_sha256, load_checksums,
                                      sha256_of, verify_checksums)
from metatra_pyg.io.text import integer_ids, parse_table, read_lines
from metatra_pyg.io.social_gan import read_social_gan_txt
from metatra_pyg.io.trajnet import (read_pixel_ratios, read_trajnet_meters,
                                    read_trajnet_pixels, write_trajnet_pixels)
from metatra_pyg.io.sdd_raw import (gzip_like_gnu, read_estimated_scales,
                                    read_raw_annotations)
from metatra_pyg.io.socialvae_nba import (NBAClip, check_sides,
                                          parse_clip_name,
                                          read_socialvae_clips,
                                          write_clip_tables)
from metatra_pyg.io.nba_arrays import ARRAY_FORMATS, read_nba_arrays
from metatra_pyg.io.metrica_csv import read_metrica_csv
from metatra_pyg.io.epts import read_epts_metadata, read_metrica_epts
from metatra_pyg.io.track_files import TrackFileFormat, list_track_files

__all__ = [
    'file_sha256', 'load_checksums', 'sha256_of', 'verify_checksums',
    'integer_ids', 'parse_table', 'read_lines', 'read_social_gan_txt',
    'read_pixel_ratios', 'read_trajnet_meters', 'read_trajnet_pixels',
    'write_trajnet_pixels', 'gzip_like_gnu', 'read_estimated_scales',
    'read_raw_annotations', 'NBAClip', 'check_sides', 'parse_clip_name',
    'read_socialvae_clips', 'write_clip_tables', 'ARRAY_FORMATS',
    'read_nba_arrays', 'read_metrica_csv', 'read_epts_metadata',
    'read_metrica_epts', 'TrackFileFormat', 'list_track_files'
]
