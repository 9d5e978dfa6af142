r"""Files that survive a killed job: a write goes to a temporary file in the
same folder that is renamed into place (:func:`atomic_write`), so a kill
never leaves a truncated file, and the temporary files a kill leaves behind
are removed by the next write (:func:`remove_temp_files`). An output that
is not a regular file (a device such as :obj:`/dev/null`, a FIFO) is
written in place, never replaced (:func:`special_file_kind`).

Used by the checkpoints (:mod:`metatra_pyg.engine.checkpoint`), the processed
dataset caches (:mod:`metatra_pyg.datasets.base`) and the files the command
line writes; it imports nothing else of the package.
"""
import os
import stat
from typing import Any, Callable, List, Optional

import torch


def temp_path(path: str) -> str:
    r"""The temporary file that :func:`atomic_write` fills before renaming
    it to :obj:`path`: :obj:`<path>.tmp<pid>`, in the same folder (so that
    the rename is atomic)."""
    return f'{path}.tmp{os.getpid()}'


def special_file_kind(path: str) -> Optional[str]:
    r"""What :obj:`path` is when it exists and is neither a regular file
    nor a folder (symlinks followed), e.g. :obj:`"a FIFO"` or :obj:`"a
    character device"`; else :obj:`None`."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    kinds = ((stat.S_ISFIFO, 'a FIFO'), (stat.S_ISCHR, 'a character device'),
             (stat.S_ISBLK, 'a block device'), (stat.S_ISSOCK, 'a socket'))
    return next((name for test, name in kinds if test(mode)), None)


def same_file(a: str, b: str) -> bool:
    r"""Whether :obj:`a` and :obj:`b` are the same file: the same resolved
    real path (symlinks, :obj:`".."`) or the same inode (hard links)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist
        return False


def atomic_write(path: str, write: Callable[[Any], None]) -> None:
    r"""Creates or replaces :obj:`path` so that it is either the old file or
    the complete new one, never a partial file, even if the process is
    killed: :obj:`write` fills a new temporary file (:func:`temp_path`)
    that is then renamed to :obj:`path`; on an error, the temporary file is
    removed, and those that killed writes left are removed first
    (:func:`remove_temp_files`). When :obj:`path` is a device or a FIFO
    (:func:`special_file_kind`, e.g. :obj:`/dev/null`), it is written in
    place: the device node stays.

    Args:
        path (str): The file to write.
        write (Callable): Called with the binary file object to write to.
    """
    if special_file_kind(path) is not None:
        with open(path, 'wb') as f:
            write(f)
        return
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    remove_temp_files(path)
    tmp = temp_path(path)
    try:  # a leftover (or planted symlink) is removed, never written through
        os.remove(tmp)
    except FileNotFoundError:
        pass
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                 | getattr(os, 'O_BINARY', 0), 0o644)
    try:
        with os.fdopen(fd, 'wb') as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise


def atomic_save(obj: Any, path: str) -> None:
    r"""Writes :obj:`obj` with :func:`torch.save` to :obj:`path`
    atomically (see :func:`atomic_write`)."""
    atomic_write(path, lambda f: torch.save(obj, f))


def _is_running(pid: int) -> bool:
    if pid == os.getpid():
        return True
    if os.name != 'posix':  # os.kill(pid, 0) would end the process there
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_temp_files(path: str, all_writers: bool = False) -> List[str]:
    r"""Removes the temporary files (:func:`temp_path`) that writes of
    :obj:`path` left behind when they were killed.

    Args:
        path (str): The file whose temporary files to remove.
        all_writers (bool): Also remove those of processes that are still
            running (when the caller holds a lock that every writer takes);
            by default only those of processes that have ended.

    Returns:
        List[str]: The removed files.
    """
    folder, name = os.path.split(os.path.abspath(path))
    try:
        entries = os.listdir(folder)
    except FileNotFoundError:
        return []
    prefix = f'{name}.tmp'
    removed = []
    for entry in sorted(entries):
        pid = entry[len(prefix):]
        if not entry.startswith(prefix) or not pid.isdigit():
            continue
        if not all_writers and _is_running(int(pid)):
            continue
        try:
            os.remove(os.path.join(folder, entry))
            removed.append(os.path.join(folder, entry))
        except OSError:
            pass
    return removed
