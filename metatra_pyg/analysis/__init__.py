r"""The analysis layer: metrics, evaluation, features, statistics and
plots. Its modules score anything with the predictor protocol and know no
model; they are imported one by one (:mod:`~metatra_pyg.analysis.metrics`,
:mod:`~metatra_pyg.analysis.evaluation`,
:mod:`~metatra_pyg.analysis.features`, :mod:`~metatra_pyg.analysis.stats`,
:mod:`~metatra_pyg.analysis.viz`)."""
