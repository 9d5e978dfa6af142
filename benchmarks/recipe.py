r"""The accuracy recipe study: input frame, edge features and augmentation
of the Dual-TT backbone, trained with ERM on ETH-UCY leave-one-scene-out.

Arms (``benchmarks/configs/recipe.json``), each adding one ingredient to the
first recipe (scene-origin inputs, rotation augmentation; its figures at the
same budget are the ``erm`` arm of ``benchmarks/results/ablation.json``):

* ``agent_edge``: each agent's inputs relative to its own last observed
  position, neighbours' relative positions and displacements as edge
  features of the relation attention;
* ``heading_edge``: the same, also rotated to the agent's heading (the
  decoder predicts in that frame and is rotated back);
* ``heading_edge_scale``: plus spatial / speed scale augmentation, factors
  log-uniform in [0.7, 2.0];
* ``heading_edge_scale_flip``: plus mirror images.

Budget: the spec's training CPU seconds per run on one thread (validation and
the final test excluded). **Selection rule**: the recipe is chosen by the
mean best source-validation minADE20 over all runs (the ``_val`` files of
the four source scenes); the held-out scene's figures are reported beside
it and were not used to choose. Scoring: K=20 independent prior samples,
per-agent minimum, meters, 8 observed + 12 predicted steps at 0.4 s.

Every arm is an :mod:`eth_ucy` benchmark named ``recipe_<arm>``; the
comparison goes to ``benchmarks/results/recipe.{json,md}``. Killed runs
resume.

    python benchmarks/recipe.py --jobs 2
"""
from ablation import run_benchmark


def label(arm: str) -> str:
    return arm


if __name__ == '__main__':
    run_benchmark(__doc__, 'recipe', 'ETH-UCY leave-one-scene-out recipe '
                  'study of the Dual-TT backbone (ERM) at equal training CPU '
                  'time', label)
