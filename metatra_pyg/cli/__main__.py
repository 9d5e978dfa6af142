r"""``python -m metatra_pyg.cli`` (also under ``torchrun``)."""
from metatra_pyg.cli import main

if __name__ == '__main__':
    main()
