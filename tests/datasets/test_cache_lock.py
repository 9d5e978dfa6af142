r"""The processed-cache lock (:mod:`filelock`, portable): a dataset waits
for the lock that another opener holds, and a planted :obj:`.lock` link is
never written through."""
import os.path as osp
import threading

from filelock import FileLock

from metatra_pyg.datasets import TrackFiles


def write_hall(root):
    rows = [f'{10 * f}\t{a}\t{0.3 * f + a:.3f}\t{a:.1f}'
            for f in range(30) for a in range(2)]
    (root / 'hall.txt').write_text('\n'.join(rows) + '\n')


def hall(root):
    return TrackFiles(str(root), files=['hall.txt'])


def test_opening_waits_for_the_lock(tmp_path):
    write_hall(tmp_path)
    first = hall(tmp_path)
    lock_path = osp.join(first.processed_dir, '.lock')
    opened = threading.Event()

    def open_again():
        hall(tmp_path)
        opened.set()

    with FileLock(lock_path):  # another process is processing
        thread = threading.Thread(target=open_again, daemon=True)
        thread.start()
        assert not opened.wait(0.5)
    assert opened.wait(30)
    thread.join(5)


def test_planted_lock_link_is_not_written_through(tmp_path):
    write_hall(tmp_path)
    first = hall(tmp_path)
    victim = tmp_path / 'victim.txt'
    victim.write_text('keep me\n')
    lock_path = tmp_path / 'processed' / '.lock'
    assert osp.dirname(str(lock_path)) == first.processed_dir
    if lock_path.exists():
        lock_path.unlink()
    lock_path.symlink_to(victim)
    assert len(hall(tmp_path)) == len(first)
    assert victim.read_text() == 'keep me\n'
