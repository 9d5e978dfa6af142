r"""ETH-UCY leave-one-scene-out benchmark: :mod:`benchmarks.learned` on
:obj:`eth_ucy` (the command that made the committed ETH-UCY tables).

    python -m benchmarks.eth_ucy --seeds 0 1 2 --jobs 2
"""
from benchmarks.learned import main

if __name__ == '__main__':
    main('eth_ucy')
